-- The coordinating centre's store of multi-site studies (PostgreSQL). Everything here came
-- from a site already de-identified: participants are study pseudonyms, never names, e-mails
-- or user ids (there are no such columns). Times are `timestamptz`, exact to the millisecond.

-- The sites that may send records, each with its server's public signing key (Ed25519, hex):
-- a record is believed only under that key, whatever certificate carried it.
CREATE TABLE sites (
    code           text        PRIMARY KEY CHECK (code ~ '^[a-z0-9_-]{1,64}$'),
    name           text        NOT NULL,
    server_key_hex text        NOT NULL CHECK (server_key_hex ~ '^[0-9a-f]{64}$'),
    registered_at  timestamptz NOT NULL DEFAULT now(),
    revoked_at     timestamptz
);

-- Studies by their global id, the same at central and at every participating site.
CREATE TABLE studies (
    id            uuid        PRIMARY KEY,
    code          text        NOT NULL UNIQUE,
    title         text        NOT NULL,
    -- What a withdrawal does to the participant's records here: deleted, or kept and
    -- excluded from every read.
    on_withdrawal text        NOT NULL DEFAULT 'delete' CHECK (on_withdrawal IN ('delete', 'exclude')),
    created_at    timestamptz NOT NULL DEFAULT now()
);

CREATE TABLE study_sites (
    study_id uuid NOT NULL REFERENCES studies (id) ON DELETE CASCADE,
    site     text NOT NULL REFERENCES sites (code),
    PRIMARY KEY (study_id, site)
);

-- A participant is a pseudonym of one study at one site. The profile is what the site's study
-- export gives researchers (consent, job title, degree, experience), nothing more.
CREATE TABLE participants (
    study_id              uuid        NOT NULL REFERENCES studies (id),
    pseudonym             text        NOT NULL CHECK (pseudonym ~ '^S-[0-9a-f]{24}$'),
    site                  text        NOT NULL REFERENCES sites (code),
    consent_version       text,
    consent_given_at      timestamptz,
    job_title             text,
    degree                text,
    experience_years      integer,
    assessments_per_month integer,
    withdrawn_at          timestamptz,
    PRIMARY KEY (study_id, pseudonym)
);
CREATE INDEX participants_site ON participants (site);

-- The ledger of every record accepted, by the id the site gave it, with the SHA-256 of its
-- content (the CBOR of the decoded record). It is what makes delivery exactly once: an id
-- offered again with the same hash is acknowledged, with another hash refused. Rows stay when
-- a withdrawal deletes the content, so that a record offered again is not stored again.
CREATE TABLE fed_records (
    record_id      uuid        PRIMARY KEY,
    site           text        NOT NULL REFERENCES sites (code),
    study_id       uuid        NOT NULL REFERENCES studies (id),
    pseudonym      text        NOT NULL,
    kind           text        NOT NULL CHECK (kind IN ('participant', 'trial', 'judgment', 'response', 'session', 'withdrawal')),
    content_sha256 bytea       NOT NULL CHECK (length(content_sha256) = 32),
    received_at    timestamptz NOT NULL DEFAULT now()
);
CREATE INDEX fed_records_site ON fed_records (site, received_at);

CREATE TABLE trials (
    trial_id          uuid             PRIMARY KEY,
    record_id         uuid             NOT NULL UNIQUE REFERENCES fed_records (record_id),
    study_id          uuid             NOT NULL,
    site              text             NOT NULL,
    pseudonym         text             NOT NULL,
    device            text             NOT NULL,
    trainer           text             NOT NULL CHECK (trainer IN ('ankle', 'arm')),
    session_id        uuid,
    mode              text,
    condition         text             NOT NULL,
    parameter_set     text             NOT NULL,
    jitter_pct        double precision NOT NULL,
    jitter            jsonb            NOT NULL,
    attempt           integer,
    configuration     text,
    maneuver          text,
    outcome           text,
    summary           jsonb            NOT NULL,
    started_at        timestamptz      NOT NULL,
    ended_at          timestamptz,
    sample_count      bigint           NOT NULL CHECK (sample_count >= 0),
    tick_gaps         bigint           NOT NULL CHECK (tick_gaps >= 0),
    FOREIGN KEY (study_id, pseudonym) REFERENCES participants (study_id, pseudonym)
);
CREATE INDEX trials_study_site ON trials (study_id, site, started_at);
CREATE INDEX trials_participant ON trials (study_id, pseudonym);

