-- The hub's schema (docs/hub.md). Forward only: a shipped migration is never edited.

-- A site: a centre with its stations. Its trainees' names on boards that span sites are
-- pseudonyms when it asks; its recordings are deleted after retention_days when set.
CREATE TABLE sites (
    id BIGSERIAL PRIMARY KEY,
    name TEXT NOT NULL UNIQUE,
    pseudonymous BOOLEAN NOT NULL DEFAULT FALSE,
    retention_days INTEGER CHECK (retention_days > 0),
    created_at TIMESTAMPTZ NOT NULL DEFAULT now()
);

-- A station, named by its token: the hub keeps the token's SHA-256 only.
CREATE TABLE stations (
    id BIGSERIAL PRIMARY KEY,
    site_id BIGINT NOT NULL REFERENCES sites(id),
    name TEXT NOT NULL,
    token_sha256 BYTEA NOT NULL UNIQUE,
    enrolled_at TIMESTAMPTZ NOT NULL DEFAULT now(),
    rotated_at TIMESTAMPTZ,
    revoked_at TIMESTAMPTZ,
    last_seen_at TIMESTAMPTZ,
    UNIQUE (site_id, name)
);

-- A trainee, global; known at each site by the name its stations use.
CREATE TABLE trainees (
    id BIGSERIAL PRIMARY KEY,
    created_at TIMESTAMPTZ NOT NULL DEFAULT now()
);
CREATE TABLE trainee_aliases (
    site_id BIGINT NOT NULL REFERENCES sites(id),
    name TEXT NOT NULL,
    trainee_id BIGINT NOT NULL REFERENCES trainees(id),
    PRIMARY KEY (site_id, name)
);
CREATE INDEX trainee_aliases_by_trainee ON trainee_aliases (trainee_id, site_id);

-- An attempt as its station sent it, once: the station's times and the hub's receipt.
CREATE TABLE attempts (
    uuid UUID PRIMARY KEY,
    seq BIGSERIAL NOT NULL UNIQUE,
    site_id BIGINT NOT NULL REFERENCES sites(id),
    station_id BIGINT NOT NULL REFERENCES stations(id),
    trainee_id BIGINT NOT NULL REFERENCES trainees(id),
    cohort TEXT NOT NULL,
    mode TEXT NOT NULL,
    level TEXT NOT NULL,
    outcome TEXT NOT NULL,
    attempt_outcome TEXT,
    score BIGINT,
    started_at_s DOUBLE PRECISION NOT NULL,
    ended_at_s DOUBLE PRECISION NOT NULL,
    sent_at_s DOUBLE PRECISION NOT NULL,
    received_at TIMESTAMPTZ NOT NULL DEFAULT now(),
    clock_skew_s DOUBLE PRECISION NOT NULL,
    content_sha256 BYTEA NOT NULL,
    metadata JSONB NOT NULL,
    recording_sha256 BYTEA NOT NULL,
    recording_size BIGINT NOT NULL CHECK (recording_size >= 0),
    recording_key TEXT,
    recording_confirmed_at TIMESTAMPTZ
);
CREATE INDEX attempts_by_site_start ON attempts (site_id, started_at_s);
CREATE INDEX attempts_by_trainee ON attempts (trainee_id, started_at_s);

-- The pieces of a recording the hub holds while it is uploaded: one object each.
CREATE TABLE upload_parts (
    uuid UUID NOT NULL REFERENCES attempts(uuid) ON DELETE CASCADE,
    start_offset BIGINT NOT NULL,
    size BIGINT NOT NULL CHECK (size > 0),
    PRIMARY KEY (uuid, start_offset)
);

-- Each trainee's best score per board, kept by upsert as attempts arrive (a board never ranks
-- the raw attempts). cohort '*' and site_id 0 are the boards across cohorts and sites; period is
-- 'all' or 'week:YYYY-MM-DD' (the Monday, UTC, of the attempt's start).
CREATE TABLE best_scores (
    period TEXT NOT NULL,
    mode TEXT NOT NULL,
    level TEXT NOT NULL,
    cohort TEXT NOT NULL,
    site_id BIGINT NOT NULL,
    trainee_id BIGINT NOT NULL REFERENCES trainees(id),
    score BIGINT NOT NULL,
    attempt_uuid UUID NOT NULL,
    started_at_s DOUBLE PRECISION NOT NULL,
    PRIMARY KEY (period, mode, level, cohort, site_id, trainee_id)
);
CREATE INDEX best_scores_ranked ON best_scores
    (period, mode, level, cohort, site_id, score DESC, started_at_s, trainee_id);

-- What was done, by whom, in the same transaction as the doing. Append-only: the trigger below
-- refuses every change but an insert.
CREATE TABLE audit_events (
    id BIGSERIAL PRIMARY KEY,
    at TIMESTAMPTZ NOT NULL DEFAULT now(),
    actor TEXT NOT NULL,
    action TEXT NOT NULL,
    target TEXT NOT NULL,
    detail JSONB NOT NULL DEFAULT '{}'::jsonb
);
CREATE FUNCTION audit_events_append_only() RETURNS trigger LANGUAGE plpgsql AS $$
BEGIN
    RAISE EXCEPTION 'audit_events is append-only';
END;
$$;
CREATE TRIGGER audit_events_append_only BEFORE UPDATE OR DELETE OR TRUNCATE ON audit_events
    FOR EACH STATEMENT EXECUTE FUNCTION audit_events_append_only();
