//! The 3D view: renderer, camera and orbit, lights, camera presets, and the scene layers
//! (patient, spine, tissue, needle, trail). It only draws: it never steps anything, and it reads
//! the frame it is given. It owns its GPU resources and disposes them.

import {
  AmbientLight,
  Color,
  DirectionalLight,
  Group,
  HemisphereLight,
  Mesh,
  MeshBasicMaterial,
  PerspectiveCamera,
  Plane,
  RingGeometry,
  Scene,
  Vector2,
  Vector3,
  WebGLRenderer,
} from "three";
import { OrbitControls } from "three/examples/jsm/controls/OrbitControls.js";
import { DEFAULT_SPINE, type LayerSpan, type SpineGeometry } from "../anatomy";
import type { PatientView } from "../net/protocol";
import type { Frame, SceneLayer } from "./layer";
import { NeedleLayer } from "./needle";
import { PatientLayer } from "./patient";
import { SpineLayer } from "./spine";
import { TissueLayer } from "./tissue";
import { TrailLayer } from "./trail";
import { MarksLayer } from "./marks";
import { PathLayer } from "./path";
import { ObservedSize } from "../hud/size";

export type CameraPreset = "trainee" | "lateral" | "section";
export type Posture = "sitting" | "lateral";

export class SceneView {
  private readonly renderer: WebGLRenderer;
  private readonly scene = new Scene();
  readonly camera = new PerspectiveCamera(35, 1, 2, 6000);
  private readonly controls: OrbitControls;
  /** Patient frame to world: x mirrored (the patient frame is left-handed), then the posture. */
  private readonly posture = new Group();
  private readonly patientFrame = new Group();
  private readonly layers: SceneLayer[];
  private readonly trail: TrailLayer;
  private readonly cut = new Plane(new Vector3(-1, 0, 0), 0);
  private readonly clip: Plane[] = [];
  private readonly site: Mesh<RingGeometry, MeshBasicMaterial>;
  private dirty = true;
  private lastKey = "";
  private lastDraw = -Infinity;
  private readonly size = new Vector2();
  private readonly client: ObservedSize;
  preset: CameraPreset = "trainee";

  /** Whether WebGL runs on a software rasteriser (no GPU): the view then draws fewer pixels. */
  readonly software: boolean;

  constructor(canvas: HTMLCanvasElement) {
    this.software = softwareGl();
    this.client = new ObservedSize(canvas, () => (this.dirty = true));
    this.renderer = new WebGLRenderer({ canvas, antialias: !this.software, powerPreference: "high-performance" });
    this.renderer.setPixelRatio(this.software ? 0.5 : Math.min(2, window.devicePixelRatio || 1));
    this.renderer.localClippingEnabled = true;
    this.scene.background = new Color(0x11161c);
    this.scene.add(new HemisphereLight(0xdfe9f5, 0x2a2218, 1.1));
    this.scene.add(new AmbientLight(0xffffff, 0.25));
    const key = new DirectionalLight(0xffffff, 1.6);
    key.position.set(300, 500, 600);
    this.scene.add(key);
    const rim = new DirectionalLight(0x9ec5ff, 0.6);
    rim.position.set(-400, 100, -300);
    this.scene.add(rim);

    this.patientFrame.scale.set(-1, 1, 1);
    this.posture.add(this.patientFrame);
    this.scene.add(this.posture);

    this.trail = new TrailLayer();
    this.layers = [
      new PatientLayer(this.clip, this.software),
      new SpineLayer(this.clip),
      new TissueLayer(this.clip),
      new NeedleLayer(),
      this.trail,
      new MarksLayer(),
      new PathLayer("own", 0xffa657),
      new PathLayer("ghost", 0xa5d6ff),
    ];
    for (const l of this.layers) this.patientFrame.add(l.object);

    this.site = new Mesh(new RingGeometry(3.5, 5, 32), new MeshBasicMaterial({ color: 0x58a6ff, transparent: true, opacity: 0.8, depthTest: false }));
    this.site.position.set(0, 0, 0.3);
    this.site.renderOrder = 60;
    this.patientFrame.add(this.site);

    this.controls = new OrbitControls(this.camera, canvas);
    this.controls.enableDamping = false;
    this.controls.addEventListener("change", () => (this.dirty = true));
    this.setPreset("trainee");
  }

