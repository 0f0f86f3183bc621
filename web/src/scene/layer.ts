//! One visual feature of the scene: built from the patient, updated per frame, disposed by its
//! owner (the lichtblick pattern, STYLE.md).

import type { Object3D } from "three";
import type { LayerSpan, SpineGeometry } from "../anatomy";
import type { LiveSample, PatientView } from "../net/protocol";

/** What every scene layer sees each frame. */
export interface Frame {
  sample: LiveSample | null;
  spans: readonly LayerSpan[];
  /** Where the current track met the skin, and its direction (patient frame); null off track. */
  track: { entry: [number, number, number]; dir: [number, number, number] } | null;
  aids: Aids;
  trainer: TrainerDraw | null;
  /** Seconds, for gentle animation. */
  t: number;
  /** Recorded needle paths (the player's: its own and a ghost's); none live. */
  paths?: PathDraw[];
}

/** A recorded needle's whole path (the traceback) and, for a ghost, its needle now. */
export interface PathDraw {
  /** Which path layer draws it. */
  role: "own" | "ghost";
  /** x, y, z per point, patient frame, mm (the buffer may be longer than `count`). */
  positions: Float32Array;
  /** Points loaded; the first `shown` are before the current time (drawn brighter). */
  count: number;
  shown: number;
  /** The ghost's needle at the current time (tip and hub-to-tip direction), or null. */
  needle: { tip: [number, number, number]; dir: [number, number, number] } | null;
}

export interface Aids {
  /** Skin drawn see-through, the spine and the layers visible. */
  seeThrough: boolean;
  /** The layers at the site shown. */
  layers: boolean;
  /** The tip's trail. */
  trail: boolean;
  /** Vertebra labels and the L3-L4 site marker. */
  labels: boolean;
}

/** The trainer's things to draw: the catheter and the skin mark (null before the server says). */
export interface TrainerDraw {
  /** The mark on the skin, mm. */
  mark_mm: [number, number] | null;
  /** The catheter, from its tail outside the skin to its tip (patient frame, mm), or null. */
  catheter: { from: [number, number, number]; to: [number, number, number] } | null;
  /** Whether the needle is out; blood in the catheter. */
  needleRemoved: boolean;
  blood: boolean;
}

export interface SceneLayer {
  readonly object: Object3D;
  /** The patient or the stack changed: rebuild what depends on them. */
  rebuild?(patient: PatientView | null, spans: readonly LayerSpan[], spine: SpineGeometry): void;
  update(f: Frame): void;
  /** Whether the layer animates by itself (the view redraws now and then though nothing changed). */
  animating?(): boolean;
  dispose(): void;
}
