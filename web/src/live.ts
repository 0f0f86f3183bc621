//! The live trainer (the `/` route): the live client feeds the store; one coalesced animation frame reads the store,
//! drives the simulated stylus, updates the HUD, the panels, the plots, the cross-section and the
//! 3D view. Two screens: the set-up and the trainer, with the summary over the trainer (`screens.ts`).
//! `LiveApp` owns all of it: main.ts builds it, `start` opens the socket and starts its clocks,
//! `dispose` takes down every listener, timer and frame it asked for, the socket and the drawing.

import type { LayerSpan } from "./anatomy";
import { Sounds, type Cue } from "./audio";
import { BLIND_DURAL, cuePlays, isBlind, presetAllowed, unaided } from "./blind";
import { el, h, setAttr, setText } from "./hud/dom";
import * as fmt from "./hud/format";
import { PropertiesPanel } from "./hud/panels";
import { showSummary } from "./hud/summary";
import { Stylus } from "./input/stylus";
import { fetchDevice } from "./net/api";
import { LiveClient, liveUrl, watchedStation } from "./net/live";
import type { ClientMessage, PatientView, Tool, VisualAids } from "./net/protocol";
import { ACTION_KEYS, TOOL_KEYS, action, type Act } from "./input/keys";
import { expose } from "./hook";
import { FramePerf } from "./perf";
import type { Aids, TrainerDraw } from "./scene/layer";
import { TrainerDrawing } from "./draw";
import { eventToast, modeLabel } from "./trainer";
import type { CameraPreset, SceneView } from "./scene/view";
import type { Plots } from "./hud/plots";
import { onTrainer, type Screens } from "./screens";
import { Setup, type Choice } from "./setup";
import { Store, type News } from "./state/store";
import { Track } from "./state/track";
import { CatheterTrack } from "./state/catheter";

export interface LiveAppOptions {
  /** The page's query: `?perf` times the frames, `?render=page` draws on the page's thread, `?watch` only watches. */
  params: URLSearchParams;
  /** The live socket's URL. */
  url: string;
  /** Where the set-up and the sounds keep the user's choices (null: nowhere). */
  storage: Storage | null;
  /** The page's screens: the app moves them between the set-up, the trainer and the summary. */
  screens: Screens;
  /** Seam for tests: the socket constructor. */
  socket?: (url: string) => WebSocket;
}

/** How often the device's faults are asked for, ms. */
const DEVICE_POLL_MS = 3000;
/** The stylus's own clock, ms. */
const STYLUS_MS = 10;

const typing = (t: EventTarget | null) => t instanceof HTMLInputElement || t instanceof HTMLSelectElement || t instanceof HTMLTextAreaElement;

export class LiveApp {
  private readonly perf: FramePerf;
  private readonly store = new Store();
  private readonly sounds: Sounds;
  private readonly stylus = new Stylus();
  private readonly track = new Track();
  private readonly catheter = new CatheterTrack();
  private readonly drawing: TrainerDrawing;
  private readonly view: SceneView | null;
  private readonly plots: Plots | null;
  private readonly live: LiveClient;
  private readonly properties: PropertiesPanel;
  private readonly setup: Setup;
  private readonly screens: Screens;
  /** Every listener this app added goes with it (`dispose`). */
  private readonly listeners = new AbortController();

  /** The scored aids chosen on the set-up (the session's own, from the server, win once it runs). */
  private chosenAids: VisualAids = { depth: true, layers_visible: true, angles: true, force_readout: true };
  /** The page's own display choices (not scored). */
  private display = { labels: true, trail: true };
  private previewPatient: PatientView | null = null;
  private geometryBuilt = -1;
  private awaitingStart = false;
  private pendingStart: { start: Choice["start"]; since: number } | null = null;
  private summaryShownFor: number | null = null;
  private deviceFaults: number | null = null;
  private dragY: number | null = null;
  private shownTool: Tool | null = null;
  private lastStatus = 0;
  private lastStylus = 0;

