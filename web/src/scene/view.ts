//! The 3D view on the page: the camera, its orbit and presets, the canvas's size, and when to
//! draw (on demand). The drawing itself is a `SceneCore`, in a worker on an OffscreenCanvas where
//! the browser can (WebGL then never holds up the page's main thread: on a software rasteriser it
//! was most of each frame's script time), or on the page otherwise.

import { PerspectiveCamera } from "three";
import { OrbitControls } from "three/examples/jsm/controls/OrbitControls.js";
import { DEFAULT_SPINE, type LayerSpan, type SpineGeometry } from "../anatomy";
import { ObservedSize } from "../hud/size";
import type { PatientView } from "../net/protocol";
import type { CameraPose, SceneCore, SceneShown } from "./core";
import type { BackBuilt } from "./patient";
import type { SpineBuilt } from "./spine";
import type { Frame, PathDraw } from "./layer";
import type { FromWorker, SceneCommand, ToWorker } from "./messages";
import { presetPose, type CameraPreset, type Posture } from "./pose";

export type { CameraPreset, Posture } from "./pose";

/** How often a layer's animation alone redraws the view, ms. */
const ANIMATE_MS = 66;

export interface ViewOptions {
  /** Draw in a worker when the browser can (default true). */
  worker?: boolean;
  /** Each draw's time in the renderer, ms (for the bench), and what it showed. */
  onDraw?: (ms: number, shown: SceneShown) => void;
  /** The renderer failed after it started (the worker's WebGL, say). */
  onError?: (message: string) => void;
  /** The scene was rebuilt: what its spine is made of, and its back. */
  onBuilt?: (spine: SpineBuilt, back: BackBuilt) => void;
}

/** Where the drawing happens. */
interface Renderer {
  readonly where: "worker" | "page";
  send(m: SceneCommand | { kind: "dispose" }): void;
  /** Draws; `done` runs once the draw is on the canvas (or replaced by a newer one). */
  draw(f: Frame, camera: CameraPose, width: number, height: number, done: () => void): void;
  /** Compiles the shaders `frame` would draw with (its aids), ahead of drawing it. */
  precompile(frame?: Frame): Promise<void>;
  animating(): boolean;
}

export class SceneView {
  readonly camera = new PerspectiveCamera(35, 1, 2, 6000);
  private readonly controls: OrbitControls;
  private readonly client: ObservedSize;
  private readonly renderer: Renderer;
  private posture: Posture = "sitting";
  private dirty = true;
  private lastKey = "";
  private lastDraw = -Infinity;
  private width = 0;
  private height = 0;
  preset: CameraPreset = "trainee";
  /** Frames the renderer has finished drawing. */
  drawn = 0;
  /** What the last frame drawn showed (null before one): for the browser tests. */
  shown: SceneShown | null = null;
  /** What the spine was last built of (null before the renderer says): for the browser tests. */
  built: SpineBuilt | null = null;
  /** What the back's surface was last built with (null likewise): for the browser tests. */
  back: BackBuilt | null = null;
  /** Draws asked for, and those finished: `whenDrawn` waits for the one asked for last. */
  private asked = 0;
  private finished = 0;
  private waiters: { seq: number; resolve: () => void }[] = [];

  /** Whether WebGL runs on a software rasteriser (no GPU): the view then draws fewer pixels. */
  readonly software: boolean;

  constructor(canvas: HTMLCanvasElement, options: ViewOptions = {}) {
    this.software = softwareGl();
    const drawn: ViewOptions = {
      onDraw: (ms, shown) => {
        this.drawn++;
        this.shown = shown;
        options.onDraw?.(ms, shown);
      },
      onError: options.onError,
      onBuilt: (spine, back) => {
        this.built = spine;
        this.back = back;
        options.onBuilt?.(spine, back);
      },
    };
    const pixelRatio = this.software ? 0.5 : Math.min(2, window.devicePixelRatio || 1);
    this.renderer =
      options.worker !== false && workerCanDraw(canvas)
        ? new WorkerRenderer(canvas, this.software, pixelRatio, drawn)
        : new PageRenderer(canvas, this.software, pixelRatio, drawn, () => (this.dirty = true));
    this.client = new ObservedSize(canvas, () => (this.dirty = true));
    this.controls = new OrbitControls(this.camera, canvas);
    this.controls.enableDamping = false;
    this.controls.addEventListener("change", () => (this.dirty = true));
    this.setPreset("trainee");
  }

