//! The set-up screen: the trainee (picked from past sessions or new), the patient (presets and
//! measures, with a live preview from /api/patient: scale factor, BMI, layers, depth to the
//! epidural space), mode, difficulty (spine flexion, a false loss of resistance, the chance of
//! blood in the catheter) and the visual aids (the scored four go to the server in `options`;
//! the vertebra labels and the trail are this page's own), and the station's device and loop.

import { unaided } from "./blind";
import { layerSpans, type LayerSpan } from "./anatomy";
import { el, h, setText } from "./hud/dom";
import * as fmt from "./hud/format";
import { ApiError, fetchDevice, fetchPatient, fetchStationTrainees, putStationTrainee, type Trainee } from "./net/api";
import type { Approach, ClientMessage, PatientSpec, PatientView, Sex, TargetInterspace, Tip, VisualAids } from "./net/protocol";
import type { Posture } from "./scene/view";

/** The thesis's thin and obese patients (section 4.1: S = 1.095 and 1.830) and an average one,
 *  as the trainer's presets have them (gateway/crates/trainer/src/settings.rs). */
export const PRESETS: Record<string, PatientSpec> = {
  thin: { weight_kg: 58.2, height_m: 1.72, age_years: 19 },
  average: { weight_kg: 70, height_m: 1.7, age_years: 30 },
  obese: { weight_kg: 119.5, height_m: 1.56, age_years: 34 },
};

/** The population a random patient is drawn from, uniformly (the trainer's RANDOM_* ranges). */
export const RANDOM_RANGES = { weight_kg: [50, 120], height_m: [1.5, 1.9], age_years: [18, 65] } as const;

/** A patient drawn from RANDOM_RANGES with `rand` (0..1), rounded as the form shows it. */
export function randomPatient(rand: () => number = Math.random): PatientSpec {
  const draw = ([lo, hi]: readonly [number, number]) => lo + (hi - lo) * rand();
  return {
    weight_kg: Math.round(draw(RANDOM_RANGES.weight_kg) * 10) / 10,
    height_m: Math.round(draw(RANDOM_RANGES.height_m) * 100) / 100,
    age_years: Math.round(draw(RANDOM_RANGES.age_years)),
  };
}

export interface Choice {
  start: Extract<ClientMessage, { type: "start_session" }>;
  /** The page's own display choices (not scored). */
  display: { labels: boolean; trail: boolean };
  posture: Posture;
}

export class Setup {
  private readonly form = el<HTMLFormElement>("setup-form");
  private readonly trainee = el<HTMLInputElement>("trainee");
  private readonly height = el<HTMLInputElement>("height");
  private readonly weight = el<HTMLInputElement>("weight");
  private readonly age = el<HTMLInputElement>("age");
  private readonly error = el("setup-error");
  private abort: AbortController | null = null;
  private debounce: ReturnType<typeof setTimeout> | null = null;
  /** Removes the form's listeners (`dispose`). */
  private readonly listeners = new AbortController();
  /** The station's trainees by name (their cohort and alias fill in when one is picked). */
  private known = new Map<string, Trainee>();
  /** The previewed patient (null while it is being fetched or is invalid). */
  preview: PatientView | null = null;

  constructor(
    private readonly onPreview: (p: PatientView, spans: LayerSpan[]) => void,
    private readonly onStart: (c: Choice) => void,
    private readonly storage: Storage | null,
    /** Watching a station through the hub (`/watch/{id}`): the station's own routes are not there, so none is asked. */
    private readonly throughHub = false,
  ) {
    const { signal } = this.listeners;
    this.trainee.value = storage?.getItem("tuohy.trainee") ?? "";
    el<HTMLInputElement>("cohort").value = storage?.getItem("tuohy.cohort") ?? "";
    el<HTMLInputElement>("alias").value = storage?.getItem("tuohy.alias") ?? "";
    for (const b of this.form.querySelectorAll<HTMLButtonElement>("[data-preset]")) {
      b.addEventListener("click", () => this.applyPreset(b.dataset.preset ?? "average"), { signal });
    }
    for (const i of [this.height, this.weight, this.age]) i.addEventListener("input", () => this.schedulePreview(), { signal });
    this.trainee.addEventListener(
      "change",
      () => {
        const t = this.known.get(this.trainee.value.trim());
        this.showCohort(t);
        if (!t) return;
        el<HTMLInputElement>("alias").value = t.alias ?? "";
      },
      { signal },
    );
    this.form.addEventListener(
      "submit",
      (e) => {
        e.preventDefault();
        this.submit();
      },
      { signal },
    );
    for (const [id, fmtv] of [
      ["flexion", (v: number) => v.toFixed(2)],
      ["blood", (v: number) => `${Math.round(v * 100)} %`],
    ] as const) {
      const i = el<HTMLInputElement>(id);
      const out = el(`${id}-v`);
      const show = () => setText(out, fmtv(Number(i.value)));
      i.addEventListener("input", show, { signal });
      show();
    }
    for (const id of ["aid-depth", "aid-layers", "aid-angles", "aid-force"]) el(id).addEventListener("change", () => this.showBlindPreview(), { signal });
    this.showBlindPreview();
    this.applyPreset("average");
    void this.loadTrainees();
  }