  // What is pending, for `dispose`: the clocks, the next frame (or the wait before it), the
  // trainer screen's first frame, the toasts' fades.
  private devicePoll: ReturnType<typeof setInterval> | null = null;
  /** Whether this page watches a station through the hub (`/watch/{id}`): no station route is asked. */
  private readonly throughHub: boolean;
  private stylusClock: ReturnType<typeof setInterval> | null = null;
  private scheduled = false;
  private nextFrame: number | null = null;
  private frameWait: ReturnType<typeof setTimeout> | null = null;
  private shownFrame: number | null = null;
  private readonly toastTimers = new Set<ReturnType<typeof setTimeout>>();
  private disposed = false;
  /** Takes the frame timings off the test hook. */
  private unexposePerf = () => {};

  /** The app for this page: its query, its own server's socket, its local storage (where it may). */
  static forPage(loc: Location, screens: Screens): LiveApp {
    let storage: Storage | null = null;
    try {
      storage = window.localStorage;
    } catch {
      storage = null;
    }
    return new LiveApp({ params: new URLSearchParams(loc.search), url: liveUrl(loc), storage, screens });
  }

  /** Builds the parts on the page's elements and binds their listeners; `start` sets them going. */
  constructor(opts: LiveAppOptions) {
    const params = opts.params;
    this.throughHub = watchedStation(location) !== null;
    this.screens = opts.screens;
    const perf = new FramePerf(params.has("perf"));
    this.perf = perf;
    if (perf.enabled) this.unexposePerf = expose("perf", perf);
    this.sounds = new Sounds(opts.storage);
    this.drawing = TrainerDrawing.create((name, f) => perf.part(name, f), {
      // ?render=page draws on the page's thread (scripts/bench-web's baseline).
      worker: params.get("render") !== "page",
      onDraw: (ms) => perf.draw(ms),
    });
    this.view = this.drawing.view;
    this.plots = this.drawing.plots;
    const store = this.store;
    this.live = new LiveClient(
      // `?watch`, or a station watched through the hub (`/watch/{id}`), only watches.
      { url: opts.url, rateHz: 120, wantControl: !params.has("watch") && !this.throughHub, socket: opts.socket },
      {
        message: (m) =>
          perf.time(() => {
            store.apply(m);
            if (m.type === "welcome") void this.setup.refreshStation();
          }, "socket"),
        unknown: (m) => perf.time(() => store.applyUnknown(m)),
        link: (s) => store.setLink(s),
        bad: (e) => {
          store.lastProblem = `a message from the server did not decode: ${e}`;
          console.warn(store.lastProblem);
        },
      },
    );
    this.properties = new PropertiesPanel((v) => this.live.send({ type: "set_influences", influences: v }));
    this.setup = new Setup(
      (p: PatientView, spans: LayerSpan[]) => {
        this.previewPatient = p;
        store.setPreviewLayers(spans);
      },
      (c: Choice) => this.choose(c),
      opts.storage,
      this.throughHub,
    );
    this.bindInput();
  }

  /** Starts the clocks, shows the set-up, opens the socket and asks for the first frame. */
  start(): void {
    this.devicePoll = setInterval(() => this.pollDevice(), DEVICE_POLL_MS);
    // The stylus runs on its own clock, 100 times a second, whatever the frame rate: the hand moves
    // at the speed the keys say even when drawing is slow.
    this.lastStylus = performance.now();
    this.stylusClock = setInterval(() => this.tickStylus(), STYLUS_MS);
    if (this.throughHub) {
      // Read-only: no instrument, key or end to offer; after the attempt, back to the list.
      el("trainer").setAttribute("data-watch-only", "");
      setText(el("again"), "Back to the running attempts");
    }
    this.show("setup");
    this.live.start();
    this.schedule();
  }