  /** Where the view draws: in a worker, or on the page. */
  get drawsIn(): "worker" | "page" {
    return this.renderer.where;
  }

  setPosture(p: Posture): void {
    this.posture = p;
    this.renderer.send({ kind: "posture", posture: p });
    this.setPreset(this.preset);
  }

  setPreset(p: CameraPreset): void {
    this.preset = p;
    const pose = presetPose(this.posture, p);
    this.renderer.send({ kind: "preset", preset: p });
    this.camera.position.copy(pose.eye);
    this.controls.target.copy(pose.target);
    this.camera.up.set(0, 1, 0);
    this.controls.update();
    this.dirty = true;
  }

  rebuild(patient: PatientView | null, spans: readonly LayerSpan[], spine: SpineGeometry = DEFAULT_SPINE): void {
    this.renderer.send({ kind: "rebuild", patient, spans, spine });
    this.dirty = true;
  }

  resize(): void {
    const w = this.client.width;
    const h = this.client.height;
    if (!w || !h || (w === this.width && h === this.height)) return;
    this.width = w;
    this.height = h;
    this.camera.aspect = w / h;
    this.camera.updateProjectionMatrix();
    this.dirty = true;
  }

  /**
   * Draws the frame, on demand: only when what is drawn changed (the sample's pose and state, the
   * track, the aids, the trainer's marks), the camera or the scene changed, or a layer animates
   * (the plunger settling, the glow of the layer at the tip, at most every ANIMATE_MS). A sample
   * that moves nothing costs no WebGL call.
   */
  render(f: Frame): void {
    this.resize();
    if (!this.width || !this.height) return;
    const key = frameKey(f);
    const now = f.t * 1000;
    const animating = this.renderer.animating() && now - this.lastDraw >= ANIMATE_MS;
    if (!this.dirty && key === this.lastKey && !animating) return;
    this.lastKey = key;
    this.lastDraw = now;
    this.dirty = false;
    const c = this.camera;
    const pose: CameraPose = {
      position: [c.position.x, c.position.y, c.position.z],
      quaternion: [c.quaternion.x, c.quaternion.y, c.quaternion.z, c.quaternion.w],
      fov: c.fov,
      near: c.near,
      far: c.far,
    };
    const seq = ++this.asked;
    this.renderer.draw(f, pose, this.width, this.height, () => this.finish(seq));
  }

  private finish(seq: number): void {
    this.finished = Math.max(this.finished, seq);
    const due = this.waiters.filter((w) => w.seq <= this.finished);
    if (!due.length) return;
    this.waiters = this.waiters.filter((w) => w.seq > this.finished);
    for (const w of due) w.resolve();
  }

  /** Resolves once the last frame asked for is on the canvas (at once when nothing is pending). */
  whenDrawn(): Promise<void> {
    if (this.finished >= this.asked) return Promise.resolve();
    return new Promise((resolve) => this.waiters.push({ seq: this.asked, resolve }));
  }

  /**
   * Compiles the scene's shaders ahead of the first draw (without blocking, where it can), as
   * `frame` would draw it: its aids change materials (the see-through skin is another shader).
   */
  precompile(frame?: Frame): Promise<void> {
    return this.renderer.precompile(frame);
  }

  invalidate(): void {
    this.dirty = true;
  }

  dispose(): void {
    this.renderer.send({ kind: "dispose" });
    this.controls.dispose();
    this.client.dispose();
  }
}

/**
 * Draws on the page's main thread. The renderer (three.js's WebGL side, most of its code) is a
 * chunk of its own, loaded only here: a page that draws in the worker never loads it. Commands
 * that come before it has loaded wait for it; a draw before it is a frame not drawn (`ready`
 * then asks for another).
 */
class PageRenderer implements Renderer {
  readonly where = "page";
  private core: SceneCore | null = null;
  private readonly loaded: Promise<SceneCore | null>;
  private queued: SceneCommand[] = [];
  private disposed = false;

