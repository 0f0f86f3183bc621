//! The trainer screen's drawing, shared by the live trainer and the player: the HUD, the 3D view,
//! the force-depth and pressure plots, the details panel and the cross-section, each from one
//! source (the live store, or the player's state at its time) and at its own pace (the plots ten
//! times a second, the HUD and the section thirty, one of them a frame). It draws only: what to draw is the caller's.

import { expose } from "./hook";
import { el, setAttr } from "./hud/dom";
import { Hud, type HudSource } from "./hud/hud";
import { DetailsPanel } from "./hud/panels";
import { Plots, type PlotSource } from "./hud/plots";
import { SectionView } from "./hud/section";
import type { TissuePath, VisualAids } from "./net/protocol";
import type { Aids, Frame, PathDraw, TrainerDraw } from "./scene/layer";
import { SceneView, type ViewOptions } from "./scene/view";
import type { SpineGeometry } from "./anatomy";
import type { Store } from "./state/store";
import type { TrackPose } from "./state/track";

/** Everything the screen reads. */
export type DrawSource = HudSource & PlotSource & Pick<Store, "health"> & {
  spine: SpineGeometry;
  /** The tissues along the latest track's path, as the gateway cast them (the section draws them). */
  tissuePath?: TissuePath | null;
};

/** What to draw besides the source: the aids, the track, the trainer's things, the paths. */
export interface DrawInput {
  aids: VisualAids;
  scene: Aids;
  pose: TrackPose | null;
  trainer: TrainerDraw | null;
  paths?: PathDraw[];
  /** A blind attempt (`blind.ts`): the HUD hides what it says; the plots, the details and the section are hidden and not drawn. */
  blind?: boolean;
  /** Redraw the plots and the section now, whatever their pace (a seek). */
  force?: boolean;
}

type Part = (name: string, f: () => void) => void;

/** The periodic redraws' periods, ms. */
const HUD_MS = 33;
const PLOTS_MS = 100;
const SECTION_MS = 33;

export class TrainerDrawing {
  private readonly hudPart: Periodic = { name: "hud", period_ms: HUD_MS, last: -Infinity };
  private readonly forcePart: Periodic = { name: "plots", period_ms: PLOTS_MS, last: -Infinity };
  private readonly pressurePart: Periodic = { name: "pressure", period_ms: PLOTS_MS, last: -Infinity };
  private readonly sectionPart: Periodic = { name: "section", period_ms: SECTION_MS, last: -Infinity };

  constructor(
    readonly hud: Hud,
    readonly view: SceneView | null,
    readonly plots: Plots | null,
    readonly section: SectionView,
    readonly details: DetailsPanel,
    private readonly part: Part = (_n, f) => f(),
    /** Takes the view off the test hook (`dispose`). */
    private readonly unexpose: () => void = () => {},
  ) {}

  /** The screen's parts on the page's elements; a browser without WebGL gets the rest, and says so. */
  static create(part?: Part, options: ViewOptions = {}): TrainerDrawing {
    let view: SceneView | null = null;
    let unexpose = () => {};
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
      unexpose = expose("scene", view);
    } catch (e) {
      no3d((e as Error).message);
    }
    let plots: Plots | null = null;
    try {
      plots = new Plots(el("p-force"), el("p-pressure"));
    } catch (e) {
      el("p-force").textContent = `Plots unavailable: ${(e as Error).message}`;
    }
    return new TrainerDrawing(new Hud(), view, plots, new SectionView(el<HTMLCanvasElement>("section")), new DetailsPanel(), part, unexpose);
  }

  /** Disposes what `create` made: the 3D view (its renderer and its worker), the plots, the section's and the details' observers and elements. */
  dispose(): void {
    this.unexpose();
    this.view?.dispose();
    this.plots?.dispose();
    this.section.dispose();
    this.details.dispose();
  }

  /** Draws; returns whether a plot was redrawn this time (their cursors follow them). */
  draw(now: number, src: DrawSource, d: DrawInput): boolean {
    const va = d.aids;
    const s = src.sample;
    const blind = d.blind ?? false;
    this.hud.aids = va;
    this.hud.blind = blind;
    // The screen's one switch for what CSS hides in a blind attempt (style.css: [data-blind]).
    setAttr(el("trainer"), "data-blind", blind ? "true" : null);
    const f: Frame = { sample: s, spans: src.spans, track: d.pose, aids: d.scene, trainer: d.trainer, t: now / 1000, paths: d.paths };
    this.part("3d", () => this.view?.render(f));
    // The force-depth plot is the force readout, against depth: hidden when either aid is off.
    const forcePlot = va.force_readout && va.depth;
    el("p-force").hidden = !forcePlot;
    el("p-force-off").hidden = forcePlot;
    // At most one of the periodic redraws per frame, the most overdue first (all of them for a
    // seek): the HUD's readouts and the cross-section 30 times a second, each plot (the details
    // with the force plot) 10. Two or three in one frame made the slow frames, and so did both
    // plots in one (uPlot redraws its axes and grid each time: about half a slow frame's script,
    // scripts/bench-web's trace); the 3D view draws in its own worker.
    const periodic: Array<[Periodic, () => void]> = [
      [this.hudPart, () => this.hud.update(src, d.pose)],
      [
        this.forcePart,
        () => {
          this.plots?.updateForce(src, va.layers_visible, d.pose);
          this.details.update(src, va);
        },
      ],
      [this.pressurePart, () => this.plots?.updatePressure(src)],
      [this.sectionPart, () => this.section.draw(s, src.spans, d.pose, { spine: src.spine, layers: va.layers_visible, trainer: d.trainer, path: src.tissuePath ?? null })],
    ];
    let due: Periodic | null = null;
    for (const [p] of periodic) if (now - p.last >= p.period_ms && (!due || now - p.last - p.period_ms > now - due.last - due.period_ms)) due = p;
    for (const [p, run] of periodic) {
      if (!d.force && p !== due) continue;
      // Blind, only the HUD is drawn: the rest is hidden. A part skipped counts as drawn, so the
      // HUD still gets its turn; at the summary each is drawn again within its period.
      if (blind && p !== this.hudPart) {
        p.last = now;
        continue;
      }
      p.last = now;
      this.part(p.name, run);
    }
    return d.force || due === this.forcePart || due === this.pressurePart;
  }
}

/** A part of the screen redrawn every `period_ms` at the most, and when it last was. */
interface Periodic {
  readonly name: string;
  readonly period_ms: number;
  last: number;
}
