-- Webhooks: callback URLs an admin registers to hear when jobs end. Kept column-for-column
-- identical to migrations/sqlite/0004_webhooks.sql.

-- One registered callback. `secret` is kept in clear because the server must sign with it
-- (HMAC-SHA256); it is returned only by the request that creates the webhook. A webhook with
-- `token_id` hears only of jobs enqueued by that token; with `session_id`, only of jobs
-- whose inputs include a blob of an asset in that session; with neither, of every job.
CREATE TABLE webhooks (
    id          TEXT PRIMARY KEY NOT NULL,
    url         TEXT NOT NULL,
    secret      TEXT NOT NULL,
    token_id    TEXT REFERENCES tokens(id) ON DELETE CASCADE,
    session_id  TEXT REFERENCES sessions(id) ON DELETE CASCADE,
    description TEXT,
    created_by  TEXT NOT NULL,
    created_ms  BIGINT NOT NULL
);

-- The outbox: one row per (webhook, ended job), inserted in the transaction that ends the
-- job, so an event is never lost when a process dies. A sender claims a due row under a
-- lease (as workers claim jobs), posts it, and records the attempt.
CREATE TABLE webhook_deliveries (
    id               TEXT PRIMARY KEY NOT NULL,
    webhook_id       TEXT NOT NULL REFERENCES webhooks(id) ON DELETE CASCADE,
    job_id           TEXT NOT NULL,
    event            TEXT NOT NULL,
    payload          TEXT NOT NULL,
    state            TEXT NOT NULL,
    attempts         BIGINT NOT NULL,
    next_attempt_ms  BIGINT NOT NULL,
    lease_owner      TEXT,
    lease_expires_ms BIGINT,
    created_ms       BIGINT NOT NULL,
    updated_ms       BIGINT NOT NULL,
    finished_ms      BIGINT
);
CREATE INDEX webhook_deliveries_due ON webhook_deliveries(state, next_attempt_ms);
CREATE INDEX webhook_deliveries_webhook ON webhook_deliveries(webhook_id);

-- The delivery log: one row per attempt to post an event, kept after the event is delivered.
CREATE TABLE webhook_attempts (
    id          TEXT PRIMARY KEY NOT NULL,
    delivery_id TEXT NOT NULL REFERENCES webhook_deliveries(id) ON DELETE CASCADE,
    webhook_id  TEXT NOT NULL REFERENCES webhooks(id) ON DELETE CASCADE,
    attempt     BIGINT NOT NULL,
    status_code BIGINT,
    error       TEXT,
    started_ms  BIGINT NOT NULL,
    finished_ms BIGINT NOT NULL
);
CREATE INDEX webhook_attempts_webhook ON webhook_attempts(webhook_id, id);
CREATE INDEX webhook_attempts_delivery ON webhook_attempts(delivery_id);
