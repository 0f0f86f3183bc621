//! The 2D cross-section (the anaesthetists' request): the needle's plane (the track's axis and the
//! head-to-feet axis; the midline's sagittal plane before a track), the head to the right, with
//! the layers along the track, the bone, the skin (dimpled while pressed) and the needle with its
//! 1 cm marks. The layers are the tissues along the track's path as the gateway cast them
//! (`tissue_path`: its runs, drawn from its entry along its axis), or before that message, and in
//! a recording made before it, the patient's midline stack along the track. The bone is the
//! model's pieces cut by that plane (`bones.ts`) when the session has them, the procedural
//! spinous processes and laminae otherwise. Canvas 2D; reads the frame only.

import { DEFAULT_SPINE, layerStyle, markedVertebrae, SHAFT_MM, spineDepths, type LayerSpan, type SpineGeometry } from "../anatomy";
import { needlePlane, pieceSection, toPlane, type SectionPlane, type Vec3 } from "../bones";
import type { LiveSample, TissuePath } from "../net/protocol";
import { dimpleMm } from "../scene/dimple";
import type { TrackPose } from "../state/track";
import type { TrainerDraw } from "../scene/layer";
import { PathSpans, pathSpans, trackPath } from "./path";
import { ObservedSize } from "./size";

/** What the cross-section shows besides the needle: the aids and the trainer's things. */
export interface SectionExtras {
  spine: SpineGeometry;
  /** The tissue layers drawn (the `layers_visible` aid). */
  layers: boolean;
  trainer: TrainerDraw | null;
  /** The tissues along the latest track's path, from the gateway (null: none yet, or a recording from before). */
  path?: TissuePath | null;
}

/** The layers the section draws along the track, and the line they lie along. */
export interface SectionLayers {
  spans: readonly LayerSpan[];
  entry: Vec3;
  dir: Vec3;
  /** Whether they are the gateway's cast of this track's path (else the midline stack). */
  fromPath: boolean;
}

/**
 * What the section draws along the track: the gateway's path when it was cast for this track
 * (`trackPath`: its entry within `PATH_ENTRY_MATCH_MM` of the track's), from its entry along its axis; else the
 * stack's spans along the track (the midline's plane before a track). `spansOf` turns a path into
 * spans (a cache may stand in for `pathSpans`).
 */
export function sectionLayers(path: TissuePath | null, track: TrackPose | null, stack: readonly LayerSpan[], spansOf: (p: TissuePath) => readonly LayerSpan[] = pathSpans): SectionLayers {
  const own = trackPath(path, track);
  if (own) return { spans: spansOf(own), entry: own.entry_mm, dir: own.axis, fromPath: true };
  return { spans: stack, entry: track?.entry ?? [0, 0, 0], dir: track?.dir ?? [0, 0, -1], fromPath: false };
}

const hex = (c: number) => `#${c.toString(16).padStart(6, "0")}`;

export class SectionView {
  private readonly g: CanvasRenderingContext2D | null;
  private readonly client: ObservedSize;
  private w = 0;
  private h = 0;
  /** Pixels per mm and the pixel of (y = 0, z = 0). */
  private k = 1;
  private ox = 0;
  private oy = 0;
  /** The still part, drawn offscreen, and what it was drawn for. */
  private bg: HTMLCanvasElement | null = null;
  private bgKey = "";
  private bgSpans: readonly LayerSpan[] | null = null;
  private bgSpine: SpineGeometry | null = null;
  /** What the last drawing showed. */
  private lastKey = "";
  /** The last path's spans, kept while the path stays. */
  private readonly pathSpans = new PathSpans();

  constructor(readonly canvas: HTMLCanvasElement) {
    this.g = canvas.getContext("2d");
    this.client = new ObservedSize(canvas, () => (this.lastKey = ""));
  }

  /** Stops watching the canvas's size. */
  dispose(): void {
    this.client.dispose();
  }