  constructor(
    canvas: HTMLCanvasElement,
    software: boolean,
    pixelRatio: number,
    private readonly options: ViewOptions,
    ready: () => void,
  ) {
    this.loaded = import("./core")
      .then((m) => {
        if (this.disposed) return null;
        this.core = new m.SceneCore(canvas, software, pixelRatio);
        for (const c of this.queued.splice(0)) this.send(c);
        ready();
        return this.core;
      })
      .catch((e: Error) => {
        // The chunk did not load, or this browser has no WebGL (SceneCore's constructor throws).
        options.onError?.(e.message);
        return null;
      });
  }

  send(m: SceneCommand | { kind: "dispose" }): void {
    if (m.kind === "dispose") {
      this.disposed = true;
      this.core?.dispose();
      this.core = null;
    } else if (!this.core) {
      if (!this.disposed) this.queued.push(m);
    } else {
      this.core.apply(m);
      if (m.kind === "rebuild") this.options.onBuilt?.(this.core.spineBuilt, this.core.backBuilt);
    }
  }

  draw(f: Frame, camera: CameraPose, width: number, height: number, done: () => void): void {
    if (this.core) {
      const t0 = performance.now();
      this.core.draw(f, camera, width, height);
      this.options.onDraw?.(performance.now() - t0, this.core.shown());
    }
    done();
  }

  precompile(frame?: Frame): Promise<void> {
    return this.loaded.then((core) => core?.precompile(frame));
  }

  animating(): boolean {
    return this.core?.animating() ?? false;
  }
}

/**
 * Draws in a worker. At most one draw is in flight: a frame that comes while the worker is busy
 * waits, and a newer one replaces it, so a slow rasteriser drops frames instead of falling behind.
 */
class WorkerRenderer implements Renderer {
  readonly where = "worker";
  private readonly worker: Worker;
  private busy = false;
  private waiting: Extract<ToWorker, { kind: "draw" }> | null = null;
  private layerAnimates = false;
  /** Each draw in flight or waiting, by its sequence number: its `done`. */
  private readonly dones = new Map<number, () => void>();
  private compiled: (() => void)[] = [];
  /** Per recorded path: the page's buffer last seen, and how many of its points the worker has. */
  private readonly paths = new Map<PathDraw["role"], { source: Float32Array; sent: number }>();

  constructor(canvas: HTMLCanvasElement, software: boolean, pixelRatio: number, options: ViewOptions) {
    const offscreen = canvas.transferControlToOffscreen();
    this.worker = new Worker(new URL("./worker.ts", import.meta.url), { type: "module", name: "tuohy-3d" });
    this.worker.onmessage = (e: MessageEvent<FromWorker>) => {
      const m = e.data;
      if (m.kind === "drawn") {
        this.busy = false;
        this.layerAnimates = m.animating;
        options.onDraw?.(m.ms, m.shown);
        for (const [seq, done] of this.dones) {
          if (seq > m.seq) break;
          this.dones.delete(seq);
          done();
        }
        if (this.waiting) {
          const next = this.waiting;
          this.waiting = null;
          this.post(next);
        }
      } else if (m.kind === "built") {
        options.onBuilt?.(m.spine, m.back);
      } else if (m.kind === "compiled") {
        for (const f of this.compiled.splice(0)) f();
      } else if (m.kind === "error") {
        options.onError?.(m.message);
      }
    };
    this.worker.onerror = (e) => options.onError?.(e.message || "the 3D view's worker failed");
    this.post({ kind: "init", canvas: offscreen, software, pixelRatio }, [offscreen]);
  }

  private post(m: ToWorker, transfer: Transferable[] = []): void {
    if (m.kind === "draw") this.busy = true;
    this.worker.postMessage(m, transfer);
  }

  send(m: SceneCommand | { kind: "dispose" }): void {
    this.post(m);
    if (m.kind === "dispose") this.worker.terminate();
  }