  /**
   * A known trainee's cohort is theirs, kept by the instructors' roster (docs/review.md,
   * "Rosters"): shown, not editable. A new trainee may name a cohort of the roster.
   */
  private showCohort(t: Trainee | undefined): void {
    const c = el<HTMLInputElement>("cohort");
    // From a known trainee to a new name: the known one's cohort is not the new one's.
    if (!t && c.readOnly) c.value = "";
    c.readOnly = t !== undefined;
    c.title = t ? "Set by an instructor (the roster)" : "A cohort of the roster, or none";
    if (t) c.value = t.cohort === "unassigned" ? "" : t.cohort;
  }

  /** With every aid off the attempt will be blind (blind.ts): the preview keeps the depths to itself. */
  private showBlindPreview(): void {
    const blind = unaided(this.aids());
    el("preview").toggleAttribute("data-blind", blind);
    el("pv-blind").hidden = !blind;
  }

  private applyPreset(name: string): void {
    const p = name === "random" ? randomPatient() : (PRESETS[name] ?? PRESETS.average!);
    this.height.value = p.height_m.toFixed(2);
    this.weight.value = String(p.weight_kg);
    this.age.value = String(p.age_years);
    for (const b of this.form.querySelectorAll<HTMLButtonElement>("[data-preset]")) b.setAttribute("aria-pressed", String(b.dataset.preset === name));
    this.schedulePreview(0);
  }

  patient(): PatientSpec {
    return { height_m: Number(this.height.value), weight_kg: Number(this.weight.value), age_years: Number(this.age.value) };
  }

  private schedulePreview(delay = 150): void {
    for (const b of this.form.querySelectorAll<HTMLButtonElement>("[data-preset]")) {
      const p = PRESETS[b.dataset.preset ?? ""];
      const cur = this.patient();
      b.setAttribute("aria-pressed", String(!!p && p.height_m === cur.height_m && p.weight_kg === cur.weight_kg && p.age_years === cur.age_years));
    }
    if (this.debounce) clearTimeout(this.debounce);
    this.debounce = setTimeout(() => void this.refreshPreview(), delay);
  }

  /** Removes the form's listeners, cancels a pending preview and its fetch. */
  dispose(): void {
    this.listeners.abort();
    if (this.debounce) clearTimeout(this.debounce);
    this.debounce = null;
    this.abort?.abort();
  }

  async refreshPreview(): Promise<void> {
    if (this.throughHub) return;
    this.abort?.abort();
    const ac = new AbortController();
    this.abort = ac;
    const err = el("pv-error");
    try {
      const v = await fetchPatient(this.patient(), ac.signal);
      if (ac.signal.aborted) return;
      const spans = layerSpans(v.layers);
      this.preview = v;
      setText(err, "");
      setText(el("pv-scale"), v.scale_factor.toFixed(3));
      setText(el("pv-bmi"), `${v.bmi.toFixed(1)} kg/m²`);
      setText(el("pv-dse"), `${v.dse_mm.toFixed(1)} mm`);
      const body = el("pv-layers").querySelector("tbody")!;
      body.replaceChildren(
        ...spans.map((s) => {
          const tr = h("tr");
          const name = h("td");
          const sw = h("span", { class: "swatch" });
          sw.style.background = `#${s.color.toString(16).padStart(6, "0")}`;
          name.append(sw, document.createTextNode(s.label));
          tr.append(name, h("td", {}, `${s.thickness_mm.toFixed(1)} mm`), h("td", {}, fmt.depth(s.top_mm)));
          return tr;
        }),
      );
      this.onPreview(v, spans);
    } catch (e) {
      if ((e as Error).name === "AbortError") return;
      this.preview = null;
      setText(err, e instanceof ApiError ? e.message : `the preview failed: ${(e as Error).message}`);
    }
  }

