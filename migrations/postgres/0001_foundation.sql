-- Foundation schema (PostgreSQL). Kept column-for-column identical to migrations/sqlite:
-- ids are UUID text, times are integer milliseconds since the Unix epoch (UTC), JSON is text.
-- Each mutable row carries `version`, bumped on every update; the API exposes it as the ETag.

CREATE TABLE performers (
    id          TEXT PRIMARY KEY NOT NULL,
    name        TEXT NOT NULL,
    birth_year  BIGINT,
    notes       TEXT,
    version     BIGINT NOT NULL,
    created_ms  BIGINT NOT NULL,
    updated_ms  BIGINT NOT NULL
);

CREATE TABLE works (
    id            TEXT PRIMARY KEY NOT NULL,
    title         TEXT NOT NULL,
    choreographer TEXT,
    tradition     TEXT,
    genre         TEXT,
    notes         TEXT,
    version       BIGINT NOT NULL,
    created_ms    BIGINT NOT NULL,
    updated_ms    BIGINT NOT NULL
);

CREATE TABLE sessions (
    id                TEXT PRIMARY KEY NOT NULL,
    title             TEXT NOT NULL,
    date              TEXT,
    place             TEXT,
    studio            TEXT,
    notes             TEXT,
    work_id           TEXT REFERENCES works(id) ON DELETE SET NULL,
    performer_ids     TEXT NOT NULL,
    licence           TEXT,
    performer_consent BIGINT NOT NULL,
    embargo_until     TEXT,
    version           BIGINT NOT NULL,
    created_ms        BIGINT NOT NULL,
    updated_ms        BIGINT NOT NULL
);
CREATE INDEX sessions_work ON sessions(work_id);
CREATE INDEX sessions_date ON sessions(date);

-- Which performers appear in a session; maintained with `sessions.performer_ids` in one transaction.
CREATE TABLE session_performers (
    session_id   TEXT NOT NULL REFERENCES sessions(id) ON DELETE CASCADE,
    performer_id TEXT NOT NULL REFERENCES performers(id),
    PRIMARY KEY (session_id, performer_id)
);
CREATE INDEX session_performers_performer ON session_performers(performer_id);

CREATE TABLE takes (
    id             TEXT PRIMARY KEY NOT NULL,
    session_id     TEXT NOT NULL REFERENCES sessions(id) ON DELETE CASCADE,
    name           TEXT NOT NULL,
    fps            DOUBLE PRECISION,
    frame_count    BIGINT,
    start_timecode TEXT,
    notes          TEXT,
    version        BIGINT NOT NULL,
    created_ms     BIGINT NOT NULL,
    updated_ms     BIGINT NOT NULL
);
CREATE INDEX takes_session ON takes(session_id);

CREATE TABLE cameras (
    id                TEXT PRIMARY KEY NOT NULL,
    take_id           TEXT NOT NULL REFERENCES takes(id) ON DELETE CASCADE,
    name              TEXT NOT NULL,
    width             BIGINT NOT NULL,
    height            BIGINT NOT NULL,
    intrinsics        TEXT NOT NULL,
    distortion_model  TEXT NOT NULL,
    distortion        TEXT NOT NULL,
    world_from_camera TEXT NOT NULL,
    version           BIGINT NOT NULL,
    created_ms        BIGINT NOT NULL,
    updated_ms        BIGINT NOT NULL,
    UNIQUE (take_id, name)
);

CREATE TABLE blobs (
    sha256     TEXT PRIMARY KEY NOT NULL,
    size       BIGINT NOT NULL,
    created_ms BIGINT NOT NULL
);

CREATE TABLE assets (
    id            TEXT PRIMARY KEY NOT NULL,
    take_id       TEXT NOT NULL REFERENCES takes(id) ON DELETE CASCADE,
    camera_id     TEXT REFERENCES cameras(id) ON DELETE SET NULL,
    kind          TEXT NOT NULL,
    name          TEXT NOT NULL,
    sha256        TEXT NOT NULL REFERENCES blobs(sha256),
    media_type    TEXT NOT NULL,
    size          BIGINT NOT NULL,
    original_name TEXT,
    version       BIGINT NOT NULL,
    created_ms    BIGINT NOT NULL,
    updated_ms    BIGINT NOT NULL,
    UNIQUE (take_id, name)
);
CREATE INDEX assets_sha256 ON assets(sha256);

-- tus uploads in flight. The byte offset is not stored here: it is the length of the
-- upload's file on disk, which is what has been durably written.
CREATE TABLE uploads (
    id          TEXT PRIMARY KEY NOT NULL,
    take_id     TEXT NOT NULL REFERENCES takes(id) ON DELETE CASCADE,
    camera_id   TEXT REFERENCES cameras(id) ON DELETE SET NULL,
    kind        TEXT NOT NULL,
    name        TEXT NOT NULL,
    media_type  TEXT NOT NULL,
    length      BIGINT NOT NULL,
    sha256      TEXT,
    metadata    TEXT NOT NULL,
    asset_id    TEXT REFERENCES assets(id) ON DELETE SET NULL,
    token_id    TEXT,
    expires_ms  BIGINT NOT NULL,
    created_ms  BIGINT NOT NULL
);
CREATE INDEX uploads_expires ON uploads(expires_ms);

CREATE TABLE tokens (
    id         TEXT PRIMARY KEY NOT NULL,
    name       TEXT NOT NULL,
    hash       TEXT NOT NULL UNIQUE,
    scopes     TEXT NOT NULL,
    created_ms BIGINT NOT NULL,
    revoked_ms BIGINT
);

CREATE TABLE audit_log (
    seq       BIGSERIAL PRIMARY KEY,
    at_ms     BIGINT NOT NULL,
    actor     TEXT NOT NULL,
    action    TEXT NOT NULL,
    entity    TEXT NOT NULL,
    entity_id TEXT NOT NULL,
    detail    TEXT
);
CREATE INDEX audit_log_entity ON audit_log(entity, entity_id);

-- One-off facts about the store itself, e.g. that the first admin token was issued.
CREATE TABLE store_meta (
    key   TEXT PRIMARY KEY NOT NULL,
    value TEXT NOT NULL
);
