//! The HUD (section 6.1): score, step and next challenge, depth, axial force, tissue, the angles
//! against their targets, the saline gauge (the loss of resistance unmistakable), and the layers
//! passed, in order. DOM only: it reads the store, never touches three.js.

import { TARGET_HORIZONTAL_DEG, TARGET_VERTICAL_DEG, type LayerSpan } from "../anatomy";
import type { Store } from "../state/store";
import { el, h, setAttr, setText } from "./dom";
import * as fmt from "./format";

/** The gauge's full scale, kPa (the flavum's highest draws stay under it). */
export const GAUGE_FULL_KPA = 80;

export class Hud {
  private readonly root = el("hud");
  private readonly score = el("h-score");
  private readonly step = el("h-step");
  private readonly next = el("h-next");
  private readonly depth = el("h-depth");
  private readonly force = el("h-force");
  private readonly tissue = el("h-tissue");
  private readonly vert = el("h-vert");
  private readonly vertT = el("h-vert-t");
  private readonly horiz = el("h-horiz");
  private readonly horizT = el("h-horiz-t");
  private readonly gauge = el("gauge");
  private readonly gSyringe = el("g-syringe");
  private readonly gFill = el("g-fill");
  private readonly gPeak = el("g-peak");
  private readonly gValue = el("g-value");
  private readonly layers = el<HTMLOListElement>("h-layers");
  private layerItems: HTMLLIElement[] = [];
  private builtFor: readonly LayerSpan[] | null = null;
  /** Whether the tissue's name is shown (a visual aid that can be switched off). */
  showTissue = true;

  constructor() {
    setText(this.vertT, fmt.targetRange(TARGET_VERTICAL_DEG));
    setText(this.horizT, "target about 0°");
  }

  private buildLayers(spans: readonly LayerSpan[]): void {
    this.layers.replaceChildren();
    this.layerItems = spans.map((s) => {
      const li = h("li", { "data-layer": s.name, "data-passed": "false" });
      const sw = h("span", { class: "swatch" });
      sw.style.background = `#${s.color.toString(16).padStart(6, "0")}`;
      li.append(sw, document.createTextNode(s.label));
      this.layers.append(li);
      return li;
    });
    this.builtFor = spans;
  }

  update(store: Store): void {
    const s = store.sample;
    setAttr(this.root, "data-stale", store.staleFor() !== null || store.link.kind !== "open" ? "true" : "false");
    const t = store.trainer;
    setAttr(this.root, "data-trainer", t.seen ? "seen" : "absent");
    setText(this.score, t.seen ? fmt.score(t.score) : "—");
    setText(this.step, t.step ?? (store.running ? layerStepHint(store) : "No attempt running"));
    setText(this.next, t.next ?? (t.seen ? "—" : "Challenges come from the server's trainer"));
    if (store.spans !== this.builtFor) this.buildLayers(store.spans);
    if (!s) return;
    setText(this.depth, s.in_tissue ? fmt.depth(s.depth_mm) : "—");
    setText(this.force, fmt.force(s.force.axial_n));
    setText(this.tissue, this.showTissue ? fmt.tissue(s.layer, s.in_tissue) : s.in_tissue ? "(hidden: aid off)" : "Outside the patient");
    setAttr(this.root, "data-layer", s.in_tissue ? (s.layer ?? "") : "");
    setText(this.vert, fmt.angle(s.vertical_deg));
    setAttr(this.vert, "data-verdict", fmt.verdict(s.vertical_deg, TARGET_VERTICAL_DEG));
    setText(this.horiz, fmt.angle(s.horizontal_deg));
    setAttr(this.horiz, "data-verdict", fmt.verdict(s.horizontal_deg, TARGET_HORIZONTAL_DEG));
    // The gauge.
    setText(this.gSyringe, s.tool !== "tuohy" ? "anaesthetic syringe in hand" : s.syringe_fitted ? (s.plunger_pressed ? "plunger pressed" : "fitted — hold 2 to press") : "not fitted — press 1");
    const g = store.gauge();
    if (g) {
      const state = g.lor ? "lor" : "pressing";
      setAttr(this.gauge, "data-state", state);
      this.gFill.style.width = `${Math.min(100, (g.kpa / GAUGE_FULL_KPA) * 100)}%`;
      this.gPeak.style.left = `${Math.min(100, (g.peak / GAUGE_FULL_KPA) * 100)}%`;
      setText(this.gValue, fmt.pressure(g.kpa));
    } else {
      setAttr(this.gauge, "data-state", "idle");
      this.gFill.style.width = "0";
      setText(this.gValue, "—");
    }
    // The layers passed, in order, and where the tip is.
    const entered = store.entered;
    for (const li of this.layerItems) {
      const name = li.dataset.layer ?? "";
      const i = entered.indexOf(name);
      setAttr(li, "data-passed", i >= 0 ? "true" : "false");
      setAttr(li, "data-order", i >= 0 ? String(i) : null);
      setAttr(li, "data-here", s.in_tissue && s.layer === name && this.showTissue ? "true" : "false");
    }
  }
}

/** Without a trainer on the server, the step is the session's mode. */
function layerStepHint(store: Store): string {
  const mode = store.session?.mode ?? "";
  return mode.replace(/_/g, " ").replace(/^./, (c) => c.toUpperCase());
}