  draw(frame: Frame, camera: CameraPose, width: number, height: number, done: () => void): void {
    // A recorded path goes once, as it grows, not with every frame (ten minutes are 7 MB).
    const paths = frame.paths?.map((p) => {
      this.syncPath(p);
      return { ...p, positions: NO_POINTS };
    });
    const seq = ++this.seq;
    this.dones.set(seq, done);
    const m = { kind: "draw" as const, seq, frame: { ...frame, paths }, camera, width, height };
    if (this.busy) this.waiting = m;
    else this.post(m);
  }

  private seq = 0;

  private syncPath(p: PathDraw): void {
    const known = this.paths.get(p.role);
    const reset = !known || known.source !== p.positions;
    // The page's buffer is replaced when it grows (its points kept) or for another recording:
    // either way the worker starts the path over from what the new buffer holds.
    const from = reset ? 0 : known.sent;
    if (reset || p.count > from) {
      const points = p.positions.slice(from * 3, p.count * 3);
      this.worker.postMessage({ kind: "path", role: p.role, reset, offset: from, points } satisfies ToWorker, [points.buffer]);
      this.paths.set(p.role, { source: p.positions, sent: p.count });
    }
  }

  precompile(frame?: Frame): Promise<void> {
    return new Promise((resolve) => {
      this.compiled.push(resolve);
      this.post({ kind: "precompile", frame });
    });
  }

  animating(): boolean {
    return this.layerAnimates;
  }
}

const NO_POINTS = new Float32Array(0);

/** What the layers draw from a frame, as a string: equal keys draw the same picture. */
export function frameKey(f: Frame): string {
  const s = f.sample;
  const a = f.aids;
  let k = `${+a.seeThrough}${+a.layers}${+a.trail}${+a.labels}`;
  if (s) {
    k += `|${s.tip_mm[0]},${s.tip_mm[1]},${s.tip_mm[2]}|${s.direction[0]},${s.direction[1]},${s.direction[2]}`;
    k += `|${s.tool}|${+s.syringe_fitted}${+s.plunger_pressed}${+s.in_tissue}|${s.pressure_kpa}|${s.syringe?.contents}${s.syringe?.barrel_ml}|${s.layer}|${s.stage}|${s.depth_mm}|${s.front_mm}`;
  }
  for (const p of f.paths ?? []) {
    k += `|${p.role}${p.count},${p.shown}`;
    if (p.needle) k += `,${p.needle.tip.join(",")},${p.needle.dir.join(",")}`;
  }
  const tr = f.track;
  if (tr) k += `|${tr.entry[0]},${tr.entry[1]},${tr.entry[2]}|${tr.dir[0]},${tr.dir[1]},${tr.dir[2]}`;
  const t = f.trainer;
  if (t) {
    k += `|${t.mark_mm?.[0]},${t.mark_mm?.[1]}|${+t.needleRemoved}${+t.blood}`;
    const c = t.catheter;
    if (c) k += `|${c.from[0]},${c.from[1]},${c.from[2]},${c.to[0]},${c.to[1]},${c.to[2]}`;
  }
  return k;
}

/** Whether a worker can draw this canvas: OffscreenCanvas with WebGL 2 (what three.js needs). */
function workerCanDraw(canvas: HTMLCanvasElement): boolean {
  if (typeof Worker === "undefined" || typeof OffscreenCanvas === "undefined" || typeof canvas.transferControlToOffscreen !== "function") return false;
  try {
    const gl = new OffscreenCanvas(1, 1).getContext("webgl2");
    gl?.getExtension("WEBGL_lose_context")?.loseContext();
    return gl !== null;
  } catch {
    return false;
  }
}

/** Whether this browser's WebGL is a software rasteriser (SwiftShader, llvmpipe). */
function softwareGl(): boolean {
  try {
    const c = document.createElement("canvas");
    const gl = c.getContext("webgl2") ?? c.getContext("webgl");
    if (!gl) return false;
    const ext = gl.getExtension("WEBGL_debug_renderer_info");
    const name = String(gl.getParameter(ext ? ext.UNMASKED_RENDERER_WEBGL : gl.RENDERER));
    gl.getExtension("WEBGL_lose_context")?.loseContext();
    return /swiftshader|llvmpipe|software/i.test(name);
  } catch {
    return false;
  }
}