  /** Removes every listener, clears every clock, timer and frame, closes the socket, disposes the drawing. */
  dispose(): void {
    this.disposed = true;
    this.listeners.abort();
    if (this.devicePoll !== null) clearInterval(this.devicePoll);
    if (this.stylusClock !== null) clearInterval(this.stylusClock);
    if (this.frameWait !== null) clearTimeout(this.frameWait);
    if (this.nextFrame !== null) cancelAnimationFrame(this.nextFrame);
    if (this.shownFrame !== null) cancelAnimationFrame(this.shownFrame);
    for (const t of this.toastTimers) clearTimeout(t);
    this.toastTimers.clear();
    this.devicePoll = this.stylusClock = this.frameWait = this.nextFrame = this.shownFrame = null;
    el("trainer").removeAttribute("data-watch-only");
    this.live.stop();
    this.setup.dispose();
    this.properties.dispose();
    this.stylus.dispose();
    this.sounds.dispose();
    this.drawing.dispose();
    this.unexposePerf();
  }

  /** The set-up's choice: the attempt starts once the needle is out. */
  private choose(c: Choice): void {
    this.chosenAids = c.start.options.aids;
    this.display = c.display;
    this.view?.setPosture(c.posture);
    if (!this.live.controlling) {
      this.setup.showError(this.live.state.kind === "open" ? "This browser watches: another client controls the station." : "Not connected to the station yet.");
      return;
    }
    // A new patient loads only with the needle out: the simulated hand withdraws first (a Touch's
    // user is asked to), then the session starts.
    this.stylus.reset();
    this.pendingStart = { start: c.start, since: performance.now() };
    this.setup.showError(this.store.sample?.in_tissue ? "Withdrawing the needle…" : "");
  }

  private visualAids(): VisualAids {
    return this.store.aids ?? this.chosenAids;
  }

  /**
   * Whether the station's screens are blind now (`blind.ts`): the running session's aids are all
   * off. Every part asks this, and the summary, once the session ends, shows everything again.
   */
  private blind(): boolean {
    return isBlind(this.store.aids, this.store.running);
  }

  private sceneAids(blind = this.blind()): Aids {
    const a = this.visualAids();
    // Blind, the page's own display aids are off too: no operator sees vertebra labels or a tip's trail.
    const display = blind ? { labels: false, trail: false } : this.display;
    return { seeThrough: a.layers_visible, layers: a.layers_visible, labels: display.labels, trail: display.trail };
  }

  /** Goes to the set-up or the trainer, and readies it. */
  private show(s: "setup" | "trainer"): void {
    if (!this.screens.go(s)) return;
    if (s === "trainer") {
      // One pending is enough: a second would do the same in the same frame.
      this.shownFrame ??= requestAnimationFrame(() => {
        this.shownFrame = null;
        this.plots?.resize();
        this.view?.invalidate();
      });
    } else {
      this.stylus.releaseAll();
      this.stylus.reset();
      void this.setup.refreshStation();
    }
  }

  /** The page's own (unscored) display aids that were on, for the summary. */
  private displayOn(): string[] {
    const names: string[] = [];
    // An unaided session was blind: these were not shown, whatever the set-up chose.
    const aids = this.store.aids;
    if (aids && unaided(aids)) return names;
    if (this.display.labels) names.push("vertebra labels");
    if (this.display.trail) names.push("tip trail");
    return names;
  }

  // ---- Toasts and sounds -------------------------------------------------------------------

  /** Plays a cue unless a blind attempt holds it back (`BLIND_CUES`). */
  private cue(c: Cue): void {
    if (cuePlays(c, this.blind())) this.sounds.play(c);
  }

  private toast(text: string, tone: "ok" | "bad" | "warn" | "info" = "info"): void {
    const t = h("div", { class: "toast", "data-tone": tone }, text);
    const host = el("toasts");
    host.append(t);
    while (host.children.length > 4) host.firstElementChild?.remove();
    this.later(() => (t.style.opacity = "0"), 3200);
    this.later(() => t.remove(), 4000);
  }

