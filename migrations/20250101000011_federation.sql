-- Multi-site studies (issue 16): each study has a global id shared with central and every
-- site, and whether this site sends its records to central; the outbox of de-identified
-- records waiting for central's sealed ack, and the records central refused for good.

-- SQLite cannot add a column with a non-constant default, so existing studies get their
-- UUID (v4 form, from random bytes) here and new ones theirs from the server (UUIDv7).
ALTER TABLE studies ADD COLUMN global_id TEXT;
UPDATE studies SET global_id = lower(
    hex(randomblob(4)) || '-' || hex(randomblob(2)) || '-4' || substr(hex(randomblob(2)), 2) || '-' ||
    substr('89ab', 1 + (abs(random()) % 4), 1) || substr(hex(randomblob(2)), 2) || '-' || hex(randomblob(6)))
WHERE global_id IS NULL;
CREATE UNIQUE INDEX studies_global_id ON studies (global_id);
-- A study inserted without one (a fixture, an older tool) gets one too.
CREATE TRIGGER studies_global_id_made AFTER INSERT ON studies WHEN NEW.global_id IS NULL
BEGIN
    UPDATE studies SET global_id = lower(
        hex(randomblob(4)) || '-' || hex(randomblob(2)) || '-4' || substr(hex(randomblob(2)), 2) || '-' ||
        substr('89ab', 1 + (abs(random()) % 4), 1) || substr(hex(randomblob(2)), 2) || '-' || hex(randomblob(6)))
    WHERE id = NEW.id;
END;
-- Only a federated study's records enter the outbox.
ALTER TABLE studies ADD COLUMN federated INTEGER NOT NULL DEFAULT 0 CHECK (federated IN (0, 1));

-- One row per record to deliver, written in the transaction of the row it mirrors. `payload`
-- is the CBOR of the `protocol::fed::FedRecord` (already de-identified: the study
-- pseudonym, no name, e-mail or user id). `entity` names what it mirrors (a trial id,
-- `session/position`, …) so that one thing is queued once per study.
CREATE TABLE fed_outbox (
    seq           INTEGER PRIMARY KEY AUTOINCREMENT,
    record_id     TEXT    NOT NULL UNIQUE,
    study_id      INTEGER NOT NULL REFERENCES studies (id),
    site          TEXT    NOT NULL,
    kind          TEXT    NOT NULL CHECK (kind IN ('participant', 'trial', 'judgment', 'response', 'session', 'withdrawal')),
    entity        TEXT    NOT NULL,
    payload       BLOB    NOT NULL,
    created_at_ms INTEGER NOT NULL,
    attempts      INTEGER NOT NULL DEFAULT 0,
    last_error    TEXT,
    UNIQUE (study_id, kind, entity)
);

-- Records central refused for good (`permanent`), kept with why.
CREATE TABLE fed_dead_letters (
    record_id     TEXT    PRIMARY KEY,
    study_id      INTEGER NOT NULL,
    site          TEXT    NOT NULL,
    kind          TEXT    NOT NULL,
    entity        TEXT    NOT NULL,
    payload       BLOB    NOT NULL,
    reason        TEXT    NOT NULL,
    created_at_ms INTEGER NOT NULL,
    buried_at_ms  INTEGER NOT NULL
);
