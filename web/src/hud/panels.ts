//! The properties panel (table 18's influence sliders, live: section 5.2 "sliders scale each
//! property's influence from 0 to 1") and the details panel (depth, forces x/y/z, position,
//! direction, angles, pressure, the loop's health).

import type { InfluencesMsg, VisualAids } from "../net/protocol";
import type { Store } from "../state/store";
import { el, h, setText } from "./dom";
import * as fmt from "./format";

export const INFLUENCES: Array<{ key: keyof InfluencesMsg; label: string }> = [
  { key: "stiffness", label: "Stiffness (restriction spring)" },
  { key: "damping", label: "Damping" },
  { key: "static_friction", label: "Static friction (skin)" },
  { key: "dynamic_friction", label: "Dynamic friction (skin)" },
  { key: "pop_through", label: "Pop-through" },
  { key: "punctured_static_friction", label: "Punctured static friction" },
  { key: "punctured_dynamic_friction", label: "Punctured dynamic friction" },
  { key: "bending", label: "Needle bending" },
];

export const defaultInfluences = (): InfluencesMsg => ({
  stiffness: 1,
  damping: 1,
  static_friction: 1,
  dynamic_friction: 1,
  pop_through: 1,
  punctured_static_friction: 1,
  punctured_dynamic_friction: 1,
  bending: 1,
});

export class PropertiesPanel {
  readonly values = defaultInfluences();
  private timer: ReturnType<typeof setTimeout> | null = null;
  private readonly rows: HTMLElement[] = [];
  private readonly inputs: Array<[keyof InfluencesMsg, HTMLInputElement, HTMLOutputElement]> = [];

  constructor(private readonly send: (v: InfluencesMsg) => boolean) {
    const host = el("sliders");
    for (const { key, label } of INFLUENCES) {
      const out = h("output", {}, "1.00");
      const input = h("input", { type: "range", min: "0", max: "1", step: "0.05", value: "1", "aria-label": label, "data-influence": key });
      input.addEventListener("input", () => {
        this.values[key] = Number(input.value);
        out.textContent = this.values[key].toFixed(2);
        // Coalesce a drag into a few messages a second.
        if (this.timer) return;
        this.timer = setTimeout(() => {
          this.timer = null;
          send({ ...this.values });
        }, 80);
      });
      const row = h("label", { class: "slider" });
      row.append(h("span", {}, label), input, out);
      host.append(row);
      this.rows.push(row);
      this.inputs.push([key, input, out]);
    }
  }

  /**
   * Follows the session: a scored attempt runs at the model's own influences (every slider at
   * 1) and fixes them until it ends (the station refuses a change); a practice attempt keeps the
   * sliders where they were, sent again to its new model.
   */
  follow(session: { outcome: string; options: { practice?: boolean } } | null): void {
    const running = session?.outcome === "running";
    const locked = running && !session.options.practice;
    if (locked) this.show(defaultInfluences());
    else if (running && INFLUENCES.some(({ key }) => this.values[key] !== 1)) this.send({ ...this.values });
    for (const [, input] of this.inputs) input.disabled = locked;
    const note = el("props-note");
    note.hidden = !locked;
    setText(note, locked ? "Fixed during a scored attempt. A practice attempt (chosen at the set-up) keeps them free." : "");
  }

  private show(v: InfluencesMsg): void {
    for (const [key, input, out] of this.inputs) {
      this.values[key] = v[key];
      input.value = String(v[key]);
      out.textContent = v[key].toFixed(2);
    }
  }

  /** Removes the sliders (their listeners with them) and a message not sent yet. */
  dispose(): void {
    if (this.timer) clearTimeout(this.timer);
    this.timer = null;
    for (const r of this.rows.splice(0)) r.remove();
  }
}

export class DetailsPanel {
  private readonly cells = new Map<string, HTMLElement>();
  private readonly terms: HTMLElement[] = [];

  constructor() {
    const host = el("dt");
    for (const k of ["Depth", "Front", "Model force", "Rendered force", "Tip", "Direction", "Angles", "Pressure", "Stage", "Safety gain", "Loop", "Ticks"]) {
      const dt = h("dt", {}, k);
      const dd = h("dd", {}, "—");
      host.append(dt, dd);
      this.terms.push(dt, dd);
      this.cells.set(k, dd);
    }
  }

  /** Removes the readouts it added. */
  dispose(): void {
    for (const e of this.terms.splice(0)) e.remove();
    this.cells.clear();
  }

  private set(k: string, v: string): void {
    const c = this.cells.get(k);
    if (c) setText(c, v);
  }

  /** Writes the readouts; an aid switched off hides what it would show (depth, forces, angles). */
  update(store: Pick<Store, "sample" | "health">, aids: VisualAids = { depth: true, layers_visible: true, angles: true, force_readout: true }): void {
    const s = store.sample;
    const hl = store.health;
    if (hl) {
      this.set("Loop", `p99 ${hl.period_p99_us.toFixed(0)} µs · late ${hl.late_ticks} · dropped ${hl.dropped_samples}`);
      this.set("Ticks", String(hl.ticks));
    }
    if (!s) return;
    const OFF = "off (aid)";
    this.set("Depth", aids.depth ? fmt.depth(s.depth_mm) : OFF);
    this.set("Front", aids.depth ? fmt.depth(s.front_mm) : OFF);
    this.set("Model force", aids.force_readout ? fmt.vec3(s.model_force_n, "N") : OFF);
    this.set("Rendered force", aids.force_readout ? fmt.vec3(s.rendered_force_n, "N") : OFF);
    this.set("Tip", aids.depth ? fmt.vec3(s.tip_mm, "mm", 1) : OFF);
    this.set("Direction", aids.angles ? fmt.vec3(s.direction, "", 3) : OFF);
    this.set("Angles", aids.angles ? `${fmt.angle(s.vertical_deg)} vertical, ${fmt.angle(s.horizontal_deg)} horizontal` : OFF);
    this.set("Pressure", s.pressure_kpa === null ? "plunger up" : fmt.pressure(s.pressure_kpa));
    this.set("Stage", !s.in_tissue ? "outside" : aids.layers_visible ? `${s.layer ?? "—"}, ${s.stage === "pre" ? "before puncture" : "punctured"}` : OFF);
    this.set("Safety gain", `${Math.round(s.safety_gain * 100)} %`);
  }
}