  /** A toast's timer, kept until it fires (or `dispose` clears it). */
  private later(f: () => void, ms: number): void {
    const id = setTimeout(() => {
      this.toastTimers.delete(id);
      f();
    }, ms);
    this.toastTimers.add(id);
  }

  private onNews(n: News): void {
    const store = this.store;
    if (n.kind === "error") {
      if (this.awaitingStart || this.screens.current === "setup") {
        this.awaitingStart = false;
        this.setup.showError(n.message);
      } else this.toast(n.message, "bad");
      return;
    }
    if (n.kind === "session") {
      const sess = n.session;
      this.properties.follow(sess);
      if (sess.outcome === "running") {
        // A session started (this page's, or the controller's when watching).
        this.awaitingStart = false;
        this.summaryShownFor = null;
        this.setAlarm(null);
        this.show("trainer");
      }
      return;
    }
    if (n.kind === "summary") {
      // The summary may come after the session's end was shown: fill it in.
      if (this.screens.current === "summary") showSummary(store, this.displayOn());
      return;
    }
    if (n.kind === "trainer") {
      const e = n.event;
      // Blind, the trainer says nothing until the summary (its challenges, steps, guidance and
      // warnings each mark where the needle is); the dural puncture's banner says what is seen.
      const blind = this.blind();
      const t = blind ? null : eventToast(e);
      if (e.type === "warning" && e.warning === "dural_puncture") {
        this.cue("dural");
        this.setAlarm(blind ? BLIND_DURAL : e.text);
      } else if (t) this.toast(t.text, t.tone);
      if (e.type === "challenge_completed") this.cue("chime");
      if (e.type === "warning" && e.warning === "blood_in_catheter") this.cue("bone");
      return;
    }
    const e = n.event;
    switch (e.kind) {
      case "puncture":
        this.cue("click");
        break;
      case "bone_contact":
        this.cue("bone");
        break;
      case "dural_puncture":
        // The trainer's warning carries the banner and the sound; without a trainer, the event does.
        if (!store.trainer.state) {
          this.cue("dural");
          this.setAlarm(this.blind() ? BLIND_DURAL : "Dural puncture: withdraw the needle.");
        }
        break;
      case "loss_of_resistance": {
        const a = this.visualAids();
        if (a.layers_visible && !this.blind()) this.toast(a.depth ? `Epidural space at ${fmt.depth(e.depth_mm)}` : "Epidural space", "ok");
        break;
      }
    }
  }

  /** The dural puncture banner: it stays for the rest of the attempt. */
  private setAlarm(text: string | null): void {
    const a = el("alarm");
    a.hidden = text === null;
    if (text !== null) setText(a, `⚠ ${text}`);
  }

  // ---- The status bar and the banner ---------------------------------------------------------

  private pollDevice(): void {
    // Through the hub, the station's device is not there to ask; its faults come in the frames' health.
    if (this.store.link.kind !== "open" || this.throughHub) return;
    fetchDevice()
      .then((d) => (this.deviceFaults = d.faults))
      .catch(() => (this.deviceFaults = null));
  }

