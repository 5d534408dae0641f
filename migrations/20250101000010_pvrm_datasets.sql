-- Recording datasets (pvrm, issue 20) uploaded to a study, the state of their analysis and
-- its result. A row exists only for an upload that passed the zip guard and the recording
-- format's validation; a refused upload leaves nothing.
CREATE TABLE pvrm_datasets (
    id              INTEGER PRIMARY KEY,
    study_id        INTEGER NOT NULL REFERENCES studies (id),
    uploaded_by     INTEGER NOT NULL REFERENCES users (id),
    file_name       TEXT    NOT NULL,
    -- The library's SHA-256 over the dataset's files (paths and bytes), hex.
    dataset_sha256  TEXT    NOT NULL,
    size_bytes      INTEGER NOT NULL CHECK (size_bytes >= 0),
    status          TEXT    NOT NULL CHECK (status IN ('queued', 'running', 'done', 'failed')),
    progress_done   INTEGER NOT NULL DEFAULT 0,
    progress_total  INTEGER NOT NULL DEFAULT 0,
    error           TEXT,
    -- The summary tables the API serves (`protocol::api::DatasetResult`).
    result_json     TEXT    CHECK (result_json IS NULL OR json_valid(result_json)),
    -- `{dataset_sha256, levels}`: what `pvrm::parameter_set` is made from.
    levels_json     TEXT    CHECK (levels_json IS NULL OR json_valid(levels_json)),
    created_at_ms   INTEGER NOT NULL,
    finished_at_ms  INTEGER
);
CREATE INDEX pvrm_datasets_study ON pvrm_datasets (study_id, id);

-- Each stretch trial's plotting series (100 Hz), written with the result; `n` is the trial's
-- index in the result's trial table.
CREATE TABLE pvrm_dataset_series (
    dataset_id  INTEGER NOT NULL REFERENCES pvrm_datasets (id) ON DELETE CASCADE,
    n           INTEGER NOT NULL,
    series_json TEXT    NOT NULL CHECK (json_valid(series_json)),
    PRIMARY KEY (dataset_id, n)
);

-- A parameter set made on the server (from a dataset's analysis) has no built-in file on the
-- gateways: its own text in the gateway's parameter-file format travels with the command
-- that selects it (`SelectCondition.parameter_set_toml`). NULL for every other set.
ALTER TABLE parameter_sets ADD COLUMN gateway_toml TEXT;
-- The dataset a set was made from, when it was.
ALTER TABLE parameter_sets ADD COLUMN source_dataset_id INTEGER REFERENCES pvrm_datasets (id);
