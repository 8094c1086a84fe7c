-- The PostgreSQL schema: the same tables and columns as SQLite's (migrations/sqlite), with BIGINT
-- for integers, DOUBLE PRECISION for reals and BYTEA for bytes, so one set of queries serves both.
-- Bytes live in BYTEA columns written in the same transaction as their rows.

CREATE TABLE jobs (
    id                TEXT PRIMARY KEY NOT NULL,
    kind              TEXT NOT NULL,
    name              TEXT,
    owner             TEXT NOT NULL DEFAULT '',
    status            TEXT NOT NULL CHECK (status IN ('queued', 'running', 'succeeded', 'failed', 'cancelled')),
    stage             TEXT NOT NULL DEFAULT 'queued',
    progress          DOUBLE PRECISION NOT NULL DEFAULT 0,
    created_at_ms     BIGINT NOT NULL,
    started_at_ms     BIGINT,
    finished_at_ms    BIGINT,
    attempts          BIGINT NOT NULL DEFAULT 0,
    error             TEXT,
    cancel_requested  BIGINT NOT NULL DEFAULT 0,
    lease_owner       TEXT,
    lease_expires_ms  BIGINT,
    manifest          BYTEA NOT NULL,
    timings           TEXT NOT NULL DEFAULT '{}'
);
CREATE INDEX jobs_by_created ON jobs (created_at_ms DESC, id DESC);
CREATE INDEX jobs_by_status ON jobs (status, created_at_ms);

CREATE TABLE job_transitions (
    job_id   TEXT NOT NULL REFERENCES jobs (id) ON DELETE CASCADE,
    seq      BIGINT NOT NULL,
    at_ms    BIGINT NOT NULL,
    status   TEXT NOT NULL,
    detail   TEXT,
    PRIMARY KEY (job_id, seq)
);

CREATE TABLE inputs (
    job_id      TEXT NOT NULL REFERENCES jobs (id) ON DELETE CASCADE,
    part        TEXT NOT NULL,
    idx         BIGINT NOT NULL,
    media_type  TEXT NOT NULL,
    bytes       BIGINT NOT NULL,
    sha256      TEXT NOT NULL,
    data        BYTEA NOT NULL,
    PRIMARY KEY (job_id, part, idx)
);

CREATE TABLE artifacts (
    job_id         TEXT NOT NULL REFERENCES jobs (id) ON DELETE CASCADE,
    name           TEXT NOT NULL,
    media_type     TEXT NOT NULL,
    stage          TEXT NOT NULL,
    bytes          BIGINT NOT NULL,
    sha256         TEXT NOT NULL,
    created_at_ms  BIGINT NOT NULL,
    data           BYTEA NOT NULL,
    PRIMARY KEY (job_id, name)
);

CREATE TABLE idempotency_keys (
    owner           TEXT NOT NULL,
    key             TEXT NOT NULL,
    request_sha256  TEXT NOT NULL,
    job_id          TEXT NOT NULL REFERENCES jobs (id) ON DELETE CASCADE,
    created_at_ms   BIGINT NOT NULL,
    PRIMARY KEY (owner, key)
);

CREATE TABLE nodes (
    id             TEXT PRIMARY KEY NOT NULL,
    role           TEXT NOT NULL,
    host           TEXT NOT NULL,
    pid            BIGINT NOT NULL,
    workers        BIGINT NOT NULL,
    busy           BIGINT NOT NULL,
    started_at_ms  BIGINT NOT NULL,
    seen_at_ms     BIGINT NOT NULL
);

-- Every change a client can see (a new job, its status, stage, progress or cancel flag, its
-- deletion) is announced on the channel `avrecon_jobs` as "<id> <status>" or "<id> deleted", at
-- commit. Every process listens: API nodes feed their event streams, workers wake up for queued
-- jobs and stop cancelled ones. Lease renewals touch none of these columns and stay quiet.
CREATE FUNCTION avrecon_job_changed() RETURNS trigger AS $$
BEGIN
    IF TG_OP = 'DELETE' THEN
        PERFORM pg_notify('avrecon_jobs', OLD.id || ' deleted');
        RETURN OLD;
    END IF;
    PERFORM pg_notify('avrecon_jobs', NEW.id || ' ' || NEW.status);
    RETURN NEW;
END
$$ LANGUAGE plpgsql;

CREATE TRIGGER jobs_changed
    AFTER INSERT OR DELETE OR UPDATE OF status, stage, progress, cancel_requested ON jobs
    FOR EACH ROW EXECUTE FUNCTION avrecon_job_changed();