  private status(now: number): void {
    const store = this.store;
    const deviceFaults = this.deviceFaults;
    const link = el("link");
    const banner = el("banner");
    let message: string | null = null;
    let tone = "bad";
    const l = store.link;
    if (l.kind === "connecting") {
      setText(link, l.attempt > 1 ? `Connecting to the station (attempt ${l.attempt})…` : "Connecting to the station…");
      setAttr(link, "data-state", "connecting");
    } else if (l.kind === "closed") {
      const wait = Math.max(0, Math.ceil((l.retryAt - Date.now()) / 1000));
      setText(link, "Not connected");
      setAttr(link, "data-state", "bad");
      const retry = `Retrying${wait ? ` in ${wait} s` : "…"}`;
      // Through the hub, a refused socket is a station with no attempt to relay (the hub's 404).
      message = l.fatal
        ? `Disconnected: ${l.reason}. Reload the page after updating it.`
        : this.throughHub
          ? `Not watching: the hub relays no attempt of this station now (it ended, or the station is away). ${retry}. The Live page lists the running attempts.`
          : `Disconnected: ${l.reason}. ${retry}`;
    } else {
      const stale = store.staleFor();
      setText(link, l.role === "control" ? "Connected · controlling" : this.throughHub ? "Watching through the hub" : "Connected · watching");
      setAttr(link, "data-state", stale === null ? "ok" : "warn");
      if (stale !== null) {
        message = `No data from the station for ${stale.toFixed(1)} s: the servo loop or the device may have stopped.`;
      } else if (l.role === "watch" && this.throughHub) {
        tone = "warn";
        message = "Watching through the hub, read-only: the trainee drives the needle at the station.";
      } else if (l.role === "watch") {
        tone = "warn";
        message = "Another client controls the station: this browser follows it and cannot drive the needle.";
      }
    }
    const dev = el("device");
    if (store.device) {
      dev.hidden = false;
      const fault = deviceFaults !== null && deviceFaults > 0;
      setText(dev, fault ? `${store.device.model}: ${deviceFaults} faults` : store.device.backend === "sim" ? "Simulated stylus" : `${store.device.model} ${store.device.serial}`);
      setAttr(dev, "data-state", fault ? "bad" : l.kind === "open" ? "ok" : "warn");
    }
    const loop = el("loop");
    const problem = l.kind === "open" ? store.loopProblem() : null;
    loop.hidden = !store.health;
    setText(loop, problem ? `Loop unhealthy: ${problem}` : "Servo loop OK");
    setAttr(loop, "data-state", problem ? "bad" : "ok");
    if (!message && problem) {
      tone = "warn";
      message = `The servo loop is unhealthy: ${problem}. Forces may feel wrong.`;
    }
    const s = store.session;
    if (!message && s?.outcome === "interrupted" && onTrainer(this.screens.current)) {
      tone = "warn";
      message = `Session ${s.id} was interrupted (the controlling client left or a new session replaced it).`;
    }
    setText(el("session-label"), s ? `Session ${s.id} · ${s.trainee} · ${modeLabel(s.mode)}${s.options.practice ? " · practice" : ""}${s.outcome !== "running" ? ` (${s.outcome})` : ""}` : "");
    banner.hidden = !message;
    if (message) {
      setText(banner, message);
      setAttr(banner, "data-tone", tone);
    }
    void now;
  }

  // ---- Input -------------------------------------------------------------------------------