-- The stored trace apart from the row, so that analytics never read blobs.
CREATE TABLE trial_traces (
    trial_id uuid  PRIMARY KEY REFERENCES trials (trial_id) ON DELETE CASCADE,
    encoding text  NOT NULL,
    data     bytea NOT NULL
);

CREATE TABLE test_items (
    session_id      uuid        NOT NULL,
    position        integer     NOT NULL CHECK (position >= 1),
    record_id       uuid        NOT NULL UNIQUE REFERENCES fed_records (record_id),
    study_id        uuid        NOT NULL,
    site            text        NOT NULL,
    pseudonym       text        NOT NULL,
    protocol        text,
    condition       text        NOT NULL,
    judgment        text,
    configuration   text,
    trial_id        uuid,
    presented_at    timestamptz,
    judged_at       timestamptz,
    PRIMARY KEY (session_id, position),
    FOREIGN KEY (study_id, pseudonym) REFERENCES participants (study_id, pseudonym)
);
CREATE INDEX test_items_participant ON test_items (study_id, pseudonym);

CREATE TABLE responses (
    site               text        NOT NULL,
    submission_id      text        NOT NULL,
    record_id          uuid        NOT NULL UNIQUE REFERENCES fed_records (record_id),
    study_id           uuid        NOT NULL,
    pseudonym          text        NOT NULL,
    instrument         text        NOT NULL,
    instrument_version integer     NOT NULL,
    scale_min          smallint    NOT NULL,
    scale_max          smallint    NOT NULL,
    session_id         uuid,
    configuration      text,
    parameter_set      text,
    submitted_at       timestamptz NOT NULL,
    PRIMARY KEY (site, submission_id),
    FOREIGN KEY (study_id, pseudonym) REFERENCES participants (study_id, pseudonym)
);
CREATE INDEX responses_participant ON responses (study_id, pseudonym);

CREATE TABLE response_answers (
    site          text     NOT NULL,
    submission_id text     NOT NULL,
    item          text     NOT NULL,
    item_group    text,
    score         smallint NOT NULL,
    PRIMARY KEY (site, submission_id, item),
    FOREIGN KEY (site, submission_id) REFERENCES responses (site, submission_id) ON DELETE CASCADE
);

CREATE TABLE sessions (
    session_id    uuid        PRIMARY KEY,
    record_id     uuid        NOT NULL UNIQUE REFERENCES fed_records (record_id),
    study_id      uuid        NOT NULL,
    site          text        NOT NULL,
    pseudonym     text        NOT NULL,
    device        text,
    mode          text        NOT NULL,
    protocol      text,
    configuration text,
    started_at    timestamptz NOT NULL,
    ended_at      timestamptz,
    FOREIGN KEY (study_id, pseudonym) REFERENCES participants (study_id, pseudonym)
);
CREATE INDEX sessions_participant ON sessions (study_id, pseudonym);

-- Withdrawals received, and what they did here.
CREATE TABLE withdrawals (
    record_id        uuid        PRIMARY KEY REFERENCES fed_records (record_id),
    study_id         uuid        NOT NULL,
    site             text        NOT NULL,
    pseudonym        text        NOT NULL,
    withdrawn_at     timestamptz NOT NULL,
    received_at      timestamptz NOT NULL DEFAULT now(),
    action           text        NOT NULL CHECK (action IN ('deleted', 'excluded')),
    records_affected bigint      NOT NULL
);

-- Every change of consequence: who (a site's server by its signer name, or a person at
-- central), when, what. Append-only: the triggers below refuse updates, deletes and truncation.
CREATE TABLE audit (
    id        bigserial   PRIMARY KEY,
    at        timestamptz NOT NULL DEFAULT now(),
    actor     text        NOT NULL,
    action    text        NOT NULL,
    entity    text        NOT NULL,
    entity_id text        NOT NULL,
    detail    jsonb
);
CREATE INDEX audit_entity ON audit (entity, entity_id);

CREATE FUNCTION audit_is_append_only() RETURNS trigger LANGUAGE plpgsql AS $$
BEGIN
    RAISE EXCEPTION 'the audit trail is append-only';
END
$$;

CREATE TRIGGER audit_no_update_or_delete BEFORE UPDATE OR DELETE ON audit
    FOR EACH ROW EXECUTE FUNCTION audit_is_append_only();
CREATE TRIGGER audit_no_truncate BEFORE TRUNCATE ON audit
    FOR EACH STATEMENT EXECUTE FUNCTION audit_is_append_only();
