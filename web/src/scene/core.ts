//! The 3D renderer: the WebGL renderer, lights and the scene layers (patient, spine, tissue,
//! needle, trail, marks). It only draws what it is given (the frame and the camera's pose), owns its
//! GPU resources and disposes them. It touches no DOM, so it runs in a worker on an
//! OffscreenCanvas as well as on the page (`SceneView` chooses).

import {
  AmbientLight,
  Color,
  DirectionalLight,
  HemisphereLight,
  Mesh,
  MeshBasicMaterial,
  type Object3D,
  PerspectiveCamera,
  Plane,
  RingGeometry,
  Scene,
  WebGLRenderer,
} from "three";
import { backHeightMm, DEFAULT_SPINE, type LayerSpan, type SpineGeometry } from "../anatomy";
import type { PatientView } from "../net/protocol";
import type { Frame, SceneLayer } from "./layer";
import { MarksLayer } from "./marks";
import type { SceneCommand } from "./messages";
import { NeedleLayer } from "./needle";
import { PathLayer } from "./path";
import { PatientLayer, type BackBuilt } from "./patient";
import { patientFrame, postureEuler, presetPose, type CameraPreset, type Posture } from "./pose";
import { SpineLayer, type SpineBuilt } from "./spine";
import { TissueLayer } from "./tissue";
import { TrailLayer } from "./trail";

/** What a draw showed (`SceneCore.shown`). */
export interface SceneShown {
  /** The named objects drawn, parents first. */
  objects: string[];
  skinSeeThrough: boolean;
  /** Whether the section's cut clipped the patient open. */
  cut: boolean;
}

/** The camera as the page's orbit left it: enough to draw from it. */
export interface CameraPose {
  position: [number, number, number];
  quaternion: [number, number, number, number];
  fov: number;
  near: number;
  far: number;
}

export class SceneCore {
  private readonly renderer: WebGLRenderer;
  private readonly scene = new Scene();
  private readonly camera = new PerspectiveCamera(35, 1, 2, 6000);
  private readonly posture;
  private readonly frame;
  private readonly layers: SceneLayer[];
  private readonly trail: TrailLayer;
  private readonly spine: SpineLayer;
  private readonly patient: PatientLayer;
  private readonly clip: Plane[] = [];
  private readonly site: Mesh<RingGeometry, MeshBasicMaterial>;
  private postureName: Posture = "sitting";
  private width = 0;
  private height = 0;

  constructor(canvas: HTMLCanvasElement | OffscreenCanvas, software: boolean, pixelRatio: number) {
    this.renderer = new WebGLRenderer({ canvas, antialias: !software, powerPreference: "high-performance" });
    this.renderer.setPixelRatio(pixelRatio);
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

    ({ posture: this.posture, frame: this.frame } = patientFrame(this.postureName));
    this.scene.add(this.posture);

    this.trail = new TrailLayer();
    this.spine = new SpineLayer(this.clip);
    this.patient = new PatientLayer(this.clip, software);
    this.layers = [
      this.patient,
      this.spine,
      new TissueLayer(this.clip),
      new NeedleLayer(),
      this.trail,
      new MarksLayer(),
      new PathLayer("own", 0xffa657),
      new PathLayer("ghost", 0xa5d6ff),
    ];
    // Each layer's name, for what the browser tests read of the scene (`shown`).
    const names = ["patient", "spine", "tissue layers", "needle", "tip trail", "marks", "own path", "ghost path"];
    this.layers.forEach((l, i) => (l.object.name = names[i]!));
    for (const l of this.layers) this.frame.add(l.object);

    this.site = new Mesh(new RingGeometry(3.5, 5, 32), new MeshBasicMaterial({ color: 0x58a6ff, transparent: true, opacity: 0.8, depthTest: false }));
    this.site.position.set(0, 0, 0.3);
    this.site.renderOrder = 60;
    this.site.name = "site marker";
    this.frame.add(this.site);
  }

  /**
   * What the last draw showed, for the browser tests: the named objects drawn (each with every
   * parent visible), whether the skin was see-through and whether the section's cut was on.
   */
  shown(): SceneShown {
    const objects: string[] = [];
    const walk = (o: Object3D) => {
      if (!o.visible) return;
      if (o.name) objects.push(o.name);
      for (const c of o.children) walk(c);
    };
    walk(this.frame);
    return { objects, skinSeeThrough: this.patient.seeThrough, cut: this.clip.length > 0 };
  }

  setPosture(p: Posture): void {
    this.postureName = p;
    this.posture.rotation.set(...postureEuler(p));
    this.posture.updateMatrixWorld(true);
  }

  /** The preset's clipping: the section cuts the patient's right half away. */
  setPreset(p: CameraPreset): void {
    const { cut } = presetPose(this.postureName, p);
    this.clip.length = 0;
    if (cut) this.clip.push(cut);
  }

  rebuild(patient: PatientView | null, spans: readonly LayerSpan[], spine: SpineGeometry = DEFAULT_SPINE): void {
    for (const l of this.layers) l.rebuild?.(patient, spans, spine);
    this.site.position.set(0, spine.target_y_mm, backHeightMm(spine.back, 0, spine.target_y_mm) + 0.3);
    this.trail.clear();
  }

  /** What the spine was last built of (the browser tests read it through the view). */
  get spineBuilt(): SpineBuilt {
    return this.spine.built;
  }

  /** What the back's surface was last built with (likewise). */
  get backBuilt(): BackBuilt {
    return this.patient.built;
  }

  /**
   * Compiles the scene's shaders ahead of the first draw (without blocking, where it can), with
   * the layers as `frame` sets them (its aids: the see-through skin is a shader of its own).
   */
  precompile(frame?: Frame): Promise<void> {
    if (frame) for (const l of this.layers) l.update(frame);
    return this.renderer.compileAsync(this.scene, this.camera).then(
      () => undefined,
      () => undefined,
    );
  }

  /** Applies a set-up message (the page's renderer and the worker's take the same ones). */
  apply(m: SceneCommand): void {
    if (m.kind === "posture") this.setPosture(m.posture);
    else if (m.kind === "preset") this.setPreset(m.preset);
    else this.rebuild(m.patient, m.spans, m.spine);
  }

  /** Whether a layer animates by itself (the view then redraws now and then). */
  animating(): boolean {
    return this.layers.some((l) => l.animating?.() ?? false);
  }

  /** Draws `f` from `camera` at `width` x `height` CSS pixels. */
  draw(f: Frame, camera: CameraPose, width: number, height: number): void {
    if (this.width !== width || this.height !== height) {
      this.renderer.setSize(width, height, false);
      this.width = width;
      this.height = height;
    }
    const c = this.camera;
    c.position.set(...camera.position);
    c.quaternion.set(...camera.quaternion);
    if (c.fov !== camera.fov || c.near !== camera.near || c.far !== camera.far || c.aspect !== width / height) {
      c.fov = camera.fov;
      c.near = camera.near;
      c.far = camera.far;
      c.aspect = width / height;
      c.updateProjectionMatrix();
    }
    for (const l of this.layers) l.update(f);
    this.site.visible = f.aids.labels && !f.track;
    this.renderer.render(this.scene, c);
  }

  dispose(): void {
    for (const l of this.layers) l.dispose();
    this.site.geometry.dispose();
    this.site.material.dispose();
    this.renderer.dispose();
  }
}