  private bindInput(): void {
    const { signal } = this.listeners;
    const { perf, stylus, sounds } = this;
    window.addEventListener("keydown", (e) => perf.time(() => this.keyDown(e)), { signal });
    for (const b of document.querySelectorAll<HTMLButtonElement>("#tools [data-tool]")) {
      b.addEventListener("click", () => this.command({ type: "set_tool", tool: b.dataset.tool as Tool }), { signal });
    }
    for (const b of document.querySelectorAll<HTMLButtonElement>("#tools [data-act]")) {
      b.addEventListener("click", (ev) => this.command(action(b.dataset.act as Act, ev.shiftKey)), { signal });
    }

    window.addEventListener("keyup", (e) => perf.time(() => stylus.keyUp(e.key, e.shiftKey)), { signal });
    window.addEventListener("blur", () => stylus.releaseAll(), { signal });
    document.addEventListener(
      "visibilitychange",
      () => {
        if (document.hidden) stylus.releaseAll();
      },
      { signal },
    );
    window.addEventListener("pointerdown", () => sounds.unlock(), { passive: true, signal });

    const sectionCanvas = el<HTMLCanvasElement>("section");
    sectionCanvas.addEventListener(
      "wheel",
      (e) => {
        e.preventDefault();
        stylus.wheelBy(-e.deltaY * 0.02);
      },
      { passive: false, signal },
    );
    sectionCanvas.addEventListener(
      "pointerdown",
      (e) => {
        this.dragY = e.clientY;
        sectionCanvas.setPointerCapture(e.pointerId);
      },
      { signal },
    );
    sectionCanvas.addEventListener(
      "pointermove",
      (e) => {
        if (this.dragY === null) return;
        stylus.tiltBy((this.dragY - e.clientY) * 0.1);
        this.dragY = e.clientY;
      },
      { signal },
    );
    sectionCanvas.addEventListener("pointerup", () => (this.dragY = null), { signal });

    for (const b of document.querySelectorAll<HTMLButtonElement>("[data-cam]")) b.addEventListener("click", () => this.setCamera(b.dataset.cam as CameraPreset), { signal });
    this.setCamera("trainee");

    el("mute").addEventListener(
      "click",
      () => {
        sounds.unlock();
        this.toggleMute();
      },
      { signal },
    );
    if (sounds.muted) {
      el("mute").setAttribute("aria-pressed", "true");
      el("mute").textContent = "🔇 Muted";
    }
    el("end").addEventListener(
      "click",
      () => {
        if (!this.live.send({ type: "end_session" })) this.toast("Not connected: the attempt cannot be ended from here.", "bad");
      },
      { signal },
    );
    el("again").addEventListener("click", () => (this.throughHub ? location.assign("/review/live") : this.show("setup")), { signal });
    window.addEventListener("resize", () => this.plots?.resize(), { signal });
  }

  private keyDown(e: KeyboardEvent): void {
    this.sounds.unlock();
    if (!onTrainer(this.screens.current) || typing(e.target)) return;
    const k = e.key.toLowerCase();
    if (k === "escape") {
      if (this.store.running) this.live.send({ type: "end_session" });
      else if (this.screens.current === "summary") this.show("setup");
      return;
    }
    if (k === "c" && !e.repeat) {
      const order = (["trainee", "lateral", "section"] as CameraPreset[]).filter((p) => presetAllowed(p, this.blind()));
      const next = order[(order.indexOf(this.view?.preset ?? "trainee") + 1) % order.length]!;
      this.setCamera(next);
      return;
    }
    if (k === "n" && !e.repeat) {
      this.toggleMute();
      return;
    }
    const tool = TOOL_KEYS[e.code];
    if (tool) {
      if (!e.repeat) this.command({ type: "set_tool", tool });
      return;
    }
    const act = ACTION_KEYS[k];
    if (act) {
      e.preventDefault();
      if (!e.repeat || act === "cath+" || act === "cath-") this.command(action(act, e.shiftKey));
      return;
    }
    if (this.stylus.keyDown(e.key, e.shiftKey, e.repeat)) e.preventDefault();
  }

  /** Sends a trainer command, or says why it cannot go. */
  private command(m: ClientMessage): void {
    if (!this.live.controlling) this.toast(this.live.state.kind === "open" ? "This browser watches: it cannot drive the station." : "Not connected: the command was not sent.", "bad");
    else if (!this.store.running) this.toast("No attempt is running.", "warn");
    else this.live.send(m);
  }

  private setCamera(p: CameraPreset): void {
    if (!presetAllowed(p, this.blind())) return;
    this.view?.setPreset(p);
    for (const b of document.querySelectorAll<HTMLButtonElement>("[data-cam]")) b.setAttribute("aria-pressed", String(b.dataset.cam === p));
  }

  private toggleMute(): void {
    const sounds = this.sounds;
    sounds.setMuted(!sounds.muted);
    const b = el("mute");
    b.setAttribute("aria-pressed", String(sounds.muted));
    b.textContent = sounds.muted ? "🔇 Muted" : "🔊 Sound";
  }

  // ---- The frame loop ----------------------------------------------------------------------

