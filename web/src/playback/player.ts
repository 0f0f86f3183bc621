//! The player (`/review/sessions/{id}?t=SECONDS&ghost=ID`): a recorded session on the trainer's
//! own screen (the 3D view, the HUD, the plots, the cross-section, drawn by `draw.ts`), with a
//! timeline of its events, play and pause at 0.25x to 4x, steps by a sample or a frame, seeks by
//! a drag or a mark, the needle's whole path, a ghost (a second recording, aligned at its start),
//! and a link to the moment shown. `window.__tuohy.player` (`hook.ts`) serves the tests and the benchmark. `PlayerApp` owns
//! it: the review route builds and starts it; `dispose` takes down its listeners, timers, frames
//! and drawing (a recording still loading goes on loading: the loader has no cancel).

import { TrainerDrawing } from "../draw";
import { expose } from "../hook";
import { el, h, setAttr, setText } from "../hud/dom";
import { fetchReferences, type SessionDetail } from "../net/api";
import type { SessionView, VisualAids } from "../net/protocol";
import type { Aids, Frame, PathDraw } from "../scene/layer";
import type { Screens } from "../screens";
import { modeLabel } from "../trainer";
import { reviewPanel } from "./comments";
import { ratingPanel } from "./rating";
import { openRecording, type Loaded } from "./loader";
import type { Mark, SampleRef } from "./recording";
import { PlaybackState, pressureChecks, timelineMarks } from "./state";

/** One frame step, s (the section's refresh; a screen shows about two samples' worth per ms). */
export const FRAME_S = 1 / 30;
export const SPEEDS = [0.25, 0.5, 1, 2, 4] as const;
/** How often a frame that shows the same time redraws while the recording loads, ms. */
const LOADING_REDRAW_MS = 1000;

/** Every aid on: a review shows everything, whatever the trainee had on. */
const ALL_AIDS: VisualAids = { depth: true, layers_visible: true, angles: true, force_readout: true };
/** The 3D view's aids in a review: the skin see-through, the layers and the labels shown. */
const SCENE_AIDS: Aids = { seeThrough: true, layers: true, labels: true, trail: false };

export interface PlayerHooks {
  ready: Promise<number>;
  seek(t_s: number): Promise<number>;
  duration: number;
  readonly t: number;
  readonly loaded: number;
  play(speed?: number): void;
  pause(): void;
  /** The last seek's parts, ms. */
  lastSeek: { load_ms: number; draw_ms: number };
  /** The first frame's parts, ms. */
  firstParts: Record<string, number>;
}

/** The session's view as the player needs it, from the stored detail (or the recording's set-up);
 * none for a stored session without its patient or options (an imported one). */
function sessionView(d: SessionDetail | null, setup: { session: SessionView } | null): SessionView | null {
  if (setup) return setup.session;
  if (!d) return null;
  const s = d.session;
  if (!s.patient || !s.options) return null;
  return { id: s.id, trainee: s.trainee, mode: s.mode, options: s.options, patient: s.patient, started: { sec: 0, nsec: 0 }, outcome: "ended" };
}

/** What the route started fetching before the player's code loaded. */
export interface Preload {
  loaded: Promise<Loaded>;
  detail: Promise<SessionDetail>;
  /** The loader calls `progress` for each chunk that arrives later. */
  hooks: { progress: () => void };
}

export class PlayerApp {
  /** Every listener the player added goes with it (`dispose`). */
  private readonly listeners = new AbortController();
  /** The timers and frames asked for and not yet run. */
  private readonly timers = new Set<ReturnType<typeof setTimeout>>();
  private readonly frames = new Set<number>();
  private drawing: TrainerDrawing | null = null;
  /** Takes the controls off the test hook. */
  private unexpose = () => {};
  private disposed = false;

  constructor(
    private readonly id: number,
    private readonly pre: Preload,
    private readonly screens: Screens,
    /** The page's query: `?t=` the time shown first, `?ghost=` the ghost, `?render=worker`. */
    private readonly params = new URLSearchParams(location.search),
  ) {}

  /** Removes every listener, clears every timer and frame, disposes the drawing. */
  dispose(): void {
    this.disposed = true;
    this.listeners.abort();
    for (const t of this.timers) clearTimeout(t);
    for (const f of this.frames) cancelAnimationFrame(f);
    this.timers.clear();
    this.frames.clear();
    this.pre.hooks.progress = () => {};
    this.drawing?.dispose();
    this.drawing = null;
    this.unexpose();
  }

