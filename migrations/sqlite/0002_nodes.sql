-- The processes serving this database (API nodes, worker processes), each renewing its row while it
-- runs, so `/v1/info` and `/metrics` can report the cluster.
CREATE TABLE nodes (
    id             TEXT PRIMARY KEY NOT NULL,
    role           TEXT NOT NULL,      -- 'api', 'worker' or 'api+worker'
    host           TEXT NOT NULL,
    pid            INTEGER NOT NULL,
    workers        INTEGER NOT NULL,   -- worker threads
    busy           INTEGER NOT NULL,   -- of which running a job
    started_at_ms  INTEGER NOT NULL,
    seen_at_ms     INTEGER NOT NULL
);
