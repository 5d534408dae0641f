-- Device identity (issue 15): who may speak for a device. A device is enrolled with the public
-- half of its Ed25519 signing key; its certificate comes from the site CA in the data dir.
-- Enrolling again (key rotation) revokes the previous row, so history stays; at most one row
-- per device is current.
CREATE TABLE device_enrolments (
    id              INTEGER PRIMARY KEY,
    site_code       TEXT    NOT NULL,
    device_code     TEXT    NOT NULL,
    trainer         TEXT    CHECK (trainer IN ('ankle', 'arm')),
    signing_key_hex TEXT    NOT NULL CHECK (length(signing_key_hex) = 64),
    enrolled_at_ms  INTEGER NOT NULL,
    revoked_at_ms   INTEGER,
    revoked_reason  TEXT
);
CREATE UNIQUE INDEX device_enrolments_current
    ON device_enrolments (site_code, device_code) WHERE revoked_at_ms IS NULL;
CREATE INDEX device_enrolments_key ON device_enrolments (signing_key_hex);
