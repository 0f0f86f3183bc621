// Generated from gateway/crates/protocol by scripts/gen-schema. Do not edit.

import type { Event, PatientView, SessionOptions, Status, Summary } from "./protocol";

export type Trainee = { 
/**
 * The trainee's id.
 */
id: number, 
/**
 * Their name (boards show `display`; only they and instructors see this).
 */
name: string, 
/**
 * What boards show instead of the name, if they chose one.
 */
alias: string | null, 
/**
 * The alias, or else the name.
 */
display: string, 
/**
 * Their cohort (`unassigned` unless placed).
 */
cohort: string, };

export type Instructor = { 
/**
 * The instructor's id.
 */
id: number, 
/**
 * Their sign-in name.
 */
name: string, 
/**
 * The cohorts they see, by name.
 */
cohorts: Array<string>, };

export type TraineeListed = { 
/**
 * Their title, badges and total.
 */
status: Status, 
/**
 * Their ended sessions.
 */
attempts: number, 
/**
 * Their last session's start, if any.
 */
last_at_s: number | null, 
/**
 * The trainee's id.
 */
id: number, 
/**
 * Their name (boards show `display`; only they and instructors see this).
 */
name: string, 
/**
 * What boards show instead of the name, if they chose one.
 */
alias: string | null, 
/**
 * The alias, or else the name.
 */
display: string, 
/**
 * Their cohort (`unassigned` unless placed).
 */
cohort: string, };

export type Attempt = { 
/**
 * The session.
 */
session_id: number, 
/**
 * Its start, Unix seconds.
 */
started_at_s: number, 
/**
 * Its mode.
 */
mode: string, 
/**
 * Its difficulty level.
 */
difficulty: string, 
/**
 * Its score, if the trainer summed it up.
 */
score: number | null, 
/**
 * `success`, `failed` or `dural_puncture`, if summed up.
 */
attempt_outcome: string | null, 
/**
 * Whether the outcome is `success` (CUSUM counts every other attempt as a failure).
 */
success: boolean, 
/**
 * The debriefing's metrics (nulls when the attempt has no summary).
 */
metrics: AttemptMetrics, };

export type AttemptMetrics = { 
/**
 * From the first skin entry to the epidural space, s.
 */
time_to_epidural_s: number | null, 
/**
 * Past the epidural space's top, mm.
 */
overshoot_mm: number | null, 
/**
 * Withdraw-and-re-advance on one track.
 */
redirections: number | null, 
/**
 * How far the vertical angle was outside 10-15 degrees.
 */
vertical_deviation_deg: number | null, 
/**
 * The horizontal angle's distance from 0, degrees.
 */
horizontal_deviation_deg: number | null, 
/**
 * Plunger presses with the syringe fitted, in the tissue.
 */
pressure_checks: number | null, 
/**
 * Entries into bone.
 */
bone_contacts: number | null, 
/**
 * Whether the dura was punctured.
 */
dural_puncture: boolean | null, };

export type SessionRow = { 
/**
 * The session's id.
 */
id: number, 
/**
 * Trainee.
 */
trainee: string, 
/**
 * Mode.
 */
mode: string, 
/**
 * `running`, `ended` or `interrupted`.
 */
outcome: string, 
/**
 * Start, seconds of wall-clock time since 1970.
 */
started_at_s: number, 
/**
 * End, if it ended.
 */
ended_at_s: number | null, 
/**
 * The patient, as the session had it (null for an imported session). Kept as it was
 * written, so a row from an older server still reads.
 */
patient: PatientView | null, 
/**
 * The session's options (null for an imported session), as written.
 */
options: SessionOptions | null, 
/**
 * The recording's file name.
 */
recording: string, 
/**
 * The attempt's score (0 after a dural puncture), once summed up by the trainer.
 */
score: number | null, 
/**
 * The attempt's outcome: `success`, `failed` or `dural_puncture`.
 */
attempt_outcome: string | null, 
/**
 * Samples the recorder had no room for (0 under normal load), once the session ended.
 */
dropped_samples: number | null, };

export type ChallengeRow = { 
/**
 * The challenge's id (assets/trainer/challenges.toml).
 */
challenge: string, 
/**
 * Its name.
 */
name: string, 
/**
 * Its step.
 */
step: string, 
/**
 * Its points (table 15).
 */
points: number, 
/**
 * `completed`, `failed` or `missed`.
 */
status: string, 
/**
 * Why it failed.
 */
detail: string | null, };

export type SessionDetail = { 
/**
 * The session.
 */
session: SessionRow, 
/**
 * Its events in order.
 */
events: Array<Event>, 
/**
 * Its challenges: completed, failed and missed.
 */
challenges: Array<ChallengeRow>, 
/**
 * The trainer's summary of the attempt (score, challenges, metrics, aids), if it has one.
 */
summary: Summary | null, 
/**
 * Instructors' comments, oldest first.
 */
comments: Array<Comment>, 
/**
 * Whether an instructor marked it as a reference attempt.
 */
reference: boolean, 
/**
 * Its difficulty level (`guided`, `reduced`, `unaided`), fixed when it started.
 */
difficulty: string, };

