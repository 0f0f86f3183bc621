//! How the HUD writes numbers: fixed decimals, units, a dash for what is not known, and the
//! angles' verdict against their targets. Pure functions (the unit tests pin them).

import { layerStyle } from "../anatomy";

const DASH = "—";

const finite = (v: number | null | undefined): v is number => typeof v === "number" && Number.isFinite(v);

/** 23.4 mm; depths above the skin read as 0.0 (the model counts depth from contact). */
export function depth(mm: number | null | undefined): string {
  if (!finite(mm)) return DASH;
  return `${Math.max(0, mm).toFixed(1)} mm`;
}

/** 7.60 N (two decimals under 10 N, one above). */
export function force(n: number | null | undefined): string {
  if (!finite(n)) return DASH;
  const a = Math.abs(n);
  return `${a < 10 ? n.toFixed(2) : n.toFixed(1)} N`;
}

/** 18.2 kPa, or a dash while the plunger is up. */
export function pressure(kpa: number | null | undefined): string {
  if (!finite(kpa)) return DASH;
  return `${kpa.toFixed(1)} kPa`;
}

/** +12.0° (signed, one decimal). */
export function angle(deg: number | null | undefined): string {
  if (!finite(deg)) return DASH;
  const r = Math.round(deg * 10) / 10;
  const s = r > 0 ? "+" : r < 0 ? "−" : "";
  return `${s}${Math.abs(r).toFixed(1)}°`;
}

export type Verdict = "on" | "near" | "off";

/** Whether an angle is within its target range, within `near` degrees of it, or off. */
export function verdict(deg: number, range: readonly [number, number], near = 3): Verdict {
  if (deg >= range[0] && deg <= range[1]) return "on";
  const miss = deg < range[0] ? range[0] - deg : deg - range[1];
  return miss <= near ? "near" : "off";
}

/** "target 10–15°". */
export function targetRange(range: readonly [number, number]): string {
  return `target ${range[0]}–${range[1]}°`;
}

/** The tissue at the tip, as a person says it. */
export function tissue(layer: string | null | undefined, inTissue: boolean): string {
  if (!inTissue || !layer) return "Outside the patient";
  return layerStyle(layer).label;
}

/** 1:05.3 (minutes:seconds.tenths). */
export function clock(seconds: number | null | undefined): string {
  if (!finite(seconds) || seconds < 0) return DASH;
  const m = Math.floor(seconds / 60);
  const s = seconds - m * 60;
  return `${m}:${s.toFixed(1).padStart(4, "0")}`;
}

/** The score, or a dash when no trainer scores this session. */
export function score(points: number | null | undefined): string {
  if (!finite(points)) return DASH;
  return Math.round(points).toLocaleString("en-GB");
}

/** A vector of three, in a unit: (0.00, −1.58, 7.43) N. */
export function vec3(v: readonly number[] | null | undefined, unit: string, digits = 2): string {
  if (!v || v.length !== 3 || !v.every(finite)) return DASH;
  return `(${v.map((x) => (Object.is(Math.round(x * 10 ** digits), -0) ? 0 : x).toFixed(digits).replace("-", "−")).join(", ")}) ${unit}`;
}
