//! The HUD (section 6.1): the trainer's score, step and next challenge, the tool, bevel and
//! catheter; depth, axial force, tissue, the angles against their targets, the saline gauge (the
//! loss of resistance unmistakable), and the layers passed, in order: the tissues along the track's
//! own path when the gateway has cast it for this track (`path.ts`), else the patient's stack. A
//! visual aid switched off hides its readout (said so, not left blank); a blind attempt
//! (`blind.ts`) hides the trainer's lines, the gauge's reading and the syringe's numbers too.
//! DOM only: it reads the store, never three.js.

import { TARGET_HORIZONTAL_DEG, TARGET_VERTICAL_DEG, type LayerSpan } from "../anatomy";
import type { LiveSample, VisualAids } from "../net/protocol";
import type { Store } from "../state/store";
import type { TrackPose } from "../state/track";
import { blindHudLines, blindSyringeLine } from "../blind";
import { hudLines, toolLabel } from "../trainer";
import { el, h, setAttr, setText } from "./dom";
import * as fmt from "./format";
import { legendLayers, PathSpans, trackPath } from "./path";

/** What the HUD reads: the live store, or the player's state at its time. */
export type HudSource = Pick<Store, "sample" | "spans" | "tissuePath" | "entered" | "trainer" | "running" | "link" | "staleFor" | "gauge">;

/** The gauge's full scale, kPa (the flavum's highest draws stay under it). */
export const GAUGE_FULL_KPA = 80;

export class Hud {
  private readonly root = el("hud");
  private readonly score = el("h-score");
  private readonly step = el("h-step");
  private readonly next = el("h-next");
  private readonly tool = el("h-tool");
  private readonly bevel = el("h-bevel");
  private readonly cath = el("h-cath");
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
  /** What the legend was last chosen from (this track's path, or the stack), and its tissues' names. */
  private legendFrom: object | null = null;
  private builtNames: string | null = null;
  private readonly pathSpans = new PathSpans();
  /** The aids on (the session's, or the set-up's before one). */
  aids: VisualAids = { depth: true, layers_visible: true, angles: true, force_readout: true };
  /** A blind attempt (`blind.ts`): the trainer's lines, the gauge's reading and the syringe's numbers hidden too. */
  blind = false;
  get showTissue(): boolean {
    return this.aids.layers_visible;
  }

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
  }

  /**
   * The legend for this track: chosen again only when the path or the stack changes (a new
   * object), rebuilt only when its tissues differ (a recast as the needle turns usually meets the
   * same ones).
   */
  private chooseLayers(store: HudSource, pose: TrackPose | null): void {
    const from = trackPath(store.tissuePath, pose) ?? store.spans;
    if (from === this.legendFrom) return;
    this.legendFrom = from;
    const l = legendLayers(store.tissuePath, pose, store.spans, this.pathSpans.of);
    const names = l.spans.map((s) => s.name).join(" ");
    if (names !== this.builtNames) {
      this.builtNames = names;
      this.buildLayers(l.spans);
    }
    setAttr(this.layers, "data-from", l.path ? "path" : "stack");
  }

  /** `pose`: the current track (null outside one), whose path the legend lists when it is known. */
  update(store: HudSource, pose: TrackPose | null = null): void {
    const s = store.sample;
    setAttr(this.root, "data-stale", store.staleFor() !== null || store.link.kind !== "open" ? "true" : "false");
    const t = store.trainer.state;
    setAttr(this.root, "data-trainer", t ? "seen" : "absent");
    const blind = this.blind;
    const lines = blind ? blindHudLines(hudLines(t, store.running), t) : hudLines(t, store.running);
    // Blind, the trainer's lines say they are hidden, as an aid switched off does.
    for (const e of [this.score, this.step, this.next]) setAttr(e, "data-off", blind ? "true" : null);
    setText(this.score, lines.score);
    setText(this.step, lines.step);
    setText(this.next, lines.next);
    setAttr(this.next, "title", lines.nextDetail || null);
    // The tool in hand: the newest sample says it (the trainer's state only comes with its events).
    setText(this.tool, s ? toolLabel(s.tool) : lines.tool);
    setText(this.bevel, lines.bevel);
    setText(this.cath, lines.catheter);
    const a = this.aids;
    this.layers.hidden = !a.layers_visible;
    this.chooseLayers(store, pose);
    for (const [e, on] of [[this.depth, a.depth], [this.force, a.force_readout], [this.tissue, a.layers_visible], [this.vert, a.angles], [this.horiz, a.angles]] as const) {
      setAttr(e, "data-off", on ? null : "true");
    }
    if (!s) return;
    const OFF = "off (aid)";
    setText(this.depth, !a.depth ? OFF : s.in_tissue ? fmt.depth(s.depth_mm) : "—");
    setText(this.force, a.force_readout ? fmt.force(s.force.axial_n) : OFF);
    setText(this.tissue, this.showTissue ? fmt.tissue(s.layer, s.in_tissue) : s.in_tissue ? OFF : "Outside the patient");
    // The tip's tissue stays on the root for the tests and styles even with the aid off (not shown).
    setAttr(this.root, "data-layer", s.in_tissue ? (s.layer ?? "") : "");
    setText(this.vert, a.angles ? fmt.angle(s.vertical_deg) : OFF);
    setAttr(this.vert, "data-verdict", a.angles ? fmt.verdict(s.vertical_deg, TARGET_VERTICAL_DEG) : null);
    setText(this.horiz, a.angles ? fmt.angle(s.horizontal_deg) : OFF);
    setAttr(this.horiz, "data-verdict", a.angles ? fmt.verdict(s.horizontal_deg, TARGET_HORIZONTAL_DEG) : null);
    // The gauge.
    setText(this.gSyringe, s.tool !== "tuohy" ? `${toolLabel(s.tool).toLowerCase()} in hand` : blind ? blindSyringeLine(s) : syringeLine(s));
    setAttr(this.gSyringe, "data-syringe", s.syringe_fitted ? (s.syringe?.contents ?? "saline") : "off");
    // Blind, the gauge reads nothing (its bar, its number and its LOSS OF RESISTANCE would say it).
    const g = blind ? null : store.gauge();
    if (g) {
      const state = g.lor ? "lor" : "pressing";
      setAttr(this.gauge, "data-state", state);
      this.gFill.style.width = `${Math.min(100, (g.kpa / GAUGE_FULL_KPA) * 100)}%`;
      this.gPeak.style.left = `${Math.min(100, (g.peak / GAUGE_FULL_KPA) * 100)}%`;
      setText(this.gValue, fmt.pressure(g.kpa));
    } else {
      setAttr(this.gauge, "data-state", blind ? "blind" : "idle");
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

/** The syringe's line under the gauge: what it holds, where the plunger is, what it pushes back with. */
export function syringeLine(s: LiveSample): string {
  if (!s.syringe_fitted) return "not fitted — 1 saline, 9 air";
  const y = s.syringe;
  if (!y) return s.plunger_pressed ? "plunger pressed" : "fitted — hold 2 to press";
  const what = `${y.contents} ${y.barrel_ml.toFixed(1)} mL`;
  const plunger = `plunger ${y.plunger_mm.toFixed(1)} mm, ${y.force_n.toFixed(1)} N`;
  return s.plunger_pressed ? `${what} · ${plunger}` : `${what} · hold 2 to press`;
}
