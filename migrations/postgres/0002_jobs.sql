-- The job queue. A job is a row: claimed by one worker at a time under a lease that the
-- worker renews by heartbeat; an expired lease puts the job back in the queue.
CREATE TABLE jobs (
    id               TEXT PRIMARY KEY NOT NULL,
    kind             TEXT NOT NULL,
    params           TEXT NOT NULL,
    inputs           TEXT NOT NULL,
    result_key       TEXT NOT NULL,
    state            TEXT NOT NULL,
    priority         BIGINT NOT NULL,
    attempts         BIGINT NOT NULL,
    max_attempts     BIGINT NOT NULL,
    run_after_ms     BIGINT NOT NULL,
    lease_owner      TEXT,
    lease_expires_ms BIGINT,
    heartbeat_ms     BIGINT,
    progress_done    BIGINT NOT NULL,
    progress_total   BIGINT NOT NULL,
    progress_stage   TEXT,
    progress_message TEXT,
    last_error       TEXT,
    created_ms       BIGINT NOT NULL,
    updated_ms       BIGINT NOT NULL,
    finished_ms      BIGINT
);
-- Claims scan queued jobs by priority, then age; lease expiry scans running jobs.
CREATE INDEX jobs_claim ON jobs(state, priority DESC, id);
CREATE INDEX jobs_lease ON jobs(state, lease_expires_ms);

-- Results, keyed by what produced them: (kind, input hashes, parameters, algorithm version).
-- A re-run after a crash or a duplicate submission writes the same row again.
CREATE TABLE job_results (
    key        TEXT PRIMARY KEY NOT NULL,
    kind       TEXT NOT NULL,
    job_id     TEXT NOT NULL,
    data       TEXT NOT NULL,
    created_ms BIGINT NOT NULL,
    updated_ms BIGINT NOT NULL
);
