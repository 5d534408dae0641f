-- The record of practice. Times are UTC milliseconds since the Unix epoch (`*_at_ms`).
-- Connection-level settings (WAL, foreign keys, busy timeout) are set by the server's pool.

CREATE TABLE sites (
    id            INTEGER PRIMARY KEY,
    code          TEXT    NOT NULL UNIQUE,
    name          TEXT    NOT NULL,
    created_at_ms INTEGER NOT NULL
);

CREATE TABLE users (
    id                    INTEGER PRIMARY KEY,
    email                 TEXT    NOT NULL UNIQUE COLLATE NOCASE,
    name                  TEXT    NOT NULL,
    role                  TEXT    NOT NULL CHECK (role IN ('student', 'instructor', 'researcher', 'admin')),
    site_id               INTEGER NOT NULL REFERENCES sites (id),
    -- NULL until an invited user accepts the invitation and chooses a password.
    password_hash         TEXT,
    -- The profile the research breaks results down by.
    job_title             TEXT CHECK (job_title IN ('student', 'resident', 'physician', 'physical_therapist', 'nurse', 'other')),
    degree                TEXT CHECK (degree IN ('none', 'bachelor', 'master', 'doctorate', 'other')),
    experience_years      INTEGER CHECK (experience_years BETWEEN 0 AND 80),
    assessments_per_month INTEGER CHECK (assessments_per_month BETWEEN 0 AND 10000),
    invited_by            INTEGER REFERENCES users (id),
    invite_token_hash     TEXT UNIQUE,
    invite_expires_at_ms  INTEGER,
    created_at_ms         INTEGER NOT NULL
);
CREATE INDEX users_site ON users (site_id);

-- Server-side login sessions; the cookie carries a random token, the table only its SHA-256.
CREATE TABLE auth_sessions (
    token_hash    TEXT    PRIMARY KEY,
    user_id       INTEGER NOT NULL REFERENCES users (id) ON DELETE CASCADE,
    csrf_token    TEXT    NOT NULL,
    created_at_ms INTEGER NOT NULL,
    expires_at_ms INTEGER NOT NULL
);
CREATE INDEX auth_sessions_user ON auth_sessions (user_id);
CREATE INDEX auth_sessions_expiry ON auth_sessions (expires_at_ms);

CREATE TABLE cohorts (
    id            INTEGER PRIMARY KEY,
    site_id       INTEGER NOT NULL REFERENCES sites (id),
    name          TEXT    NOT NULL,
    instructor_id INTEGER NOT NULL REFERENCES users (id),
    created_at_ms INTEGER NOT NULL,
    UNIQUE (site_id, name)
);
CREATE INDEX cohorts_instructor ON cohorts (instructor_id);

CREATE TABLE cohort_members (
    cohort_id    INTEGER NOT NULL REFERENCES cohorts (id) ON DELETE CASCADE,
    user_id      INTEGER NOT NULL REFERENCES users (id),
    added_at_ms  INTEGER NOT NULL,
    PRIMARY KEY (cohort_id, user_id)
);
CREATE INDEX cohort_members_user ON cohort_members (user_id);

CREATE TABLE devices (
    id               INTEGER PRIMARY KEY,
    site_id          INTEGER NOT NULL REFERENCES sites (id),
    code             TEXT    NOT NULL,
    trainer          TEXT    NOT NULL CHECK (trainer IN ('ankle', 'arm')),
    first_seen_at_ms INTEGER NOT NULL,
    last_seen_at_ms  INTEGER,
    UNIQUE (site_id, code)
);

-- Named, versioned model parameters. A set is immutable once a trial used it (trigger below);
-- changes are made as a new version.
CREATE TABLE parameter_sets (
    id            INTEGER PRIMARY KEY,
    name          TEXT    NOT NULL,
    version       INTEGER NOT NULL CHECK (version >= 1),
    -- `name@version`, what gateways report and trials record.
    label         TEXT    NOT NULL UNIQUE,
    trainer       TEXT    NOT NULL CHECK (trainer IN ('ankle', 'arm')),
    params_json   TEXT    NOT NULL CHECK (json_valid(params_json)),
    description   TEXT,
    created_by    INTEGER REFERENCES users (id),
    created_at_ms INTEGER NOT NULL,
    UNIQUE (name, version)
);

CREATE TABLE studies (
    id            INTEGER PRIMARY KEY,
    code          TEXT    NOT NULL UNIQUE,
    title         TEXT    NOT NULL,
    lead_site_id  INTEGER NOT NULL REFERENCES sites (id),
    created_by    INTEGER REFERENCES users (id),
    created_at_ms INTEGER NOT NULL
);

CREATE TABLE study_sites (
    study_id INTEGER NOT NULL REFERENCES studies (id) ON DELETE CASCADE,
    site_id  INTEGER NOT NULL REFERENCES sites (id),
    PRIMARY KEY (study_id, site_id)
);

-- Researchers who belong to a study and may read its de-identified data.
CREATE TABLE study_researchers (
    study_id INTEGER NOT NULL REFERENCES studies (id) ON DELETE CASCADE,
    user_id  INTEGER NOT NULL REFERENCES users (id),
    PRIMARY KEY (study_id, user_id)
);

