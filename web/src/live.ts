//! The live trainer (the `/` route): the live client feeds the store; one coalesced animation frame reads the store,
//! drives the simulated stylus, updates the HUD, the panels, the plots, the cross-section and the
//! 3D view. Two screens: the set-up and the trainer, with the summary over the trainer.

import type { LayerSpan } from "./anatomy";
import { Sounds } from "./audio";
import { el, h, setAttr, setText } from "./hud/dom";
import * as fmt from "./hud/format";
import { PropertiesPanel } from "./hud/panels";
import { showSummary } from "./hud/summary";
import { Stylus } from "./input/stylus";
import { fetchDevice } from "./net/api";
import { LiveClient, liveUrl } from "./net/live";
import type { ClientMessage, PatientView, Tool, VisualAids } from "./net/protocol";
import { ACTION_KEYS, TOOL_KEYS, action, type Act } from "./input/keys";
import { FramePerf } from "./perf";
import type { Aids, TrainerDraw } from "./scene/layer";
import { TrainerDrawing } from "./draw";
import { eventToast, modeLabel } from "./trainer";
import type { CameraPreset } from "./scene/view";
import { Setup, type Choice } from "./setup";
import { Store, type News } from "./state/store";
import { Track } from "./state/track";
import { CatheterTrack } from "./state/catheter";

const params = new URLSearchParams(location.search);
const perf = new FramePerf(params.has("perf"));
if (perf.enabled) (window as unknown as { __tuohyPerf: FramePerf }).__tuohyPerf = perf;

let storage: Storage | null = null;
try {
  storage = window.localStorage;
} catch {
  storage = null;
}

const store = new Store();
const sounds = new Sounds(storage);
const stylus = new Stylus();
const track = new Track();
const catheter = new CatheterTrack();
const drawing = TrainerDrawing.create((name, f) => perf.part(name, f), {
  // ?render=page draws on the page's thread (scripts/bench-web's baseline).
  worker: params.get("render") !== "page",
  onDraw: (ms) => perf.draw(ms),
});
const { view, plots } = drawing;
/** The scored aids chosen on the set-up (the session's own, from the server, win once it runs). */
let chosenAids: VisualAids = { depth: true, layers_visible: true, angles: true, force_readout: true };
/** The page's own display choices (not scored). */
let display = { labels: true, trail: true };
const visualAids = (): VisualAids => store.aids ?? chosenAids;
function sceneAids(): Aids {
  const a = visualAids();
  return { seeThrough: a.layers_visible, layers: a.layers_visible, labels: display.labels, trail: display.trail };
}
let previewPatient: PatientView | null = null;
let geometryBuilt = -1;
let screen: "setup" | "trainer" = "setup";
let awaitingStart = false;
let pendingStart: { start: Choice["start"]; since: number } | null = null;
let summaryShownFor: number | null = null;


const live = new LiveClient(
  { url: liveUrl(location), rateHz: 120, wantControl: !params.has("watch") },
  {
    message: (m) =>
      perf.time(() => {
        store.apply(m);
        if (m.type === "welcome") void setup.refreshStation();
      }, "socket"),
    unknown: (m) => perf.time(() => store.applyUnknown(m)),
    link: (s) => store.setLink(s),
    bad: (e) => {
      store.lastProblem = `a message from the server did not decode: ${e}`;
      console.warn(store.lastProblem);
    },
  },
);

new PropertiesPanel((v) => live.send({ type: "set_influences", influences: v }));

const setup = new Setup(
  (p: PatientView, spans: LayerSpan[]) => {
    previewPatient = p;
    store.setPreviewLayers(spans);
  },
  (c: Choice) => {
    chosenAids = c.start.options.aids;
    display = c.display;
    view?.setPosture(c.posture);
    if (!live.controlling) {
      setup.showError(live.state.kind === "open" ? "This browser watches: another client controls the station." : "Not connected to the station yet.");
      return;
    }
    // A new patient loads only with the needle out: the simulated hand withdraws first (a Touch's
    // user is asked to), then the session starts.
    stylus.reset();
    pendingStart = { start: c.start, since: performance.now() };
    setup.showError(store.sample?.in_tissue ? "Withdrawing the needle…" : "");
  },
  storage,
);

