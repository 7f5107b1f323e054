-- The queue's depth kept by triggers, so the max-depth check on every submission is O(1), not a count.
CREATE TABLE IF NOT EXISTS counters (
    name  TEXT PRIMARY KEY NOT NULL,
    value INTEGER NOT NULL
);
INSERT OR REPLACE INTO counters (name, value) VALUES ('queued', (SELECT COUNT(*) FROM jobs WHERE status = 'queued'));

CREATE TRIGGER IF NOT EXISTS jobs_queued_insert AFTER INSERT ON jobs WHEN NEW.status = 'queued'
BEGIN
    UPDATE counters SET value = value + 1 WHERE name = 'queued';
END;

CREATE TRIGGER IF NOT EXISTS jobs_queued_leave AFTER UPDATE OF status ON jobs
    WHEN OLD.status = 'queued' AND NEW.status <> 'queued'
BEGIN
    UPDATE counters SET value = value - 1 WHERE name = 'queued';
END;

CREATE TRIGGER IF NOT EXISTS jobs_queued_enter AFTER UPDATE OF status ON jobs
    WHEN OLD.status <> 'queued' AND NEW.status = 'queued'
BEGIN
    UPDATE counters SET value = value + 1 WHERE name = 'queued';
END;

CREATE TRIGGER IF NOT EXISTS jobs_queued_delete AFTER DELETE ON jobs WHEN OLD.status = 'queued'
BEGIN
    UPDATE counters SET value = value - 1 WHERE name = 'queued';
END;
