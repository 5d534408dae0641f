-- Each audit row is chained to the one before it: `hash` = SHA-256 over the row's fields and
-- the previous row's hash (`server audit verify` recomputes the chain). Rows written before
-- this migration have no hash; the chain starts at the first row that has one, and every row
-- after it must have one.
ALTER TABLE audit_log ADD COLUMN prev_hash TEXT;
ALTER TABLE audit_log ADD COLUMN hash TEXT;

-- Once the chain has begun, a row without a hash is refused.
CREATE TRIGGER audit_log_chained
BEFORE INSERT ON audit_log
WHEN NEW.hash IS NULL AND EXISTS (SELECT 1 FROM audit_log WHERE hash IS NOT NULL)
BEGIN
    SELECT RAISE(ABORT, 'an audit row must be chained');
END;

-- Accounts: an administrator disables a user (their sessions end, their logins are refused)
-- and re-enables them; a session ends after a spell without use as well as at its expiry.
ALTER TABLE users ADD COLUMN disabled_at_ms INTEGER;
ALTER TABLE auth_sessions ADD COLUMN last_seen_at_ms INTEGER;
