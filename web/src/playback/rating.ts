//! The player's ratings panel (docs/review.md, "Ratings"): a session's ratings, and for an
//! instructor of its cohort the form to rate it: the mode's checklist (a checkbox per step), the
//! global rating (five radio buttons, one choice, arrow keys move it) and a comment. The form's
//! logic is `review/rating.ts`; here only the DOM.

import { el, h, setText } from "../hud/dom";
import { fetchMe, fetchRatings, putRating, type Rating } from "../net/api";
import { draftFrom, draftProblem, mineOf, ratingBody, ratingLine } from "../review/rating";

/** The panel for session `id`; its listeners go when `signal` aborts. */
export async function ratingPanel(id: number, signal?: AbortSignal): Promise<void> {
  const list = el<HTMLOListElement>("pl-ratings");
  const count = el("pl-rating-count");
  const form = el<HTMLFormElement>("pl-rating-form");
  const status = el("pl-rating-status");
  form.hidden = true;
  let data;
  try {
    data = await fetchRatings(id);
  } catch (e) {
    setText(count, "(unavailable)");
    setText(status, (e as Error).message);
    return;
  }
  const ratings: Rating[] = [...data.ratings];
  // Other instructors' ratings wait until this one has saved theirs (each rates independently).
  let withheld = data.withheld ?? 0;
  const show = () => {
    const others = withheld ? `${withheld} by other instructors, shown once you save yours` : "";
    setText(count, ratings.length ? `(${ratings.length}${others ? `; ${others}` : ""})` : others ? `(${others})` : "(none)");
    list.replaceChildren(...ratings.map((r) => h("li", {}, ratingLine(r))));
  };
  show();
  const me = await fetchMe().catch(() => null);
  if (me?.kind !== "instructor" || !data.checklist.length) return;
  const items = data.checklist;
  const draft = draftFrom(items, mineOf(ratings, me.instructor.id));

  const checklist = el<HTMLFieldSetElement>("pl-checklist");
  checklist.replaceChildren(checklist.querySelector("legend") ?? h("legend", {}, "Checklist"));
  for (const item of items) {
    const box = h("input", { type: "checkbox", id: `pl-item-${item.id}`, name: item.id });
    box.checked = draft.done.get(item.id) ?? false;
    box.addEventListener("change", () => draft.done.set(item.id, box.checked), { signal });
    const label = h("label", { class: "check", for: `pl-item-${item.id}` });
    label.append(box, document.createTextNode(` ${item.name}`));
    checklist.append(label);
  }
  const scale = el<HTMLFieldSetElement>("pl-global");
  scale.replaceChildren(scale.querySelector("legend") ?? h("legend", {}, "Global rating"));
  for (let g = 1; g <= 5; g++) {
    const radio = h("input", { type: "radio", name: "pl-global", id: `pl-global-${g}`, value: String(g) });
    radio.checked = draft.global === g;
    radio.addEventListener(
      "change",
      () => {
        if (radio.checked) draft.global = g;
      },
      { signal },
    );
    const label = h("label", { for: `pl-global-${g}` });
    label.append(radio, document.createTextNode(String(g)));
    scale.append(label);
  }
  const comment = el<HTMLTextAreaElement>("pl-rating-comment");
  comment.value = draft.comment;
  comment.addEventListener("input", () => (draft.comment = comment.value), { signal });
  const save = el<HTMLButtonElement>("pl-rating-save");
  form.hidden = false;
  form.addEventListener(
    "submit",
    (e) => {
      e.preventDefault();
      const problem = draftProblem(draft);
      if (problem) return setText(status, problem);
      save.disabled = true;
      setText(status, "Saving…");
      putRating(id, ratingBody(items, draft))
        .then(async (saved) => {
          const i = ratings.findIndex((r) => r.instructor_id === saved.instructor_id);
          if (i >= 0) ratings[i] = saved;
          else ratings.push(saved);
          if (withheld) {
            // Saved: the others' are theirs to see now.
            const all = await fetchRatings(id).catch(() => null);
            if (all) {
              ratings.splice(0, ratings.length, ...all.ratings);
              withheld = all.withheld;
            }
          }
          show();
          setText(status, `Saved at ${new Date(saved.updated_at_s * 1000).toLocaleTimeString()}.`);
        })
        .catch((x: Error) => setText(status, `The rating was not saved: ${x.message}`))
        .finally(() => (save.disabled = false));
    },
    { signal },
  );
}