-- Enrolled participants; research reads see only the pseudonym, never the user.
CREATE TABLE study_participants (
    study_id           INTEGER NOT NULL REFERENCES studies (id) ON DELETE CASCADE,
    user_id            INTEGER NOT NULL REFERENCES users (id),
    pseudonym          TEXT    NOT NULL,
    consent_version    TEXT    NOT NULL,
    consent_given_at_ms INTEGER NOT NULL,
    withdrawn_at_ms    INTEGER,
    enrolled_by        INTEGER REFERENCES users (id),
    PRIMARY KEY (study_id, user_id),
    UNIQUE (study_id, pseudonym)
);
CREATE INDEX study_participants_user ON study_participants (user_id);

CREATE TABLE practice_sessions (
    id            TEXT    PRIMARY KEY, -- UUIDv7
    site_id       INTEGER NOT NULL REFERENCES sites (id),
    trainee_id    INTEGER NOT NULL REFERENCES users (id),
    instructor_id INTEGER REFERENCES users (id),
    device_id     INTEGER REFERENCES devices (id),
    study_id      INTEGER REFERENCES studies (id),
    mode          TEXT    NOT NULL CHECK (mode IN ('practice', 'blind', 'disclosed', 'classification')),
    configuration TEXT    CHECK (configuration IN ('seated', 'supine')),
    -- For tests: which protocol drew the sequence (`arm-classification`, `dtr-blind`, `clonus-induction`).
    protocol      TEXT    CHECK (protocol IN ('arm-classification', 'dtr-blind', 'clonus-induction')),
    status        TEXT    NOT NULL DEFAULT 'open' CHECK (status IN ('open', 'ended')),
    started_at_ms INTEGER NOT NULL,
    ended_at_ms   INTEGER
);
CREATE INDEX practice_sessions_trainee ON practice_sessions (trainee_id, started_at_ms);
CREATE INDEX practice_sessions_site ON practice_sessions (site_id);

CREATE TABLE trials (
    id            TEXT    PRIMARY KEY, -- UUIDv7 made at the gateway
    device_id     INTEGER NOT NULL REFERENCES devices (id),
    site_id       INTEGER NOT NULL REFERENCES sites (id),
    session_id    TEXT    REFERENCES practice_sessions (id),
    trainee_id    INTEGER REFERENCES users (id),
    condition     TEXT    NOT NULL,
    parameter_set TEXT    NOT NULL, -- parameter_sets.label when the set is known to the server
    jitter_pct    REAL    NOT NULL DEFAULT 0,
    -- The per-trial variation actually drawn, as JSON (`{"param": factor, ...}`).
    jitter_json   TEXT    CHECK (jitter_json IS NULL OR json_valid(jitter_json)),
    attempt       INTEGER CHECK (attempt IS NULL OR attempt >= 1),
    configuration TEXT    CHECK (configuration IN ('seated', 'supine')),
    maneuver      TEXT,
    outcome       TEXT,
    metrics_json  TEXT    CHECK (metrics_json IS NULL OR json_valid(metrics_json)),
    judgment      TEXT,
    started_at_ms INTEGER NOT NULL,
    ended_at_ms   INTEGER,
    sample_count  INTEGER NOT NULL DEFAULT 0 CHECK (sample_count >= 0),
    tick_gaps     INTEGER NOT NULL DEFAULT 0 CHECK (tick_gaps >= 0),
    created_at_ms INTEGER NOT NULL
);
CREATE INDEX trials_device_started ON trials (device_id, started_at_ms DESC);
CREATE INDEX trials_trainee_started ON trials (trainee_id, started_at_ms DESC);
CREATE INDEX trials_site_started ON trials (site_id, started_at_ms DESC);
CREATE INDEX trials_session ON trials (session_id);

-- The stored trace apart from the trial row, so that history reads never touch blobs.
CREATE TABLE trial_traces (
    trial_id TEXT PRIMARY KEY REFERENCES trials (id) ON DELETE CASCADE,
    encoding TEXT NOT NULL, -- e.g. `cbor+zstd`
    data     BLOB NOT NULL
);

CREATE TRIGGER parameter_sets_immutable_once_used
BEFORE UPDATE ON parameter_sets
WHEN EXISTS (SELECT 1 FROM trials WHERE trials.parameter_set = OLD.label)
BEGIN
    SELECT RAISE(ABORT, 'parameter set is used by a trial and cannot change; create a new version');
END;

CREATE TRIGGER parameter_sets_undeletable_once_used
BEFORE DELETE ON parameter_sets
WHEN EXISTS (SELECT 1 FROM trials WHERE trials.parameter_set = OLD.label)
BEGIN
    SELECT RAISE(ABORT, 'parameter set is used by a trial and cannot be deleted');
END;