export type SessionListed = { 
/**
 * Its trainee's id.
 */
trainee_id: number, 
/**
 * Its trainee's alias or name.
 */
display: string, 
/**
 * Its difficulty level.
 */
difficulty: string, 
/**
 * Whether an instructor marked it as a reference.
 */
reference: boolean, 
/**
 * Its instructors' comments.
 */
comments: number, 
/**
 * The session's id.
 */
id: number, 
/**
 * Trainee.
 */
trainee: string, 
/**
 * Mode.
 */
mode: string, 
/**
 * `running`, `ended` or `interrupted`.
 */
outcome: string, 
/**
 * Start, seconds of wall-clock time since 1970.
 */
started_at_s: number, 
/**
 * End, if it ended.
 */
ended_at_s: number | null, 
/**
 * The patient, as the session had it (null for an imported session). Kept as it was
 * written, so a row from an older server still reads.
 */
patient: PatientView | null, 
/**
 * The session's options (null for an imported session), as written.
 */
options: SessionOptions | null, 
/**
 * The recording's file name.
 */
recording: string, 
/**
 * The attempt's score (0 after a dural puncture), once summed up by the trainer.
 */
score: number | null, 
/**
 * The attempt's outcome: `success`, `failed` or `dural_puncture`.
 */
attempt_outcome: string | null, 
/**
 * Samples the recorder had no room for (0 under normal load), once the session ended.
 */
dropped_samples: number | null, };

export type Comment = { 
/**
 * The comment's id.
 */
id: number, 
/**
 * The instructor's name.
 */
instructor: string, 
/**
 * What they wrote.
 */
text: string, 
/**
 * When, Unix seconds.
 */
at_s: number, };

export type ChecklistItem = { 
/**
 * The challenge's id (`reach_skin`), as a rating's marks name it.
 */
id: string, 
/**
 * The procedure's step it belongs to (`local_anaesthesia`, `epidural_insertion`...).
 */
step: string, 
/**
 * What the trainee does, as the trainer names it.
 */
name: string, };

export type ChecklistMark = { 
/**
 * The item's id.
 */
item: string, 
/**
 * Whether the trainee did it.
 */
done: boolean, };

export type Rating = { 
/**
 * The session rated.
 */
session_id: number, 
/**
 * The instructor's id.
 */
instructor_id: number, 
/**
 * The instructor's name.
 */
instructor: string, 
/**
 * Every item of the mode's checklist, in its order, done or not.
 */
checklist: Array<ChecklistMark>, 
/**
 * The global rating, 1 (poor) to 5 (excellent).
 */
global: number, 
/**
 * Their free comment (may be empty).
 */
comment: string, 
/**
 * When first saved, Unix seconds.
 */
created_at_s: number, 
/**
 * When last saved, Unix seconds.
 */
updated_at_s: number, };

export type NewRating = { 
/**
 * Every item of the mode's checklist once, done or not.
 */
checklist: Array<ChecklistMark>, 
/**
 * 1 to 5.
 */
global: number, 
/**
 * Up to 2,000 characters (none: empty).
 */
comment?: string, };

export type SessionRatings = { 
/**
 * The session.
 */
session_id: number, 
/**
 * Its mode.
 */
mode: string, 
/**
 * The items a rating marks, in order.
 */
checklist: Array<ChecklistItem>, 
/**
 * Its ratings, first saved first: for an instructor who has not rated it yet, none of the
 * others' (each rates independently, for the agreement's sake; docs/review.md).
 */
ratings: Array<Rating>, 
/**
 * How many ratings are withheld from this instructor until they save their own.
 */
withheld: number, };

export type ItemAgreement = { 
/**
 * The item's id.
 */
item: string, 
/**
 * The attempts whose two ratings both mark it.
 */
n: number, 
/**
 * The fraction of those on which the two agree (null when `n` is 0).
 */
agreement: number | null, };

export type Agreement = { 
/**
 * The cohort.
 */
cohort: string, 
/**
 * Attempts rated by two or more instructors.
 */
n: number, 
/**
 * The fraction of those whose two global ratings are equal (null when `n` is 0).
 */
exact: number | null, 
/**
 * The fraction whose two global ratings differ by at most 1 (null when `n` is 0).
 */
within_one: number | null, 
/**
 * Cohen's kappa of the global ratings with quadratic weights (null when `n` is 0, or when
 * every rating is the same, where it is undefined).
 */
kappa_quadratic: number | null, 
/**
 * Each checklist item's percent agreement, in the order items first appear.
 */
items: Array<ItemAgreement>, };

export type BoardEntry = { 
/**
 * Competition rank: equal best scores share it, the next skips (1, 2, 2, 4).
 */
rank: number, 
/**
 * The trainee.
 */
trainee_id: number, 
/**
 * Their alias or name.
 */
display: string, 
/**
 * Their best score on the board.
 */
best_score: number, 
/**
 * Their scored attempts on the board.
 */
attempts: number, 
/**
 * Their title (from every attempt).
 */
title: string, 
/**
 * Their badges, in the order earned.
 */
badges: Array<string>, 
/**
 * Whether this is the station trainee.
 */
is_me: boolean, 
/**
 * The session of the best score.
 */
best_session_id: number, };

