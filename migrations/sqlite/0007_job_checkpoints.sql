-- Checkpoints of long jobs (pose estimation runs minutes to hours): how far a job got and what it
-- needs to continue, so that a retry after a crash, in any process, resumes instead of starting
-- again. Keyed like job_results, by the job's result key (kind, inputs, parameters, algorithm
-- version): equal keys compute equal things, so any run of the key may continue any other's.
-- `done` only grows (a late writer cannot take a checkpoint back); the row is deleted once the
-- job's result is stored. The bulky part of a checkpoint lives in blobs that `data` names.
CREATE TABLE job_checkpoints (
    key        TEXT PRIMARY KEY NOT NULL,
    job_id     TEXT NOT NULL,
    done       INTEGER NOT NULL,
    data       TEXT NOT NULL,
    created_ms INTEGER NOT NULL,
    updated_ms INTEGER NOT NULL
);
