-- Instructors on the hub (docs/hub.md, "Review on the hub"). Forward only.

-- An instructor: a sign-in name and an argon2id PHC string, as on a station.
CREATE TABLE instructors (
    id BIGSERIAL PRIMARY KEY,
    name TEXT NOT NULL UNIQUE,
    password_phc TEXT NOT NULL,
    created_at TIMESTAMPTZ NOT NULL DEFAULT now()
);

-- What an instructor may see: the attempts of a site (site_id set, cohort NULL), of a cohort at
-- every site (cohort set, site_id NULL), or of a cohort at one site (both set). 'admin' may also
-- erase a trainee's attempts within the grant.
CREATE TABLE instructor_grants (
    id BIGSERIAL PRIMARY KEY,
    instructor_id BIGINT NOT NULL REFERENCES instructors(id) ON DELETE CASCADE,
    site_id BIGINT REFERENCES sites(id) ON DELETE CASCADE,
    cohort TEXT,
    role TEXT NOT NULL CHECK (role IN ('instructor', 'admin')),
    CHECK (site_id IS NOT NULL OR cohort IS NOT NULL)
);
CREATE UNIQUE INDEX instructor_grants_once ON instructor_grants
    (instructor_id, COALESCE(site_id, 0), COALESCE(cohort, ''));

-- Sign-in tokens: their SHA-256 only, as on a station.
CREATE TABLE instructor_tokens (
    token_sha256 BYTEA PRIMARY KEY,
    instructor_id BIGINT NOT NULL REFERENCES instructors(id) ON DELETE CASCADE,
    expires_at_s DOUBLE PRECISION NOT NULL
);
CREATE INDEX instructor_tokens_by_instructor ON instructor_tokens (instructor_id);

CREATE INDEX attempts_by_cohort_start ON attempts (cohort, started_at_s);

-- A reading of a recording is audited once per instructor and attempt within ten minutes: the
-- hub looks for the last one.
CREATE INDEX audit_events_by_target ON audit_events (target, actor, at);