  private fit(spans: readonly LayerSpan[]): void {
    const dpr = Math.min(2, window.devicePixelRatio || 1);
    const cw = Math.round(this.client.width * dpr);
    const ch = Math.round(this.client.height * dpr);
    if (cw !== this.canvas.width || ch !== this.canvas.height) {
      this.canvas.width = cw;
      this.canvas.height = ch;
    }
    this.w = cw;
    this.h = ch;
    // Down to the dura's far side: what the needle should never pass.
    const dura = spans.find((s) => s.name === "dura_mater");
    const last = spans[spans.length - 1];
    const deepest = dura ? dura.bottom_mm + 4 : Math.max(60, (last ? last.top_mm : 60) + 10);
    this.k = Math.min(ch / (deepest + 12), cw / 70);
    this.ox = cw * 0.4;
    this.oy = 10 * this.k;
  }

  /** Patient (y, z) to canvas pixels. */
  private px(y: number, z: number): [number, number] {
    return [this.ox + y * this.k, this.oy - z * this.k];
  }

  /** The section's plane now, and a patient point in it to canvas pixels. */
  private plane: SectionPlane = needlePlane([0, 0, 0], [0, 0, -1]);
  private at(p: Vec3): [number, number] {
    return this.px(...toPlane(this.plane, p));
  }

  /** The pieces' sections by the plane (its coordinates, mm), kept while the plane and the spine stay. */
  private cuts: Array<{ piece: SpineGeometry["bones"][number]; pts: Array<[number, number]> }> = [];
  private cutsFor: { plane: string; spine: SpineGeometry | null } = { plane: "", spine: null };

  /** The bone pieces' sections by the plane, outlined as one (each stroked, then all filled). */
  private bones(g: CanvasRenderingContext2D, spine: SpineGeometry, dpr: number): void {
    const key = `${this.plane.origin.join(",")}|${this.plane.v.join(",")}`;
    if (key !== this.cutsFor.plane || spine !== this.cutsFor.spine) {
      this.cuts = spine.bones.map((piece) => ({ piece, pts: pieceSection(piece.shape, this.plane) })).filter((c) => c.pts.length >= 3);
      this.cutsFor = { plane: key, spine };
    }
    const cuts = this.cuts.map((c) => ({ piece: c.piece, pts: c.pts.map(([u, v]) => this.px(u, v)) }));
    const path = (pts: Array<[number, number]>) => {
      g.beginPath();
      pts.forEach(([x, y], i) => (i ? g.lineTo(x, y) : g.moveTo(x, y)));
      g.closePath();
    };
    g.strokeStyle = "#8b8577";
    g.lineJoin = "round";
    g.lineWidth = 5 * dpr; // twice the outline: the fills cover the inner half, and the joins between pieces
    for (const c of cuts) {
      path(c.pts);
      g.stroke();
    }
    g.fillStyle = "rgb(218, 212, 195)";
    for (const c of cuts) {
      path(c.pts);
      g.fill();
    }
    // Each spinous process cut by the plane named above its tip.
    const marked = markedVertebrae(spine);
    g.font = `bold ${Math.round(11 * dpr)}px system-ui, sans-serif`;
    g.textAlign = "center";
    g.textBaseline = "bottom";
    for (const c of cuts) {
      if (typeof c.piece.bone !== "object") continue;
      const top = c.pts.reduce((a, b) => (b[1] < a[1] ? b : a));
      g.fillStyle = marked.has(c.piece.vertebra) ? "#9cc7ff" : "#c9c3b3";
      g.fillText(c.piece.vertebra, top[0], top[1] - 3 * dpr);
    }
  }