-- The hidden sequence of a blind or classification test. `condition` is never shown to the
-- trainee while the session is open.
CREATE TABLE test_items (
    session_id    TEXT    NOT NULL REFERENCES practice_sessions (id) ON DELETE CASCADE,
    position      INTEGER NOT NULL CHECK (position >= 1),
    condition     TEXT    NOT NULL,
    configuration TEXT    CHECK (configuration IN ('seated', 'supine')),
    trial_id      TEXT,
    presented_at_ms INTEGER,
    judgment      TEXT,
    judged_at_ms  INTEGER,
    PRIMARY KEY (session_id, position)
);

CREATE TABLE instruments (
    id            INTEGER PRIMARY KEY,
    code          TEXT    NOT NULL,
    version       INTEGER NOT NULL CHECK (version >= 1),
    title         TEXT    NOT NULL,
    description   TEXT,
    scale_min     INTEGER NOT NULL DEFAULT 1,
    scale_max     INTEGER NOT NULL DEFAULT 5,
    site_id       INTEGER REFERENCES sites (id), -- NULL: preloaded, available everywhere
    created_by    INTEGER REFERENCES users (id),
    created_at_ms INTEGER NOT NULL,
    UNIQUE (code, version)
);

CREATE TABLE instrument_items (
    id            INTEGER PRIMARY KEY,
    instrument_id INTEGER NOT NULL REFERENCES instruments (id) ON DELETE CASCADE,
    position      INTEGER NOT NULL,
    code          TEXT    NOT NULL,
    prompt        TEXT    NOT NULL,
    -- Which condition or level the item is asked about (`lead-pipe`, `dtr-3`, ...), if any.
    item_group    TEXT,
    required      INTEGER NOT NULL DEFAULT 1 CHECK (required IN (0, 1)),
    UNIQUE (instrument_id, code),
    UNIQUE (instrument_id, position)
);

CREATE TABLE scale_labels (
    instrument_id INTEGER NOT NULL REFERENCES instruments (id) ON DELETE CASCADE,
    value         INTEGER NOT NULL,
    label         TEXT    NOT NULL,
    PRIMARY KEY (instrument_id, value)
);

CREATE TABLE questionnaire_responses (
    id              INTEGER PRIMARY KEY,
    submission_id   TEXT    NOT NULL UNIQUE, -- made by the client; a retry is a duplicate
    instrument_id   INTEGER NOT NULL REFERENCES instruments (id),
    respondent_id   INTEGER NOT NULL REFERENCES users (id),
    site_id         INTEGER NOT NULL REFERENCES sites (id),
    session_id      TEXT    REFERENCES practice_sessions (id),
    configuration   TEXT    CHECK (configuration IN ('seated', 'supine')),
    parameter_set   TEXT,
    submitted_at_ms INTEGER NOT NULL
);
CREATE INDEX questionnaire_responses_respondent ON questionnaire_responses (respondent_id);
CREATE INDEX questionnaire_responses_instrument ON questionnaire_responses (instrument_id);

CREATE TABLE response_answers (
    response_id INTEGER NOT NULL REFERENCES questionnaire_responses (id) ON DELETE CASCADE,
    item_id     INTEGER NOT NULL REFERENCES instrument_items (id),
    score       INTEGER NOT NULL CHECK (score BETWEEN 1 AND 5),
    PRIMARY KEY (response_id, item_id)
);

CREATE TABLE curriculum_modules (
    id          INTEGER PRIMARY KEY,
    code        TEXT    NOT NULL UNIQUE,
    title       TEXT    NOT NULL,
    trainer     TEXT    NOT NULL CHECK (trainer IN ('ankle', 'arm')),
    position    INTEGER NOT NULL,
    description TEXT    NOT NULL
);

CREATE TABLE mastery_criteria (
    id          INTEGER PRIMARY KEY,
    module_id   INTEGER NOT NULL REFERENCES curriculum_modules (id) ON DELETE CASCADE,
    code        TEXT    NOT NULL,
    description TEXT    NOT NULL,
    -- How the value is computed from the record (see server/src/db/curriculum.rs).
    metric      TEXT    NOT NULL CHECK (metric IN ('practice_trials', 'test_agreement_pct', 'sustained_clonus')),
    protocol    TEXT,
    threshold   REAL    NOT NULL,
    UNIQUE (module_id, code)
);

CREATE TABLE curriculum_progress (
    user_id       INTEGER NOT NULL REFERENCES users (id),
    criterion_id  INTEGER NOT NULL REFERENCES mastery_criteria (id),
    value         REAL    NOT NULL,
    met           INTEGER NOT NULL CHECK (met IN (0, 1)),
    updated_at_ms INTEGER NOT NULL,
    PRIMARY KEY (user_id, criterion_id)
);

-- Every change: who, when, what, before and after (JSON).
CREATE TABLE audit_log (
    id          INTEGER PRIMARY KEY,
    at_ms       INTEGER NOT NULL,
    actor_id    INTEGER REFERENCES users (id), -- NULL: the server itself (ingest, seeding)
    action      TEXT    NOT NULL,
    entity      TEXT    NOT NULL,
    entity_id   TEXT    NOT NULL,
    before_json TEXT,
    after_json  TEXT
);
CREATE INDEX audit_log_entity ON audit_log (entity, entity_id);
