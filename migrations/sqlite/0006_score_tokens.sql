-- Search by Laban symbols. Each motion's score as token streams (crates/laban `Tokens::encode`,
-- run-length bytes, a few kB per minute); every server builds its in-memory n-gram index from
-- these rows and keeps it current by watching (row count, max seq).
CREATE TABLE score_tokens (
    motion_id TEXT PRIMARY KEY NOT NULL REFERENCES motions(id) ON DELETE CASCADE,
    seq       BIGINT NOT NULL,
    tokens    BLOB NOT NULL
);

-- Named counters that only grow. score_tokens.seq is drawn from the 'score_tokens' counter on
-- every write and never reused, so (count, max seq) changes whenever a score is added, replaced
-- or removed. A counter's row is made by its first use, so a new store has no rows here.
CREATE TABLE counters (
    name  TEXT PRIMARY KEY NOT NULL,
    value BIGINT NOT NULL
);