  /**
   * The still part of the section: the background, the layer bands (`spans` along the line from
   * `entry` along `dir`), the spine, then the bands' names over it. The procedural spine's depths
   * are the `stack`'s.
   */
  private background(g: CanvasRenderingContext2D, spans: readonly LayerSpan[], stack: readonly LayerSpan[], entry: Vec3, dir: Vec3, front: number, extras: SectionExtras): void {
    g.clearRect(0, 0, this.w, this.h);
    g.fillStyle = "#0d1117";
    g.fillRect(0, 0, this.w, this.h);
    // The track's entry and axis in the plane (for a needle in the midline, its y and z).
    const [ey, ez] = toPlane(this.plane, entry);
    const dy = dir[1] * this.plane.u[1];
    const dz = dir[0] * this.plane.v[0] + dir[2] * this.plane.v[2];
    const n = Math.hypot(dy, dz) || 1;
    const ay = dy / n;
    const az = dz / n;
    const py = -az; // perpendicular to the axis in the plane
    const pz = ay;
    const half = 80;
    /** The bands' names, written once the spine is drawn (a bone's cut would hide them). */
    const labels: Array<[string, number, number]> = [];
    // The layers as bands across the track (an aid: off, the section shows bone, skin and needle).
    for (const s of extras.layers ? spans : []) {
      const top = s.top_mm;
      const bot = s.name === "bone" ? s.top_mm + 30 : s.bottom_mm;
      const c = (d: number, side: number): [number, number] =>
        this.px(ey + ay * d + py * half * side, ez + az * d + pz * half * side);
      g.beginPath();
      g.moveTo(...c(top, -1));
      g.lineTo(...c(top, 1));
      g.lineTo(...c(bot, 1));
      g.lineTo(...c(bot, -1));
      g.closePath();
      g.globalAlpha = front >= s.bottom_mm ? 0.35 : 0.85;
      g.fillStyle = hex(s.color);
      g.fill();
      g.globalAlpha = 1;
      if (s.thickness_mm * this.k > 11 || s.name === "epidural_space" || s.name === "ligamentum_flavum") {
        const [lx, ly] = c(top + Math.min(s.thickness_mm, 30) / 2, 1);
        labels.push([s.label, Math.min(lx, this.w - 4), ly]);
      }
    }
    const dpr = Math.min(2, window.devicePixelRatio || 1);
    if (extras.spine.bones.length) this.bones(g, extras.spine, dpr);
    else this.proceduralSpine(g, stack, extras);
    g.fillStyle = "#0d1117";
    g.font = `${Math.round(10 * dpr)}px system-ui, sans-serif`;
    g.textAlign = "right";
    g.textBaseline = "middle";
    for (const [text, x, y] of labels) g.fillText(text, x, y);
  }

  /** The spinous processes and laminae as spine.ts builds them, at the stack's depths (a recording from before the model's spine). */
  private proceduralSpine(g: CanvasRenderingContext2D, stack: readonly LayerSpan[], extras: SectionExtras): void {
    const layersD = spineDepths(stack);
    const SPINOUS_SLOPE = extras.spine.slope;
    g.fillStyle = "rgba(230, 223, 204, 0.85)";
    g.strokeStyle = "#8b8577";
    // The outline as wide as the needle's line, which it used to inherit from the last frame.
    g.lineWidth = 2.5 * Math.min(2, window.devicePixelRatio || 1);
    for (const pr of extras.spine.processes) {
      const v = pr.vertebra;
      const y0 = pr.y_mm;
      const SPINOUS_HEIGHT_MM = pr.height_mm;
      const d = { ...layersD, processTip: pr.tip_depth_mm ?? layersD.processTip, laminaTop: pr.base_depth_mm ?? layersD.laminaTop };
      const poly = (z0: number, z1: number, hh: number) => {
        const pts: Array<[number, number]> = [
          [y0 + SPINOUS_SLOPE * z0 - hh / 2, -z0],
          [y0 + SPINOUS_SLOPE * z0 + hh / 2, -z0],
          [y0 + SPINOUS_SLOPE * z1 + hh / 2, -z1],
          [y0 + SPINOUS_SLOPE * z1 - hh / 2, -z1],
        ];
        g.beginPath();
        pts.forEach(([y, z], i) => (i ? g.lineTo(...this.px(y, z)) : g.moveTo(...this.px(y, z))));
        g.closePath();
        g.fill();
        g.stroke();
      };
      poly(d.processTip, d.laminaTop, SPINOUS_HEIGHT_MM);
      poly(d.laminaTop, d.canalTop + 2, SPINOUS_HEIGHT_MM + 2);
      const [tx, ty] = this.px(y0 + SPINOUS_SLOPE * d.processTip, -d.processTip + 2);
      g.fillStyle = pr.marked ? "#9cc7ff" : "#c9c3b3";
      g.font = `bold ${Math.round(11 * Math.min(2, window.devicePixelRatio || 1))}px system-ui, sans-serif`;
      g.textAlign = "center";
      g.textBaseline = "bottom";
      g.fillText(v, tx, ty);
      g.fillStyle = "rgba(230, 223, 204, 0.85)";
    }
  }

