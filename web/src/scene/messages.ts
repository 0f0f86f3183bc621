//! The messages between the page's `SceneView` and the renderer's worker (structured clones).

import type { LayerSpan, SpineGeometry } from "../anatomy";
import type { PatientView } from "../net/protocol";
import type { CameraPose, SceneShown } from "./core";
import type { Frame, PathDraw } from "./layer";
import type { BackBuilt } from "./patient";
import type { SpineBuilt } from "./spine";
import type { CameraPreset, Posture } from "./pose";

export type ToWorker =
  | { kind: "init"; canvas: OffscreenCanvas; software: boolean; pixelRatio: number }
  | { kind: "posture"; posture: Posture }
  | { kind: "preset"; preset: CameraPreset }
  | { kind: "rebuild"; patient: PatientView | null; spans: readonly LayerSpan[]; spine: SpineGeometry }
  | { kind: "draw"; seq: number; frame: Frame; camera: CameraPose; width: number; height: number }
  /** Points of a recorded path from `offset` (points); `reset` starts the path over. */
  | { kind: "path"; role: PathDraw["role"]; reset: boolean; offset: number; points: Float32Array }
  | { kind: "precompile"; frame?: Frame }
  | { kind: "dispose" };

/** The messages that only set the scene up: `SceneCore.apply` takes them, on the page or in the worker. */
export type SceneCommand = Extract<ToWorker, { kind: "posture" | "preset" | "rebuild" }>;

export type FromWorker =
  | { kind: "ready" }
  | { kind: "drawn"; seq: number; ms: number; animating: boolean; shown: SceneShown }
  | { kind: "compiled" }
  /** After a rebuild: what the spine is made of, and the back's surface. */
  | { kind: "built"; spine: SpineBuilt; back: BackBuilt }
  | { kind: "error"; message: string };
