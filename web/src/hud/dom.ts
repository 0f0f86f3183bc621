//! Small DOM helpers: look an element up or fail with its id, and write text or attributes only
//! when they change (the HUD updates every frame without touching the layout for nothing).

export function el<T extends HTMLElement = HTMLElement>(id: string): T {
  const e = document.getElementById(id);
  if (!e) throw new Error(`the page has no #${id}`);
  return e as T;
}

const texts = new WeakMap<Element, string>();
export function setText(e: Element, s: string): void {
  if (texts.get(e) === s) return;
  texts.set(e, s);
  e.textContent = s;
}

export function setAttr(e: Element, name: string, v: string | null): void {
  if (v === null) {
    if (e.hasAttribute(name)) e.removeAttribute(name);
  } else if (e.getAttribute(name) !== v) e.setAttribute(name, v);
}

export function h<K extends keyof HTMLElementTagNameMap>(tag: K, attrs: Record<string, string> = {}, text?: string): HTMLElementTagNameMap[K] {
  const e = document.createElement(tag);
  for (const [k, v] of Object.entries(attrs)) e.setAttribute(k, v);
  if (text !== undefined) e.textContent = text;
  return e;
}
