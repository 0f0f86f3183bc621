//! A rating's pure parts (docs/review.md, "Ratings"): the form's state from the mode's checklist
//! and the instructor's earlier rating, the body it sends, what it refuses before sending, and how
//! ratings and agreement read on the pages. No DOM.

import type { Agreement, ChecklistItem, NewRating, Rating } from "../net/api";

/** The most characters a rating's comment may have (the server's limit). */
export const MAX_RATING_COMMENT = 2000;

/** The form: each checklist item done or not, the global rating (null until chosen), the comment. */
export interface RatingDraft {
  done: Map<string, boolean>;
  global: number | null;
  comment: string;
}

/** The form for `items`, filled from `mine` (the instructor's own earlier rating) if any: an item
 * it does not mark starts not done. */
export function draftFrom(items: ChecklistItem[], mine: Rating | null): RatingDraft {
  const marked = new Map((mine?.checklist ?? []).map((m) => [m.item, m.done]));
  return {
    done: new Map(items.map((i) => [i.id, marked.get(i.id) ?? false])),
    global: mine ? mine.global : null,
    comment: mine?.comment ?? "",
  };
}

/** The signed-in instructor's own rating among a session's, if they made one. */
export const mineOf = (ratings: Rating[], instructorId: number): Rating | null => ratings.find((r) => r.instructor_id === instructorId) ?? null;

/** What is wrong with the draft before it is sent, in a sentence; null when it can be sent. */
export function draftProblem(d: RatingDraft): string | null {
  if (d.global === null) return "Choose a global rating from 1 to 5.";
  if (!Number.isInteger(d.global) || d.global < 1 || d.global > 5) return "The global rating is 1 to 5.";
  if ([...d.comment.trim()].length > MAX_RATING_COMMENT) return `The comment has more than ${MAX_RATING_COMMENT} characters.`;
  return null;
}

/** The body of `PUT /api/sessions/{id}/rating`: every item, in the checklist's order. */
export function ratingBody(items: ChecklistItem[], d: RatingDraft): NewRating {
  return {
    checklist: items.map((i) => ({ item: i.id, done: d.done.get(i.id) ?? false })),
    global: d.global ?? 0,
    comment: d.comment.trim(),
  };
}

/** A rating in a line: "ida: 4/5, 8 of 10 steps done". */
export function ratingLine(r: Rating): string {
  const done = r.checklist.filter((m) => m.done).length;
  return `${r.instructor}: ${r.global}/5, ${done} of ${r.checklist.length} steps done${r.comment ? ` — ${r.comment}` : ""}`;
}

/** Ratings by session, each session's in the order given. */
export function bySession(ratings: Rating[]): Map<number, Rating[]> {
  const out = new Map<number, Rating[]>();
  for (const r of ratings) {
    const list = out.get(r.session_id) ?? [];
    list.push(r);
    out.set(r.session_id, list);
  }
  return out;
}

/** A fraction as a percentage ("67%"), "—" when there is none. */
export const percent = (x: number | null): string => (x === null ? "—" : `${Math.round(x * 100)}%`);

/** The agreement's summary lines, for the cohort's page. */
export function agreementLines(a: Agreement): string[] {
  if (a.n === 0) return [`No attempt of ${a.cohort} has been rated by two instructors yet.`];
  const kappa = a.kappa_quadratic === null ? "undefined (every rating the same)" : a.kappa_quadratic.toFixed(2);
  return [
    `${a.n} attempt${a.n === 1 ? "" : "s"} rated by two instructors.`,
    `Global rating: exact agreement ${percent(a.exact)}, within one point ${percent(a.within_one)}, quadratic-weighted kappa ${kappa}.`,
  ];
}
