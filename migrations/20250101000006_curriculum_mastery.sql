-- Curriculum, restructured (issue 8): modules with prerequisites, mastery criteria as typed
-- rules with JSON parameters (`server/src/curriculum`), per-cohort overrides edited by
-- instructors, and stored progress per trainee and cohort, recomputed when trials land.
-- The old criteria (counts of practice trials, best test agreement) and their progress rows
-- are replaced; progress is derived data and is recomputed on the next read.

DROP TABLE curriculum_progress;
DROP TABLE mastery_criteria;
DELETE FROM curriculum_modules;

INSERT INTO curriculum_modules (id, code, title, trainer, position, description) VALUES
 (1, 'clonus', 'Ankle clonus — trigger and sustain', 'ankle', 1,
  'Dorsiflex faster than 200 °/s with the hand on the forefoot and the foot not inverted, then hold more than 3 Nm so the clonus goes on (seed ch. 2).'),
 (2, 'achilles-reflex', 'Achilles reflex grading', 'ankle', 2,
  'Tap the Achilles tendon on its sweet spot with the ankle between neutral and 10° dorsiflexion, and grade the reflex DTR 2–4 in a blind test (seed ch. 3).'),
 (3, 'rigidity-vs-spasticity', 'Rigidity versus spasticity', 'arm', 3,
  'Tell healthy tone, lead-pipe and cogwheel rigidity and biceps or triceps spasticity apart by feel, in a classification test of all 15 conditions (seed ch. 4).'),
 (4, 'spasticity-severity', 'Severity grading within spasticity', 'arm', 4,
  'Separate mild (MAS 1–2) from severe (MAS 3–4) spasticity.');

CREATE TABLE curriculum_prerequisites (
    module_id          INTEGER NOT NULL REFERENCES curriculum_modules (id) ON DELETE CASCADE,
    requires_module_id INTEGER NOT NULL REFERENCES curriculum_modules (id) ON DELETE CASCADE,
    PRIMARY KEY (module_id, requires_module_id),
    CHECK (module_id <> requires_module_id)
);
INSERT INTO curriculum_prerequisites (module_id, requires_module_id) VALUES (4, 3);

CREATE TABLE curriculum_criteria (
    id          INTEGER PRIMARY KEY,
    module_id   INTEGER NOT NULL REFERENCES curriculum_modules (id) ON DELETE CASCADE,
    code        TEXT    NOT NULL UNIQUE,
    description TEXT    NOT NULL,
    kind        TEXT    NOT NULL CHECK (kind IN ('sustained_clonus', 'blind_test', 'classification', 'severity_separation')),
    -- The test protocol whose sessions the rule reads, if any.
    protocol    TEXT    CHECK (protocol IS NULL OR protocol IN ('arm-classification', 'dtr-blind', 'clonus-induction')),
    -- The default parameters; a cohort may override them (cohort_criteria).
    params_json TEXT    NOT NULL CHECK (json_valid(params_json))
);

INSERT INTO curriculum_criteria (id, module_id, code, description, kind, protocol, params_json) VALUES
 (1, 1, 'clonus-sustained', 'Sustained clonus within 2 attempts in both configurations (seated, supine), in 3 separate sessions',
  'sustained_clonus', NULL, '{"configurations":["seated","supine"],"max_attempts":2,"sessions":3}'),
 (2, 2, 'dtr-blind', 'A blind 9-trial DTR test with at least 8 graded right',
  'blind_test', 'dtr-blind', '{"items":9,"min_correct":8}'),
 (3, 3, 'arm-classification', 'A 15-condition classification test with at least 87 % of behaviours named right',
  'classification', 'arm-classification', '{"items":15,"min_accuracy_pct":87.0}'),
 (4, 4, 'severity-separation', 'Mild (MAS 1–2) and severe (MAS 3–4) spasticity told apart in at least 90 % of 10 consecutive judged trials',
  'severity_separation', NULL, '{"window":10,"min_pct":90.0}');

CREATE TABLE cohort_criteria (
    cohort_id     INTEGER NOT NULL REFERENCES cohorts (id) ON DELETE CASCADE,
    criterion_id  INTEGER NOT NULL REFERENCES curriculum_criteria (id) ON DELETE CASCADE,
    params_json   TEXT    NOT NULL CHECK (json_valid(params_json)),
    updated_by    INTEGER REFERENCES users (id),
    updated_at_ms INTEGER NOT NULL,
    PRIMARY KEY (cohort_id, criterion_id)
);

-- `cohort_id` 0: the default criteria (a trainee outside any cohort, or the own view).
CREATE TABLE curriculum_progress (
    user_id       INTEGER NOT NULL REFERENCES users (id),
    cohort_id     INTEGER NOT NULL,
    criterion_id  INTEGER NOT NULL REFERENCES curriculum_criteria (id) ON DELETE CASCADE,
    value         REAL    NOT NULL,
    threshold     REAL    NOT NULL,
    met           INTEGER NOT NULL CHECK (met IN (0, 1)),
    detail        TEXT    NOT NULL,
    updated_at_ms INTEGER NOT NULL,
    PRIMARY KEY (user_id, cohort_id, criterion_id)
);
CREATE INDEX curriculum_progress_cohort ON curriculum_progress (cohort_id, user_id);

-- Judged test items by trainee in time order: what the rules read.
CREATE INDEX test_items_judged ON test_items (session_id, judged_at_ms) WHERE judgment IS NOT NULL;