  /** setTimeout, kept until it runs (or `dispose` clears it); nothing once disposed. */
  private after(f: () => void, ms: number): ReturnType<typeof setTimeout> | 0 {
    if (this.disposed) return 0;
    const id = setTimeout(() => {
      this.timers.delete(id);
      f();
    }, ms);
    this.timers.add(id);
    return id;
  }

  /** requestAnimationFrame, kept likewise. */
  private onFrame(f: (now: number) => void): void {
    if (this.disposed) return;
    const id = requestAnimationFrame((now) => {
      this.frames.delete(id);
      f(now);
    });
    this.frames.add(id);
  }

  /** Shows the player's screen, waits for the recording's first chunk, then plays it. */
  async start(): Promise<void> {
    const { id, pre, params } = this;
    const { signal } = this.listeners;
    const after = (f: () => void, ms: number) => this.after(f, ms);
    const onFrame = (f: (now: number) => void) => this.onFrame(f);
    performance.mark("tuohy:player-code");
    this.screens.go("player");
    setText(el("link"), "Playback");
    setAttr(el("link"), "data-state", "ok");
    const status = el("pl-status");

    let wired = false;
    let resolveReady: (t: number) => void = () => {};
    const ready = new Promise<number>((r) => (resolveReady = r));

    /** Each part's time in the first frame, ms (the bench prints them). */
    const firstParts: Record<string, number> = {};
    const part = (name: string, f: () => void) => {
      if (firstDrawn) return f();
      const a = performance.now();
      f();
      firstParts[name] = (firstParts[name] ?? 0) + performance.now() - a;
    };
    // The player draws on the page's thread: a seek waits for its frame, and a frame queued behind
    // the worker's draw of the loading path made seeks slower (scripts/bench-playback: seek p50 269
    // ms against 93 on the page, the first frame later too, on a loaded 2-core machine); the live
    // trainer draws in the worker, where a frame's script time is what counts. ?render=worker
    // tries the worker here too.
    const drawing = TrainerDrawing.create(part, { worker: params.get("render") === "worker" });
    this.drawing = drawing;
    const { view, plots } = drawing;
    /** A frame with nothing in it yet but the review's aids (what the shaders depend on). */
    const bare = (spans: Frame["spans"]): Frame => ({ sample: null, spans, track: null, aids: SCENE_AIDS, trainer: null, t: 0 });
    // The programs of what the scene has before the recording (the torso, the needle, the tissue)
    // are made while the recording's first chunk comes (three.js's side of it, about 100 ms here;
    // a GPU that compiles in parallel starts then too), the spine's once it is built. Both with the
    // review's aids: the see-through skin is a program of its own, which the first frame made.
    // (This browser's software GL links a program only at its first use: that wait stays.)
    void view?.precompile(bare([]));

    performance.mark("tuohy:player-start");
    setText(status, "Loading the recording…");
    const detail = await pre.detail.catch((e: Error) => {
      setText(status, `The session's details did not load: ${e.message}`);
      return null;
    });
    performance.mark("tuohy:detail");
    let loaded: Loaded;
    try {
      loaded = await pre.loaded;
    } catch (e) {
      setText(status, `The recording did not load: ${(e as Error).message}`);
      throw e;
    }
    // Chunks that arrive before the player is wired draw with its first frame.
    pre.hooks.progress = () => wired && schedule();
    performance.mark("tuohy:first-chunk");
    const rec = loaded.recording;
    const session = sessionView(detail, rec.setup);
    const multiplier = detail?.summary?.multiplier ?? 1;
    const state = new PlaybackState(rec, session, multiplier);
    // The spine and the back the session felt, where the recording carries them (else the
    // procedural spine and a flat back): the scene is built once, from them.
    const anatomy = rec.setup?.anatomy ?? null;
    if (anatomy) state.setAnatomy(anatomy);
    if (session) {
      const growing = !loaded.indexed && detail?.session.outcome === "running";
      setText(el("session-label"), `Session ${session.id} · ${session.trainee} · ${modeLabel(session.mode)} · ${growing ? "running: recorded so far" : "recorded"}`);
    }
    view?.rebuild(session?.patient ?? null, state.spans, state.spine);
    performance.mark("tuohy:rebuilt");
    await (view?.precompile(bare(state.spans)) ?? Promise.resolve());
    performance.mark("tuohy:scene-built");
    if (plots) plots.timeMax_s = rec.duration_s;
    const duration = rec.duration_s;
    const tl = el("tl");
    setAttr(tl, "aria-valuemax", duration.toFixed(2));

    reviewPanel(id, detail, signal);
    void ratingPanel(id, signal);

    // ---- The ghost -------------------------------------------------------------------------
    let ghost: { id: number; state: PlaybackState } | null = null;
    const ghostSelect = el<HTMLSelectElement>("pl-ghost");
    async function setGhost(gid: number | null): Promise<void> {
      ghost = null;
      const q = new URLSearchParams(location.search);
      if (gid === null) q.delete("ghost");
      else q.set("ghost", String(gid));
      history.replaceState(null, "", `${location.pathname}?${q}`);
      if (gid === null) return schedule();
      setText(status, `Loading the ghost (session ${gid})…`);
      try {
        const g = await openRecording(`/api/sessions/${gid}/recording`);
        await g.done;
        const gs = new PlaybackState(g.recording, g.recording.setup?.session ?? null);
        gs.build();
        ghost = { id: gid, state: gs };
        setText(status, `Ghost: session ${gid}, aligned at its start`);
      } catch (e) {
        setText(status, `The ghost did not load: ${(e as Error).message}`);
      }
      schedule();
    }
    const gParam = Number(params.get("ghost"));
    if (gParam > 0) ghostSelect.append(h("option", { value: String(gParam) }, `session ${gParam}`));
    if (session) {
      fetchReferences(session.mode)
        .then((refs) => {
          for (const r of refs) if (r.id !== id && r.id !== gParam) ghostSelect.append(h("option", { value: String(r.id) }, `${r.display ?? r.trainee} · session ${r.id}${r.score !== null ? ` · ${r.score}` : ""}`));
        })
        .catch(() => {
          /* no references to offer: the URL's ghost still works */
        });
    }
    ghostSelect.addEventListener("change", () => void setGhost(ghostSelect.value ? Number(ghostSelect.value) : null), { signal });
    if (gParam > 0) {
      ghostSelect.value = String(gParam);
      void setGhost(gParam);
    }

    // ---- The timeline ------------------------------------------------------------------------
    let marks: Mark[] = [];
    let marksVersion = -1;
    const marksHost = el("tl-marks");
    let marksAt = -Infinity;
    /** The marks, again when the recording grew (at most twice a second while it loads). */
    function drawMarks(now: number): void {
      if (marksVersion === rec.version || now - marksAt < 500) return;
      marksVersion = rec.version;
      marksAt = now;
      const events = [...(detail?.events ?? []), ...rec.events];
      marks = timelineMarks(events, rec.trainer, pressureChecks(rec), (e) => rec.timeS(e.time), (ns) => rec.seconds(BigInt(ns)));
      marksHost.replaceChildren(
        ...marks.map((m) => {
          // Three lanes, so marks at one time stay apart: the needle's events, the checks, the trainer's.
          const lane = m.kind === "pressure_check" ? "1" : m.kind.startsWith("challenge") || m.kind.startsWith("warning") ? "2" : "0";
          const b = h("button", { type: "button", class: "mark", "data-lane": lane, "data-kind": m.kind, "data-tone": m.tone, title: `${m.label} at ${m.t_s.toFixed(2)} s`, "aria-label": `${m.label} at ${m.t_s.toFixed(2)} s` });
          b.style.left = `${(100 * m.t_s) / Math.max(duration, 1e-6)}%`;
          b.addEventListener(
            "click",
            (e) => {
              e.stopPropagation();
              setPlaying(false);
              // An event that names a layer: where the samples first show the tip in it.
              void seek((m.layer && (m.kind === "loss_of_resistance" || m.kind === "puncture") && rec.firstInLayer(m.t_s, 0.25, m.layer)) || m.t_s);
            },
            { signal },
          );
          return b;
        }),
      );
      el("tl-loaded").style.width = `${(100 * rec.prefix) / Math.max(1, rec.blocks.length)}%`;
    }
    const timeAt = (clientX: number) => {
      const r = tl.getBoundingClientRect();
      return Math.min(duration, Math.max(0, ((clientX - r.left) / Math.max(1, r.width)) * duration));
    };
    let dragging = false;
    tl.addEventListener(
      "pointerdown",
      (e) => {
        // A mark is a button of its own (its click seeks to its event).
        if ((e.target as HTMLElement).classList.contains("mark")) return;
        dragging = true;
        tl.setPointerCapture(e.pointerId);
        void seek(timeAt(e.clientX));
      },
      { signal },
    );
    tl.addEventListener(
      "pointermove",
      (e) => {
        if (dragging) void seek(timeAt(e.clientX));
      },
      { signal },
    );
    tl.addEventListener("pointerup", () => (dragging = false), { signal });

    // ---- The clock -------------------------------------------------------------------------
    let t = Math.min(duration, Math.max(0, Number(params.get("t")) || 0));
    let current: SampleRef | null = null;
    let playing = false;
    let speed = 1;
    let lastNow: number | null = null;
    let waiting = false;
    let firstDrawn = false;

    const playBtn = el<HTMLButtonElement>("pl-play");
    const setPlaying = (p: boolean) => {
      playing = p && t < duration;
      lastNow = null;
      setText(playBtn, playing ? "❚❚ Pause" : "▶ Play");
      schedule();
    };
    playBtn.addEventListener("click", () => setPlaying(!playing), { signal });
    const speedSel = el<HTMLSelectElement>("pl-speed");
    speedSel.addEventListener("change", () => (speed = Number(speedSel.value) || 1), { signal });

    function stepSamples(n: number): void {
      setPlaying(false);
      const r = current ?? rec.sampleAt(t);
      const next = r ? rec.step(r, n) : null;
      if (next) void seek(next.block.t_s[next.i]!);
    }
    el("pl-sample-back").addEventListener("click", () => stepSamples(-1), { signal });
    el("pl-sample-fwd").addEventListener("click", () => stepSamples(1), { signal });
    el("pl-frame-back").addEventListener(
      "click",
      () => {
        setPlaying(false);
        void seek(t - FRAME_S);
      },
      { signal },
    );
    el("pl-frame-fwd").addEventListener(
      "click",
      () => {
        setPlaying(false);
        void seek(t + FRAME_S);
      },
      { signal },
    );
    window.addEventListener(
      "keydown",
      (e) => {
        if (e.target instanceof HTMLInputElement || e.target instanceof HTMLSelectElement) return;
        if (e.key === " ") {
          e.preventDefault();
          setPlaying(!playing);
        } else if (e.key === "ArrowRight" || e.key === "ArrowLeft") {
          e.preventDefault();
          const dir = e.key === "ArrowRight" ? 1 : -1;
          if (e.shiftKey) {
            setPlaying(false);
            void seek(t + dir * FRAME_S);
          } else stepSamples(dir);
        }
      },
      { signal },
    );

    el("pl-copy").addEventListener(
      "click",
      () => {
        const q = new URLSearchParams();
        q.set("t", t.toFixed(3));
        if (ghost) q.set("ghost", String(ghost.id));
        const link = `${location.origin}/review/sessions/${id}?${q}`;
        const done = () => setText(status, `Link copied: ${link}`);
        if (navigator.clipboard?.writeText) navigator.clipboard.writeText(link).then(done, () => setText(status, `Copy this link: ${link}`));
        else setText(status, `Copy this link: ${link}`);
      },
      { signal },
    );

    /** Draws the current time now (the sample's chunk must be in). Returns whether it drew. */
    function drawNow(now: number, force: boolean): boolean {
      state.build();
      const r = rec.sampleAt(t);
      if (!r) return false;
      current = r;
      state.show(r);
      const paths: PathDraw[] = [{ role: "own", positions: state.path, count: state.pathCount, shown: state.pathShown(t), needle: null }];
      if (ghost) {
        const g = ghost.state;
        const gr = g.rec.sampleAt(Math.min(t, g.rec.duration_s));
        const gs = gr ? g.rec.liveSample(gr) : null;
        paths.push({ role: "ghost", positions: g.path, count: g.pathCount, shown: g.pathShown(t), needle: gs && gs.in_tissue ? { tip: gs.tip_mm, dir: gs.direction } : null });
      }
      const plotted = drawing.draw(now, state, { aids: ALL_AIDS, scene: SCENE_AIDS, pose: state.pose, trainer: state.trainerDraw(), paths, force });
      const s = state.sample;
      // The cursors move with the curves they sit on (the plots redraw ten times a second).
      if (plotted) plots?.setCursor(s ? { depth_mm: s.depth_mm, force_n: s.force.axial_n, t_s: t } : null);
      el("tl-cursor").style.left = `${(100 * t) / Math.max(duration, 1e-6)}%`;
      setAttr(tl, "aria-valuenow", t.toFixed(2));
      setText(el("pl-time"), `${t.toFixed(3)} s / ${duration.toFixed(1)} s`);
      // A seek's frame does not wait for the marks (their buttons made again as the recording
      // grows, and the layout after them, were a third of a seek's drawing): they follow at once.
      if (force) after(() => drawMarks(performance.now()), 0);
      else drawMarks(now);
      if (!firstDrawn) {
        firstDrawn = true;
        setText(status, "");
        // Drawn means on the canvas: the 3D view may draw in its worker, after this returns.
        void (view?.whenDrawn() ?? Promise.resolve()).then(() => {
          performance.mark("tuohy:first-frame");
          resolveReady(performance.now());
        });
      }
      return true;
    }

    /** The last seek's parts, ms: waiting for its chunk, and drawing. */
    const lastSeek = { load_ms: 0, draw_ms: 0 };
    async function seek(to: number): Promise<number> {
      const t0 = performance.now();
      t = Math.min(duration, Math.max(0, to));
      lastNow = null;
      if (!rec.sampleAt(t)) {
        waiting = true;
        await loaded.need(t);
        waiting = false;
      }
      const t1 = performance.now();
      drawNow(t1, true);
      drawnT = t;
      drawnAt = t1;
      await view?.whenDrawn();
      const t2 = performance.now();
      lastSeek.load_ms = t1 - t0;
      lastSeek.draw_ms = t2 - t1;
      return t2 - t0;
    }

    let scheduled = false;
    let drawnT = Number.NaN;
    let drawnAt = -Infinity;
    let resized = false;
    let later: ReturnType<typeof setTimeout> | 0 = 0;
    function schedule(): void {
      if (scheduled) return;
      scheduled = true;
      onFrame(frame);
    }
    function frame(now: number): void {
      scheduled = false;
      if (playing && !waiting) {
        if (lastNow !== null) t = Math.min(duration, t + ((now - lastNow) / 1000) * speed);
        lastNow = now;
        if (t >= duration) setPlaying(false);
        if (!rec.sampleAt(t)) {
          waiting = true;
          void loaded.need(t).then(() => {
            waiting = false;
            lastNow = null;
            schedule();
          });
        }
      }
      // While the rest loads, a frame that shows the same time redraws at most once a second (the
      // path, the trace and the marks grow): the page's thread stays free for seeks. (On a software
      // rasteriser each 3D frame holds the page's thread for 100-250 ms when it is committed: at 4
      // a second they took half of it while the recording loaded, and seeks waited behind them.)
      if (t === drawnT && !resized && now - drawnAt < LOADING_REDRAW_MS) {
        later ||= after(() => {
          later = 0;
          schedule();
        }, LOADING_REDRAW_MS - (now - drawnAt));
      } else {
        drawNow(now, false);
        drawnT = t;
        drawnAt = now;
        resized = false;
      }
      if (playing) schedule();
    }

    window.addEventListener(
      "resize",
      () => {
        plots?.resize();
        view?.invalidate();
        resized = true;
        schedule();
      },
      { signal },
    );
    wired = true;
    onFrame(() => {
      plots?.resize();
      view?.invalidate();
      void seek(t);
    });
    loaded.done.then(
      () => {
        marksAt = -Infinity;
        schedule();
      },
      (e: Error) => setText(status, `Part of the recording did not load: ${e.message}`),
    );

    if (this.disposed) return;
    this.unexpose = expose("player", {
      ready,
      seek,
      duration,
      get t() {
        return t;
      },
      get loaded() {
        return rec.prefix / Math.max(1, rec.blocks.length);
      },
      play(s = 1) {
        speed = s;
        speedSel.value = String(s);
        setPlaying(true);
      },
      pause: () => setPlaying(false),
      lastSeek,
      firstParts,
    });
  }
}
