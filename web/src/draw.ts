//! The trainer screen's drawing, shared by the live trainer and the player: the HUD, the 3D view,
//! the force-depth and pressure plots, the details panel and the cross-section, each from one
//! source (the live store, or the player's state at its time) and at its own pace (the plots ten
//! times a second, the HUD and the section thirty, one of them a frame). It draws only: what to draw is the caller's.

import { el } from "./hud/dom";
import { Hud, type HudSource } from "./hud/hud";
import { DetailsPanel } from "./hud/panels";
import { Plots, type PlotSource } from "./hud/plots";
import { SectionView } from "./hud/section";
import type { VisualAids } from "./net/protocol";
import type { Aids, Frame, PathDraw, TrainerDraw } from "./scene/layer";
import { SceneView, type ViewOptions } from "./scene/view";
import type { SpineGeometry } from "./anatomy";
import type { Store } from "./state/store";
import type { TrackPose } from "./state/track";

/** Everything the screen reads. */
export type DrawSource = HudSource & PlotSource & Pick<Store, "health"> & { spine: SpineGeometry };

/** What to draw besides the source: the aids, the track, the trainer's things, the paths. */
export interface DrawInput {
  aids: VisualAids;
  scene: Aids;
  pose: TrackPose | null;
  trainer: TrainerDraw | null;
  paths?: PathDraw[];
  /** Redraw the plots and the section now, whatever their pace (a seek). */
  force?: boolean;
}

type Part = (name: string, f: () => void) => void;

/** The periodic redraws' periods, ms. */
const HUD_MS = 33;
const PLOTS_MS = 100;
const SECTION_MS = 33;

export class TrainerDrawing {
  private lastPlots = -Infinity;
  private lastSection = -Infinity;
  private lastHud = -Infinity;

  constructor(
    readonly hud: Hud,
    readonly view: SceneView | null,
    readonly plots: Plots | null,
    readonly section: SectionView,
    readonly details: DetailsPanel,
    private readonly part: Part = (_n, f) => f(),
  ) {}

  /** The screen's parts on the page's elements; a browser without WebGL gets the rest, and says so. */
  static create(part?: Part, options: ViewOptions = {}): TrainerDrawing {
    let view: SceneView | null = null;
    const no3d = (why: string) => {
      el("scene").hidden = true;
      const msg = el("no3d");
      msg.hidden = false;
      msg.textContent = `The 3D view is not available in this browser (${why}); the HUD, the plots and the cross-section work without it.`;
    };
    try {
      view = new SceneView(el<HTMLCanvasElement>("scene"), { ...options, onError: (why) => (options.onError?.(why), no3d(why)) });
      el("scene").dataset.drawsIn = view.drawsIn;
      // A handle for the browser tests (which renderer, how many frames drawn).
      (window as unknown as { __tuohyScene: SceneView }).__tuohyScene = view;
    } catch (e) {
      no3d((e as Error).message);
    }
    let plots: Plots | null = null;
    try {
      plots = new Plots(el("p-force"), el("p-pressure"));
    } catch (e) {
      el("p-force").textContent = `Plots unavailable: ${(e as Error).message}`;
    }
    return new TrainerDrawing(new Hud(), view, plots, new SectionView(el<HTMLCanvasElement>("section")), new DetailsPanel(), part);
  }

  /** Draws; returns whether the plots were redrawn this time (their cursors follow them). */
  draw(now: number, src: DrawSource, d: DrawInput): boolean {
    const va = d.aids;
    const s = src.sample;
    this.hud.aids = va;
    const f: Frame = { sample: s, spans: src.spans, track: d.pose, aids: d.scene, trainer: d.trainer, t: now / 1000, paths: d.paths };
    this.part("3d", () => this.view?.render(f));
    // The force-depth plot is the force readout, against depth: hidden when either aid is off.
    const forcePlot = va.force_readout && va.depth;
    el("p-force").hidden = !forcePlot;
    el("p-force-off").hidden = forcePlot;
    // At most one of the periodic redraws per frame, the most overdue first (all of them for a
    // seek): the HUD's readouts and the cross-section 30 times a second, the plots and the details
    // 10. Two or three in one frame made the slow frames; the 3D view draws in its own worker.
    const hudDue = now - this.lastHud - HUD_MS;
    const plotsDue = now - this.lastPlots - PLOTS_MS;
    const sectionDue = now - this.lastSection - SECTION_MS;
    const most = Math.max(hudDue, plotsDue, sectionDue);
    const hudNow = d.force || (hudDue >= 0 && hudDue === most);
    const plotsNow = d.force || (!hudNow && plotsDue >= 0 && plotsDue === most);
    if (hudNow) {
      this.lastHud = now;
      this.part("hud", () => this.hud.update(src));
    }
    if (plotsNow) {
      this.lastPlots = now;
      this.part("plots", () => {
        this.plots?.update(src, va.layers_visible);
        this.details.update(src, va);
      });
    }
    if (d.force || (!hudNow && !plotsNow && sectionDue >= 0)) {
      this.lastSection = now;
      this.part("section", () => this.section.draw(s, src.spans, d.pose, { spine: src.spine, layers: va.layers_visible, trainer: d.trainer }));
    }
    return plotsNow;
  }
}
