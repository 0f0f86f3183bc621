//! The player's review panel (docs/review.md): a session's comments, and for an instructor a box
//! to add one and the reference mark (a ghost for others to compare with). DOM only.

import { el, h, setText } from "../hud/dom";
import { addComment, fetchMe, setReference, type Comment, type SessionDetail } from "../net/api";

/** The panel for session `id`; its listeners go when `signal` aborts. */
export function reviewPanel(id: number, detail: SessionDetail | null, signal?: AbortSignal): void {
  const list = el<HTMLOListElement>("pl-comments");
  const count = el("pl-count");
  const comments: Comment[] = [...(detail?.comments ?? [])];
  const show = () => {
    setText(count, comments.length ? `(${comments.length})` : "(none)");
    list.replaceChildren(...comments.map((c) => h("li", {}, `${c.instructor}, ${new Date(c.at_s * 1000).toLocaleString()}: ${c.text}`)));
  };
  show();
  const form = el<HTMLFormElement>("pl-comment-form");
  const text = el<HTMLTextAreaElement>("pl-comment");
  const ref = el<HTMLInputElement>("pl-reference");
  const err = el("pl-review-error");
  ref.checked = detail?.reference ?? false;
  fetchMe()
    .then((me) => (form.hidden = me.kind !== "instructor"))
    .catch(() => (form.hidden = true));
  form.addEventListener(
    "submit",
    (e) => {
      e.preventDefault();
      const t = text.value.trim();
      if (!t) return;
      setText(err, "");
      addComment(id, t).then(
        (c) => {
          comments.push(c);
          text.value = "";
          show();
        },
        (x: Error) => setText(err, `The comment was not saved: ${x.message}`),
      );
    },
    { signal },
  );
  ref.addEventListener(
    "change",
    () => {
      setText(err, "");
      setReference(id, ref.checked).catch((x: Error) => {
        ref.checked = !ref.checked;
        setText(err, `The reference mark was not saved: ${x.message}`);
      });
    },
    { signal },
  );
}