  setPosture(p: Posture): void {
    if (p === "sitting") this.posture.rotation.set(-0.3, 0, 0);
    else this.posture.rotation.set(0, 0, Math.PI / 2);
    this.posture.updateMatrixWorld(true);
    this.setPreset(this.preset);
  }

  /** A point of the patient frame in the world. */
  private world(x: number, y: number, z: number): Vector3 {
    return this.patientFrame.localToWorld(new Vector3(x, y, z));
  }

  setPreset(p: CameraPreset): void {
    this.preset = p;
    this.posture.updateMatrixWorld(true);
    const target = this.world(0, 8, -30);
    let eye: Vector3;
    this.clip.length = 0;
    if (p === "trainee") {
      eye = this.world(-80, 120, 310);
    } else if (p === "lateral") {
      eye = this.world(-620, 20, -30);
    } else {
      // The sagittal cut: the patient's right half clipped away, seen from that side.
      eye = this.world(-560, 10, -35);
      const n = this.world(-1, 0, 0).sub(this.world(0, 0, 0)).normalize();
      this.cut.setFromNormalAndCoplanarPoint(n.negate(), this.world(0.5, 0, 0));
      this.clip.push(this.cut);
    }
    this.camera.position.copy(eye);
    this.controls.target.copy(target);
    this.camera.up.set(0, 1, 0);
    this.controls.update();
    this.dirty = true;
  }

  rebuild(patient: PatientView | null, spans: readonly LayerSpan[], spine: SpineGeometry = DEFAULT_SPINE): void {
    for (const l of this.layers) l.rebuild?.(patient, spans, spine);
    this.site.position.set(0, spine.target_y_mm, 0.3);
    this.trail.clear();
    this.dirty = true;
  }

  resize(): void {
    const w = this.client.width;
    const h = this.client.height;
    if (!w || !h) return;
    const size = this.renderer.getSize(this.size);
    if (size.x === w && size.y === h) return;
    this.renderer.setSize(w, h, false);
    this.camera.aspect = w / h;
    this.camera.updateProjectionMatrix();
    this.dirty = true;
  }

  /**
   * Draws the frame, on demand: only when what is drawn changed (the sample's pose and state, the
   * track, the aids, the trainer's marks), the camera or the scene changed, or a layer animates
   * (the plunger settling, the glow of the layer at the tip, at most every ANIMATE_MS). A sample
   * that moves nothing costs no WebGL call: on a software rasteriser that call is most of a frame.
   */
  render(f: Frame): void {
    this.resize();
    const key = frameKey(f);
    const now = f.t * 1000;
    const animating = this.layers.some((l) => l.animating?.() ?? false) && now - this.lastDraw >= ANIMATE_MS;
    if (!this.dirty && key === this.lastKey && !animating) return;
    this.lastKey = key;
    this.lastDraw = now;
    for (const l of this.layers) l.update(f);
    this.site.visible = f.aids.labels && !f.track;
    this.dirty = false;
    this.renderer.render(this.scene, this.camera);
  }

  /** Compiles the scene's shaders ahead of the first render (without blocking, where it can). */
  precompile(): Promise<void> {
    return this.renderer.compileAsync(this.scene, this.camera).then(
      () => undefined,
      () => undefined,
    );
  }

  invalidate(): void {
    this.dirty = true;
  }

  dispose(): void {
    for (const l of this.layers) l.dispose();
    this.site.geometry.dispose();
    this.site.material.dispose();
    this.controls.dispose();
    this.client.dispose();
    this.renderer.dispose();
  }
}

/** How often a layer's animation alone redraws the view, ms. */
const ANIMATE_MS = 66;

/** What the layers draw from a frame, as a string: equal keys draw the same picture. */
export function frameKey(f: Frame): string {
  const s = f.sample;
  const a = f.aids;
  let k = `${+a.seeThrough}${+a.layers}${+a.trail}${+a.labels}`;
  if (s) {
    k += `|${s.tip_mm[0]},${s.tip_mm[1]},${s.tip_mm[2]}|${s.direction[0]},${s.direction[1]},${s.direction[2]}`;
    k += `|${s.tool}|${+s.syringe_fitted}${+s.plunger_pressed}${+s.in_tissue}|${s.pressure_kpa}|${s.layer}|${s.stage}|${s.depth_mm}|${s.front_mm}`;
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