  private frame(now: number): void {
    this.scheduled = false;
    this.nextFrame = null;
    const { store, live, setup } = this;
    this.perf.frame(() => {
      for (const n of store.takeNews()) this.onNews(n);
      const s = store.sample;
      const pendingStart = this.pendingStart;
      if (pendingStart && live.controlling) {
        if (!s?.in_tissue) {
          this.awaitingStart = true;
          live.send(pendingStart.start);
          this.pendingStart = null;
        } else if (now - pendingStart.since > 5000) {
          this.pendingStart = null;
          setup.showError("Withdraw the needle from the patient first: a new patient loads only with the needle out.");
        }
      }
      if (store.geometryVersion !== this.geometryBuilt) {
        this.geometryBuilt = store.geometryVersion;
        this.view?.rebuild(store.session?.patient ?? this.previewPatient, store.spans, store.spine);
        // Where the target interspace lies (each patient's spine lies where the session's seed
        // put it), for the scripted insertions of the browser tests; nothing shows it.
        setAttr(el("hud"), "data-target-y", store.session ? store.spine.target_y_mm.toFixed(1) : null);
      }
      const pose = this.track.update(s);
      // The session ended: the summary, once.
      const sess = store.session;
      if (sess && sess.outcome !== "running" && this.summaryShownFor !== sess.id && onTrainer(this.screens.current)) {
        this.summaryShownFor = sess.id;
        if (this.screens.go("summary")) showSummary(store, this.displayOn());
      }
      if (onTrainer(this.screens.current)) {
        const ts = store.trainer.state;
        const td: TrainerDraw | null = ts
          ? { mark_mm: ts.mark_mm, catheter: this.catheter.update(s, ts.catheter.beyond_tip_mm), needleRemoved: ts.catheter.needle_removed, blood: ts.catheter.blood }
          : null;
        const inHand = s?.tool ?? ts?.tool ?? null;
        if (inHand !== this.shownTool) {
          this.shownTool = inHand;
          for (const b of document.querySelectorAll<HTMLButtonElement>("#tools [data-tool]")) b.setAttribute("aria-pressed", String(b.dataset.tool === this.shownTool));
          // The actions of the instrument in hand only (their keys work whatever is in hand, and
          // the trainer says why when one does not apply): the bar stays one line.
          for (const b of document.querySelectorAll<HTMLButtonElement>("#tools [data-for]")) b.hidden = b.dataset.for !== this.shownTool;
        }
        const blind = this.blind();
        // A blind attempt never looks through the section's cut (its button is hidden, C skips it).
        if (blind && this.view?.preset === "section") this.setCamera("trainee");
        this.drawing.draw(now, store, { aids: this.visualAids(), scene: this.sceneAids(blind), pose, trainer: td, blind });
      }
      if (now - this.lastStatus > 250) {
        this.lastStatus = now;
        this.status(now);
      }
    });
    this.schedule();
  }

  private tickStylus(): void {
    this.perf.time(() => {
      const now = performance.now();
      const dt = Math.min(0.5, Math.max(0, (now - this.lastStylus) / 1000));
      this.lastStylus = now;
      const stylus = this.stylus;
      stylus.sample = this.store.sample;
      // On the set-up screen the simulated hand rests above the skin (the keys act only on the trainer).
      stylus.enabled = this.live.controlling;
      for (const m of stylus.tick(dt, now)) this.live.send(m);
      setAttr(el("hud"), "data-entry-y", stylus.pose.y.toFixed(1));
    }, "stylus");
  }

  private schedule(): void {
    if (this.scheduled || this.disposed) return;
    this.scheduled = true;
    const frame = (now: number) => this.frame(now);
    // Live: every frame. Otherwise a few times a second (the retry countdown, the banner).
    if (this.live.state.kind === "open" || onTrainer(this.screens.current)) this.nextFrame = requestAnimationFrame(frame);
    else
      this.frameWait = setTimeout(() => {
        this.frameWait = null;
        this.nextFrame = requestAnimationFrame(frame);
      }, 200);
  }
}
