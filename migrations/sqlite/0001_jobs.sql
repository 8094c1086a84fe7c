-- Jobs, their state transitions, uploaded inputs and artifacts. Bytes live in BLOB columns written in
-- the same transaction as their rows, so a crash never leaves a row without its data or the reverse.

CREATE TABLE jobs (
    id                TEXT PRIMARY KEY NOT NULL,
    kind              TEXT NOT NULL,
    name              TEXT,
    owner             TEXT NOT NULL DEFAULT '',
    status            TEXT NOT NULL CHECK (status IN ('queued', 'running', 'succeeded', 'failed', 'cancelled')),
    stage             TEXT NOT NULL DEFAULT 'queued',
    progress          REAL NOT NULL DEFAULT 0,
    created_at_ms     INTEGER NOT NULL,
    started_at_ms     INTEGER,
    finished_at_ms    INTEGER,
    attempts          INTEGER NOT NULL DEFAULT 0,
    error             TEXT,             -- problem object as JSON, when failed
    cancel_requested  INTEGER NOT NULL DEFAULT 0,
    lease_owner       TEXT,
    lease_expires_ms  INTEGER,
    manifest          BLOB NOT NULL,
    timings           TEXT NOT NULL DEFAULT '{}'  -- {"stage": ms} of the last attempt
);
CREATE INDEX jobs_by_created ON jobs (created_at_ms DESC, id DESC);
CREATE INDEX jobs_by_status ON jobs (status, created_at_ms);

CREATE TABLE job_transitions (
    job_id   TEXT NOT NULL REFERENCES jobs (id) ON DELETE CASCADE,
    seq      INTEGER NOT NULL,
    at_ms    INTEGER NOT NULL,
    status   TEXT NOT NULL,
    detail   TEXT,
    PRIMARY KEY (job_id, seq)
);

CREATE TABLE inputs (
    job_id      TEXT NOT NULL REFERENCES jobs (id) ON DELETE CASCADE,
    part        TEXT NOT NULL,      -- multipart field name
    idx         INTEGER NOT NULL,   -- order among parts of the same name
    media_type  TEXT NOT NULL,
    bytes       INTEGER NOT NULL,
    sha256      TEXT NOT NULL,
    data        BLOB NOT NULL,
    PRIMARY KEY (job_id, part, idx)
);

CREATE TABLE artifacts (
    job_id         TEXT NOT NULL REFERENCES jobs (id) ON DELETE CASCADE,
    name           TEXT NOT NULL,
    media_type     TEXT NOT NULL,
    stage          TEXT NOT NULL,
    bytes          INTEGER NOT NULL,
    sha256         TEXT NOT NULL,
    created_at_ms  INTEGER NOT NULL,
    data           BLOB NOT NULL,
    PRIMARY KEY (job_id, name)
);

CREATE TABLE idempotency_keys (
    owner           TEXT NOT NULL,
    key             TEXT NOT NULL,
    request_sha256  TEXT NOT NULL,
    job_id          TEXT NOT NULL REFERENCES jobs (id) ON DELETE CASCADE,
    created_at_ms   INTEGER NOT NULL,
    PRIMARY KEY (owner, key)
);
