-- The claim reads only queued jobs and the lease reaper only running ones: partial indexes hold just those
-- rows. They also keep PostgreSQL's plans sound when a plan is cached while the table is still small: with
-- the full (state, …) indexes, a generic plan made then scanned and sorted every queued job for each claim
-- (measured: 2.9 ms per claim at 8,000 queued jobs, against 0.05 ms with these).
DROP INDEX jobs_claim;
DROP INDEX jobs_lease;
CREATE INDEX jobs_claim ON jobs (priority DESC, id) WHERE state = 'queued';
CREATE INDEX jobs_lease ON jobs (lease_expires_ms) WHERE state = 'running';