  /**
   * Draws the section. The still part (the layer bands and their names, the spine) changes only
   * with the track, the punctured layers, the stack, the aids or the size: it is drawn into an
   * offscreen canvas when one of them changes and copied otherwise; the skin, the needle, the
   * catheter and the mark are drawn over it. Nothing changed, nothing is drawn.
   */
  draw(sample: LiveSample | null, stack: readonly LayerSpan[], track: TrackPose | null, extras: SectionExtras = { spine: DEFAULT_SPINE, layers: true, trainer: null }): void {
    const g = this.g;
    if (!g) return;
    // Scaled to the stack (the path's canal lies about as deep): the zoom stays when a path comes.
    this.fit(stack);
    if (!this.w || !this.h) return; // hidden: nothing to draw (and a 0-wide canvas cannot be copied)
    const along = sectionLayers(extras.path ?? null, track, stack, this.pathSpans.of);
    const { entry, dir, spans } = along;
    if (this.canvas.dataset.layersFrom !== (along.fromPath ? "path" : "stack")) {
      // For the browser tests: what the layers were drawn from, and which tissues.
      this.canvas.dataset.layersFrom = along.fromPath ? "path" : "stack";
    }
    const tissues = spans.map((s) => s.name).join(" ");
    if (this.canvas.dataset.tissues !== tissues) this.canvas.dataset.tissues = tissues;
    this.plane = needlePlane(entry, dir);
    const front = sample && track ? sample.front_mm : 0;
    let punctured = 0;
    for (const s of spans) if (front >= s.bottom_mm) punctured++;
    const bgKey = `${this.w}x${this.h}|${entry.join(",")}|${dir.join(",")}|${punctured}|${+extras.layers}|${+along.fromPath}|${window.devicePixelRatio}`;
    if (!this.bg || bgKey !== this.bgKey || spans !== this.bgSpans || extras.spine !== this.bgSpine) {
      this.bg ??= document.createElement("canvas");
      if (this.bg.width !== this.w || this.bg.height !== this.h) {
        this.bg.width = this.w;
        this.bg.height = this.h;
      }
      const bg = this.bg.getContext("2d");
      if (!bg) return;
      this.background(bg, spans, stack, entry, dir, front, extras);
      if (along.fromPath && extras.layers) {
        // Say what the bands are: the tissues this needle's line crosses, not the midline's.
        bg.fillStyle = "#8b949e";
        bg.font = `${Math.round(10 * Math.min(2, window.devicePixelRatio || 1))}px system-ui, sans-serif`;
        bg.textAlign = "left";
        bg.textBaseline = "top";
        bg.fillText("tissues along the needle's path", 6, 4);
      }
      // Which way the head is: still, so drawn once with the rest (under the needle, not over it).
      bg.fillStyle = "#8b949e";
      bg.font = `${Math.round(10 * Math.min(2, window.devicePixelRatio || 1))}px system-ui, sans-serif`;
      bg.textAlign = "right";
      bg.textBaseline = "top";
      bg.fillText("head →", this.w - 6, 4);
      this.bgKey = bgKey;
      this.bgSpans = spans;
      this.bgSpine = extras.spine;
      this.lastKey = "";
    }
    const t = extras.trainer;
    const key = sample
      ? `${sample.tip_mm.join(",")}|${sample.direction.join(",")}|${+sample.in_tissue}|${sample.layer}|${sample.stage}|${sample.depth_mm}`
      : "-";
    const fullKey = `${key}|${t ? `${+t.needleRemoved}${+t.blood}|${t.mark_mm?.join(",")}|${t.catheter ? [...t.catheter.from, ...t.catheter.to].join(",") : ""}` : ""}`;
    if (fullKey === this.lastKey) return;
    this.lastKey = fullKey;
    // The still part is opaque and covers the canvas: copied over the last drawing, it replaces
    // it (a clear first was a second pass over every pixel, on a software canvas each time).
    g.drawImage(this.bg, 0, 0);
    // The skin line, dimpled while the skin is pressed and not yet punctured (eqs. 22-23).
    const press = sample && sample.in_tissue && sample.layer === "skin" && sample.stage === "pre" ? sample.depth_mm : 0;
    const skin = layerStyle("skin");
    g.strokeStyle = hex(skin.color);
    g.lineWidth = 2 * Math.min(2, window.devicePixelRatio || 1);
    g.beginPath();
    // Unpressed, the skin is straight: its two ends (241 points every frame were most of the
    // section's script time in scripts/bench-web's trace).
    const step = press > 0 ? 0.5 : 120;
    for (let y = -60; y <= 60; y += step) {
      const dz0 = dimpleMm(press, Math.abs(y - entry[1]), skin.stiffness, 4);
      const [x1, y1] = this.px(y, -dz0);
      if (y === -60) g.moveTo(x1, y1);
      else g.lineTo(x1, y1);
    }
    g.stroke();
    // The needle (gone once the trainer says it was removed over the catheter).
    if (sample && !extras.trainer?.needleRemoved) {
      const tip = sample.tip_mm;
      const d = sample.direction;
      const along = (m: number): Vec3 => [tip[0] - d[0] * m, tip[1] - d[1] * m, tip[2] - d[2] * m];
      const [x0, y0] = this.at(tip);
      const [x1, y1] = this.at(along(SHAFT_MM));
      g.strokeStyle = "#d0d7de";
      g.lineWidth = 2.5 * Math.min(2, window.devicePixelRatio || 1);
      g.beginPath();
      g.moveTo(x0, y0);
      g.lineTo(x1, y1);
      g.stroke();
      g.fillStyle = "#161b22";
      for (let m = 10; m < SHAFT_MM; m += 10) {
        const [mx, my] = this.at(along(m));
        g.beginPath();
        g.arc(mx, my, 2 * Math.min(2, window.devicePixelRatio || 1), 0, Math.PI * 2);
        g.fill();
      }
      g.fillStyle = sample.layer === "epidural_space" ? "#3fb950" : "#ff7b72";
      g.beginPath();
      g.arc(x0, y0, 3.5 * Math.min(2, window.devicePixelRatio || 1), 0, Math.PI * 2);
      g.fill();
    }
    // The catheter, where the server's length puts it along the track.
    const cath = extras.trainer?.catheter;
    if (cath) {
      g.strokeStyle = extras.trainer?.blood ? "#f85149" : "#f0f6fc";
      g.lineWidth = 1.5 * Math.min(2, window.devicePixelRatio || 1);
      g.beginPath();
      g.moveTo(...this.at(cath.from));
      g.lineTo(...this.at(cath.to));
      g.stroke();
    }
    // The mark on the skin.
    const mark = extras.trainer?.mark_mm;
    if (mark) {
      const [mx, my] = this.px(mark[1], 0);
      const r = 5 * Math.min(2, window.devicePixelRatio || 1);
      g.strokeStyle = "#d2a8ff";
      g.lineWidth = 2 * Math.min(2, window.devicePixelRatio || 1);
      g.beginPath();
      g.moveTo(mx - r, my - r);
      g.lineTo(mx + r, my + r);
      g.moveTo(mx + r, my - r);
      g.lineTo(mx - r, my + r);
      g.stroke();
    }
  }
}
