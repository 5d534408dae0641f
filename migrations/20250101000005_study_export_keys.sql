-- The per-study secret that keys the pseudonymous participant ids of de-identified study
-- exports (HMAC-SHA256 of the user id). Made on the first export, never shown to anyone, and
-- kept here so that a study's exports stay linkable across downloads. Deleting a study's row
-- here re-keys its exports.
CREATE TABLE study_export_keys (
    study_id      INTEGER PRIMARY KEY REFERENCES studies (id) ON DELETE CASCADE,
    secret        BLOB    NOT NULL CHECK (length(secret) = 32),
    created_at_ms INTEGER NOT NULL
);

-- Analytics read test items by protocol and trials by parameter set.
CREATE INDEX practice_sessions_protocol ON practice_sessions (protocol, status);
CREATE INDEX questionnaire_responses_parameter_set ON questionnaire_responses (parameter_set);