  private async loadTrainees(): Promise<void> {
    if (this.throughHub) return;
    try {
      // The station's trainees (docs/review.md).
      const trainees = await fetchStationTrainees();
      this.known = new Map(trainees.map((t) => [t.name, t]));
      el("trainees").replaceChildren(...trainees.map((t) => h("option", { value: t.name }, t.alias ? `${t.name} (${t.alias}, ${t.cohort})` : `${t.name} (${t.cohort})`)));
      this.showCohort(this.known.get(this.trainee.value.trim()));
    } catch {
      /* no trainees to offer: the field still takes a new name */
    }
  }

  async refreshStation(): Promise<void> {
    if (this.throughHub) {
      setText(el("st-device"), "watched through the hub: the station's own page shows its device");
      setText(el("st-loop"), "—");
      this.showError("Watching through the hub: nothing here drives the station. Its next attempt shows here when it starts.");
      return;
    }
    try {
      const d = await fetchDevice();
      setText(el("st-device"), `${d.device.model} (${d.device.backend}, ${d.device.serial}), up to ${d.device.nominal_max_force_n} N`);
      setText(el("st-loop"), `p99 ${d.period_p99_us.toFixed(0)} µs, ${d.late_ticks} late ticks, ${d.dropped_samples} dropped, ${d.faults} faults`);
    } catch (e) {
      setText(el("st-device"), `unknown: ${(e as Error).message}`);
      setText(el("st-loop"), "—");
    }
  }

  showError(message: string): void {
    setText(this.error, message);
  }

  private checked(id: string): boolean {
    return el<HTMLInputElement>(id).checked;
  }

  /** The scored visual aids chosen. */
  aids(): VisualAids {
    return { depth: this.checked("aid-depth"), layers_visible: this.checked("aid-layers"), angles: this.checked("aid-angles"), force_readout: this.checked("aid-force") };
  }

  /**
   * Signs the trainee in at the station (docs/review.md: `PUT /api/station/trainee`, which creates
   * them).
   */
  private async signInTrainee(name: string): Promise<boolean> {
    // A known trainee is signed in as the roster has them; only a new one names a cohort.
    const cohort = this.known.has(name) ? "" : el<HTMLInputElement>("cohort").value.trim();
    const alias = el<HTMLInputElement>("alias").value.trim();
    this.storage?.setItem("tuohy.cohort", cohort);
    this.storage?.setItem("tuohy.alias", alias);
    try {
      await putStationTrainee({ name, ...(cohort ? { cohort } : {}), ...(alias ? { alias } : {}) });
      return true;
    } catch (e) {
      this.showError(`The trainee could not be signed in: ${(e as Error).message}`);
      return false;
    }
  }

  private submit(): void {
    const trainee = this.trainee.value.trim();
    if (!trainee) return this.showError("Enter the trainee's name or alias.");
    if (!this.preview) return this.showError("The patient's measures are not valid yet (see the preview).");
    this.storage?.setItem("tuohy.trainee", trainee);
    this.showError("");
    void this.signInTrainee(trainee).then((ok) => ok && this.start(trainee));
  }

  private start(trainee: string): void {
    const p = this.patient();
    this.onStart({
      start: {
        type: "start_session",
        trainee,
        patient: p,
        mode: el<HTMLSelectElement>("mode").value,
        options: {
          false_lor: this.checked("false-lor"),
          gauge: el<HTMLSelectElement>("needle-gauge").value,
          tip: el<HTMLSelectElement>("tip").value as Tip,
          seed: null,
          aids: this.aids(),
          spine_flexion: Number(el<HTMLInputElement>("flexion").value),
          interspace: el<HTMLSelectElement>("interspace").value as TargetInterspace,
          approach: el<HTMLSelectElement>("approach").value as Approach,
          sex: (el<HTMLSelectElement>("sex").value || null) as Sex | null,
          blood_probability: Number(el<HTMLInputElement>("blood").value),
          practice: this.checked("practice"),
        },
      },
      display: { labels: this.checked("aid-labels"), trail: this.checked("aid-trail") },
      posture: el<HTMLSelectElement>("posture").value as Posture,
    });
  }
}
