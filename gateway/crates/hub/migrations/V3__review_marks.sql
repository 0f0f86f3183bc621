-- What instructors add to attempts on the hub (docs/hub.md, "Review on the hub"), as a station
-- keeps it: comments, reference marks and ratings. Each goes with its attempt when retention or
-- an erasure deletes it. Forward only.

-- An instructor's comment on an attempt.
CREATE TABLE comments (
    id BIGSERIAL PRIMARY KEY,
    attempt_uuid UUID NOT NULL REFERENCES attempts(uuid) ON DELETE CASCADE,
    instructor_id BIGINT NOT NULL REFERENCES instructors(id) ON DELETE CASCADE,
    text TEXT NOT NULL,
    at_s DOUBLE PRECISION NOT NULL
);
CREATE INDEX comments_by_attempt ON comments (attempt_uuid, id);

-- An attempt an instructor shows trainees as an example.
ALTER TABLE attempts ADD COLUMN reference BOOLEAN NOT NULL DEFAULT FALSE;

-- An instructor's rating of an attempt: the mode's checklist, a global rating and a comment.
-- One per instructor and attempt; saving again replaces it.
CREATE TABLE ratings (
    attempt_uuid UUID NOT NULL REFERENCES attempts(uuid) ON DELETE CASCADE,
    instructor_id BIGINT NOT NULL REFERENCES instructors(id) ON DELETE CASCADE,
    checklist JSONB NOT NULL,
    global SMALLINT NOT NULL CHECK (global BETWEEN 1 AND 5),
    comment TEXT NOT NULL,
    created_at_s DOUBLE PRECISION NOT NULL,
    updated_at_s DOUBLE PRECISION NOT NULL,
    PRIMARY KEY (attempt_uuid, instructor_id)
);
CREATE INDEX ratings_by_instructor ON ratings (instructor_id);