function show(s: "setup" | "trainer"): void {
  screen = s;
  el("setup").hidden = s !== "setup";
  el("trainer").hidden = s !== "trainer";
  if (s === "trainer") {
    requestAnimationFrame(() => {
      plots?.resize();
      view?.invalidate();
    });
  } else {
    el("summary").hidden = true;
    stylus.releaseAll();
    stylus.reset();
    void setup.refreshStation();
  }
}

/** The page's own (unscored) display aids that were on, for the summary. */
function displayOn(): string[] {
  const names: string[] = [];
  if (display.labels) names.push("vertebra labels");
  if (display.trail) names.push("tip trail");
  return names;
}

// ---- Toasts and sounds -------------------------------------------------------------------

function toast(text: string, tone: "ok" | "bad" | "warn" | "info" = "info"): void {
  const t = h("div", { class: "toast", "data-tone": tone }, text);
  const host = el("toasts");
  host.append(t);
  while (host.children.length > 4) host.firstElementChild?.remove();
  setTimeout(() => (t.style.opacity = "0"), 3200);
  setTimeout(() => t.remove(), 4000);
}

function onNews(n: News): void {
  if (n.kind === "error") {
    if (awaitingStart || screen === "setup") {
      awaitingStart = false;
      setup.showError(n.message);
    } else toast(n.message, "bad");
    return;
  }
  if (n.kind === "session") {
    const sess = n.session;
    if (sess.outcome === "running") {
      // A session started (this page's, or the controller's when watching).
      awaitingStart = false;
      summaryShownFor = null;
      el("summary").hidden = true;
      setAlarm(null);
      show("trainer");
    }
    return;
  }
  if (n.kind === "summary") {
    // The summary may come after the session's end was shown: fill it in.
    if (!el("summary").hidden) showSummary(store, displayOn());
    return;
  }
  if (n.kind === "trainer") {
    const e = n.event;
    const t = eventToast(e);
    if (e.type === "warning" && e.warning === "dural_puncture") {
      sounds.play("dural");
      setAlarm(e.text);
    } else if (t) toast(t.text, t.tone);
    if (e.type === "challenge_completed") sounds.play("chime");
    if (e.type === "warning" && e.warning === "blood_in_catheter") sounds.play("bone");
    return;
  }
  const e = n.event;
  switch (e.kind) {
    case "puncture":
      sounds.play("click");
      break;
    case "bone_contact":
      sounds.play("bone");
      break;
    case "dural_puncture":
      // The trainer's warning carries the banner and the sound; without a trainer, the event does.
      if (!store.trainer.state) {
        sounds.play("dural");
        setAlarm("Dural puncture: withdraw the needle.");
      }
      break;
    case "loss_of_resistance": {
      const a = visualAids();
      if (a.layers_visible) toast(a.depth ? `Epidural space at ${fmt.depth(e.depth_mm)}` : "Epidural space", "ok");
      break;
    }
  }
}

/** The dural puncture banner: it stays for the rest of the attempt. */
function setAlarm(text: string | null): void {
  const a = el("alarm");
  a.hidden = text === null;
  if (text !== null) setText(a, `⚠ ${text}`);
}

// ---- The status bar and the banner ---------------------------------------------------------

let deviceFaults: number | null = null;
setInterval(() => {
  if (store.link.kind !== "open") return;
  fetchDevice()
    .then((d) => (deviceFaults = d.faults))
    .catch(() => (deviceFaults = null));
}, 3000);

