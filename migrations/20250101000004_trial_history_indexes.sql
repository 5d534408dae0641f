-- Trial history reads are "newest first, ties by id": indexes in exactly that order let
-- SQLite walk the index and stop after `limit` rows instead of sorting the whole history.

DROP INDEX trials_device_started;
DROP INDEX trials_trainee_started;
DROP INDEX trials_site_started;
CREATE INDEX trials_device_history ON trials (device_id, started_at_ms DESC, id DESC);
CREATE INDEX trials_trainee_history ON trials (trainee_id, started_at_ms DESC, id DESC);
CREATE INDEX trials_site_history ON trials (site_id, started_at_ms DESC, id DESC);
CREATE INDEX trials_history ON trials (started_at_ms DESC, id DESC);