export type BoardMe = { 
/**
 * Their rank.
 */
rank: number, 
/**
 * Their best.
 */
best_score: number, 
/**
 * Their scored attempts.
 */
attempts: number, 
/**
 * Their best before the current one, if they had one.
 */
previous_best: number | null, 
/**
 * The best less the previous best.
 */
improvement: number | null, 
/**
 * When the current best was set (the session's start), Unix seconds.
 */
personal_best_at_s: number, };

export type Board = { 
/**
 * Trainees on the board.
 */
entries: number, 
/**
 * The top rows.
 */
top: Array<BoardEntry>, 
/**
 * The station trainee's row and up to three above and three below.
 */
window: Array<BoardEntry>, 
/**
 * The station trainee's standing.
 */
me: BoardMe | null, };

export type BoardBody = { 
/**
 * The mode.
 */
mode: string, 
/**
 * The difficulty level.
 */
difficulty: string, 
/**
 * `all` or `week`.
 */
period: string, 
/**
 * The cohort.
 */
cohort: string, 
/**
 * The week's Monday 00:00 UTC, Unix seconds (null for `all`).
 */
week_start_s: number | null, 
/**
 * Trainees on the board.
 */
entries: number, 
/**
 * The top rows.
 */
top: Array<BoardEntry>, 
/**
 * The station trainee's row and up to three above and three below.
 */
window: Array<BoardEntry>, 
/**
 * The station trainee's standing.
 */
me: BoardMe | null, };

export type Cusum = { 
/**
 * The acceptable failure rate.
 */
p0: number, 
/**
 * The unacceptable failure rate.
 */
p1: number, 
/**
 * Type I error rate.
 */
alpha: number, 
/**
 * Type II error rate.
 */
beta: number, 
/**
 * What a success takes off the sum (a failure adds `1 - s`).
 */
s: number, 
/**
 * The lower decision line is `-h0`.
 */
h0: number, 
/**
 * The upper decision line is `+h1`.
 */
h1: number, 
/**
 * The sum after each attempt.
 */
values: Array<number>, 
/**
 * The 1-based attempt at which the sum first reached `-h0` or below.
 */
competent_at: number | null, 
/**
 * The 1-based attempt at which the sum first reached `+h1` or above.
 */
unacceptable_at: number | null, };

export type TraineePage = { 
/**
 * The trainee.
 */
trainee: Trainee, 
/**
 * Title, badges, total.
 */
status: Status, 
/**
 * Their ended sessions, oldest first.
 */
attempts: Array<Attempt>, 
/**
 * The CUSUM of their successes and failures.
 */
cusum: Cusum, 
/**
 * Instructors' ratings of their attempts (each names its session), first saved first.
 */
ratings: Array<Rating>, 
/**
 * Every change of their cohort, oldest first.
 */
cohort_changes: Array<CohortChange>, };

export type CohortChange = { 
/**
 * The trainee.
 */
trainee_id: number, 
/**
 * The cohort they were in.
 */
from: string, 
/**
 * The cohort they are in now.
 */
to: string, 
/**
 * The instructor who placed them.
 */
by: string, 
/**
 * When, Unix seconds.
 */
at_s: number, };

export type NewCohort = { 
/**
 * 1 to 64 printable characters, not taken.
 */
name: string, };

export type Placement = { 
/**
 * A cohort of the roster that the instructor reviews.
 */
cohort: string, };

export type NewComment = { 
/**
 * 1 to 2,000 characters.
 */
text: string, };

export type ReferenceMark = { 
/**
 * Whether the attempt is a reference (a ghost to compare with).
 */
reference: boolean, };

export type SignIn = { 
/**
 * The instructor's name.
 */
name: string, 
/**
 * Their password.
 */
password: string, };

export type SignedIn = { 
/**
 * The token: as `Authorization: Bearer TOKEN`, or the cookie set with it.
 */
token: string, 
/**
 * Who signed in.
 */
instructor: Instructor, 
/**
 * When the token expires, Unix seconds.
 */
expires_at_s: number, };

export type Me = { "kind": "instructor", 
/**
 * Who.
 */
instructor: Instructor, 
/**
 * Whether they are signed in to the hub (docs/hub.md), not a station: the hub has no
 * trainer, and its rosters are the stations'.
 */
hub: boolean, } | { "kind": "trainee", 
/**
 * Who.
 */
trainee: Trainee, };

export type StationTrainee = { 
/**
 * The trainee's name (1 to 64 printable characters).
 */
name: string, 
/**
 * Their cohort (kept as it is when absent; `unassigned` for a new trainee).
 */
cohort?: string, 
/**
 * What boards show instead of the name (empty: none).
 */
alias?: string, };

export type ErrorBody = { 
/**
 * What went wrong, in a sentence.
 */
error: string, 
/**
 * What went wrong, in a word (`unauthenticated`, `not_found`, `invalid`...).
 */
code: string, };