function status(now: number): void {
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
    message = l.fatal ? `Disconnected: ${l.reason}. Reload the page after updating it.` : `Disconnected: ${l.reason}. Retrying${wait ? ` in ${wait} s` : "…"}`;
  } else {
    const stale = store.staleFor();
    setText(link, l.role === "control" ? "Connected · controlling" : "Connected · watching");
    setAttr(link, "data-state", stale === null ? "ok" : "warn");
    if (stale !== null) {
      message = `No data from the station for ${stale.toFixed(1)} s: the servo loop or the device may have stopped.`;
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
  if (!message && s?.outcome === "interrupted" && screen === "trainer") {
    tone = "warn";
    message = `Session ${s.id} was interrupted (the controlling client left or a new session replaced it).`;
  }
  setText(el("session-label"), s ? `Session ${s.id} · ${s.trainee} · ${modeLabel(s.mode)}${s.outcome !== "running" ? ` (${s.outcome})` : ""}` : "");
  banner.hidden = !message;
  if (message) {
    setText(banner, message);
    setAttr(banner, "data-tone", tone);
  }
  void now;
}

// ---- Input -------------------------------------------------------------------------------

const typing = (t: EventTarget | null) => t instanceof HTMLInputElement || t instanceof HTMLSelectElement || t instanceof HTMLTextAreaElement;

window.addEventListener("keydown", (e) =>
  perf.time(() => {
    sounds.unlock();
    if (screen !== "trainer" || typing(e.target)) return;
    const k = e.key.toLowerCase();
    if (k === "escape") {
      if (store.running) live.send({ type: "end_session" });
      else if (!el("summary").hidden) show("setup");
      return;
    }
    if (k === "c" && !e.repeat) {
      const order: CameraPreset[] = ["trainee", "lateral", "section"];
      const next = order[(order.indexOf(view?.preset ?? "trainee") + 1) % order.length]!;
      setCamera(next);
      return;
    }
    if (k === "n" && !e.repeat) {
      toggleMute();
      return;
    }
    const tool = TOOL_KEYS[e.code];
    if (tool) {
      if (!e.repeat) command({ type: "set_tool", tool });
      return;
    }
    const act = ACTION_KEYS[k];
    if (act) {
      e.preventDefault();
      if (!e.repeat || act === "cath+" || act === "cath-") command(action(act, e.shiftKey));
      return;
    }
    if (stylus.keyDown(e.key, e.shiftKey, e.repeat)) e.preventDefault();
  }),
);
/** Sends a trainer command, or says why it cannot go. */
function command(m: ClientMessage): void {
  if (!live.controlling) toast(live.state.kind === "open" ? "This browser watches: it cannot drive the station." : "Not connected: the command was not sent.", "bad");
  else if (!store.running) toast("No attempt is running.", "warn");
  else live.send(m);
}

for (const b of document.querySelectorAll<HTMLButtonElement>("#tools [data-tool]")) {
  b.addEventListener("click", () => command({ type: "set_tool", tool: b.dataset.tool as Tool }));
}
for (const b of document.querySelectorAll<HTMLButtonElement>("#tools [data-act]")) {
  b.addEventListener("click", (ev) => command(action(b.dataset.act as Act, ev.shiftKey)));
}

window.addEventListener("keyup", (e) => perf.time(() => stylus.keyUp(e.key, e.shiftKey)));
window.addEventListener("blur", () => stylus.releaseAll());
document.addEventListener("visibilitychange", () => {
  if (document.hidden) stylus.releaseAll();
});
window.addEventListener("pointerdown", () => sounds.unlock(), { passive: true });

const sectionCanvas = el<HTMLCanvasElement>("section");
sectionCanvas.addEventListener(
  "wheel",
  (e) => {
    e.preventDefault();
    stylus.wheelBy(-e.deltaY * 0.02);
  },
  { passive: false },
);
let dragY: number | null = null;
sectionCanvas.addEventListener("pointerdown", (e) => {
  dragY = e.clientY;
  sectionCanvas.setPointerCapture(e.pointerId);
});
sectionCanvas.addEventListener("pointermove", (e) => {
  if (dragY === null) return;
  stylus.tiltBy((dragY - e.clientY) * 0.1);
  dragY = e.clientY;
});
sectionCanvas.addEventListener("pointerup", () => (dragY = null));

function setCamera(p: CameraPreset): void {
  view?.setPreset(p);
  for (const b of document.querySelectorAll<HTMLButtonElement>("[data-cam]")) b.setAttribute("aria-pressed", String(b.dataset.cam === p));
}
for (const b of document.querySelectorAll<HTMLButtonElement>("[data-cam]")) b.addEventListener("click", () => setCamera(b.dataset.cam as CameraPreset));
setCamera("trainee");

function toggleMute(): void {
  sounds.setMuted(!sounds.muted);
  const b = el("mute");
  b.setAttribute("aria-pressed", String(sounds.muted));
  b.textContent = sounds.muted ? "🔇 Muted" : "🔊 Sound";
}
el("mute").addEventListener("click", () => {
  sounds.unlock();
  toggleMute();
});
if (sounds.muted) {
  el("mute").setAttribute("aria-pressed", "true");
  el("mute").textContent = "🔇 Muted";
}
el("end").addEventListener("click", () => {
  if (!live.send({ type: "end_session" })) toast("Not connected: the attempt cannot be ended from here.", "bad");
});
el("again").addEventListener("click", () => show("setup"));
window.addEventListener("resize", () => plots?.resize());

// ---- The frame loop ----------------------------------------------------------------------

let shownTool: Tool | null = null;
let lastStatus = 0;
let scheduled = false;

function frame(now: number): void {
  scheduled = false;
  perf.frame(() => {
    for (const n of store.takeNews()) onNews(n);
    const s = store.sample;
    if (pendingStart && live.controlling) {
      if (!s?.in_tissue) {
        awaitingStart = true;
        live.send(pendingStart.start);
        pendingStart = null;
      } else if (now - pendingStart.since > 5000) {
        pendingStart = null;
        setup.showError("Withdraw the needle from the patient first: a new patient loads only with the needle out.");
      }
    }
    if (store.geometryVersion !== geometryBuilt) {
      geometryBuilt = store.geometryVersion;
      view?.rebuild(store.session?.patient ?? previewPatient, store.spans, store.spine);
      // Where the target interspace lies (each patient's spine lies where the session's seed
      // put it), for the scripted insertions of the browser tests; nothing shows it.
      setAttr(el("hud"), "data-target-y", store.session ? store.spine.target_y_mm.toFixed(1) : null);
    }
    const pose = track.update(s);
    // The session ended: the summary, once.
    const sess = store.session;
    if (sess && sess.outcome !== "running" && summaryShownFor !== sess.id && screen === "trainer") {
      summaryShownFor = sess.id;
      showSummary(store, displayOn());
    }
    if (screen === "trainer") {
      const ts = store.trainer.state;
      const td: TrainerDraw | null = ts
        ? { mark_mm: ts.mark_mm, catheter: catheter.update(s, ts.catheter.beyond_tip_mm), needleRemoved: ts.catheter.needle_removed, blood: ts.catheter.blood }
        : null;
      const inHand = s?.tool ?? ts?.tool ?? null;
      if (inHand !== shownTool) {
        shownTool = inHand;
        for (const b of document.querySelectorAll<HTMLButtonElement>("#tools [data-tool]")) b.setAttribute("aria-pressed", String(b.dataset.tool === shownTool));
        // The actions of the instrument in hand only (their keys work whatever is in hand, and
        // the trainer says why when one does not apply): the bar stays one line.
        for (const b of document.querySelectorAll<HTMLButtonElement>("#tools [data-for]")) b.hidden = b.dataset.for !== shownTool;
      }
      drawing.draw(now, store, { aids: visualAids(), scene: sceneAids(), pose, trainer: td });
    }
    if (now - lastStatus > 250) {
      lastStatus = now;
      status(now);
    }
  });
  schedule();
}

// The stylus runs on its own clock, 100 times a second, whatever the frame rate: the hand moves
// at the speed the keys say even when drawing is slow.
let lastStylus = performance.now();
setInterval(() => {
  perf.time(() => {
    const now = performance.now();
    const dt = Math.min(0.5, Math.max(0, (now - lastStylus) / 1000));
    lastStylus = now;
    stylus.sample = store.sample;
    // On the set-up screen the simulated hand rests above the skin (the keys act only on the trainer).
    stylus.enabled = live.controlling;
    for (const m of stylus.tick(dt, now)) live.send(m);
    setAttr(el("hud"), "data-entry-y", stylus.pose.y.toFixed(1));
  }, "stylus");
}, 10);

function schedule(): void {
  if (scheduled) return;
  scheduled = true;
  // Live: every frame. Otherwise a few times a second (the retry countdown, the banner).
  if (live.state.kind === "open" || screen === "trainer") requestAnimationFrame(frame);
  else setTimeout(() => requestAnimationFrame(frame), 200);
}

show("setup");
live.start();
schedule();
