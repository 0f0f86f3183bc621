//! The messages between the page's `SceneView` and the renderer's worker (structured clones).

import type { LayerSpan, SpineGeometry } from "../anatomy";
import type { PatientView } from "../net/protocol";
import type { CameraPose } from "./core";
import type { Frame } from "./layer";
import type { CameraPreset, Posture } from "./pose";

export type ToWorker =
  | { kind: "init"; canvas: OffscreenCanvas; software: boolean; pixelRatio: number }
  | { kind: "posture"; posture: Posture }
  | { kind: "preset"; preset: CameraPreset }
  | { kind: "rebuild"; patient: PatientView | null; spans: readonly LayerSpan[]; spine: SpineGeometry }
  | { kind: "draw"; frame: Frame; camera: CameraPose; width: number; height: number }
  | { kind: "dispose" };

export type FromWorker =
  | { kind: "ready" }
  | { kind: "drawn"; ms: number; animating: boolean }
  | { kind: "error"; message: string };
