-- Motions: what an import (or, later, a pose estimate) made of a take's data. The motion itself
-- is the Orchesis motion JSON, stored as a content-addressed blob (sha256); this row describes it.
-- source_key is the result key of the job that made it, so a re-run replaces the row (same id)
-- instead of adding a second one.
CREATE TABLE motions (
    id          TEXT PRIMARY KEY NOT NULL,
    take_id     TEXT NOT NULL REFERENCES takes(id) ON DELETE CASCADE,
    asset_id    TEXT REFERENCES assets(id) ON DELETE SET NULL,
    source_key  TEXT NOT NULL UNIQUE,
    name        TEXT NOT NULL,
    format      TEXT NOT NULL,
    data_kind   TEXT NOT NULL,
    fps         DOUBLE PRECISION NOT NULL,
    frame_count INTEGER NOT NULL,
    joint_count INTEGER NOT NULL,
    duration_ms INTEGER NOT NULL,
    sha256      TEXT NOT NULL REFERENCES blobs(sha256),
    size        INTEGER NOT NULL,
    warnings    TEXT NOT NULL,
    -- The Labanotation score of the motion (score JSON blob), once a notate job has made it.
    score_sha256 TEXT REFERENCES blobs(sha256),
    version     INTEGER NOT NULL,
    created_ms  INTEGER NOT NULL,
    updated_ms  INTEGER NOT NULL
);
CREATE INDEX motions_take ON motions(take_id);
CREATE INDEX motions_asset ON motions(asset_id);

-- The take a job works on, when it works on one (an import of one of its assets, …), so that
-- `GET /api/v1/jobs?take=` can list a take's jobs.
ALTER TABLE jobs ADD COLUMN take_id TEXT REFERENCES takes(id) ON DELETE SET NULL;
CREATE INDEX jobs_take ON jobs(take_id);
