// @vitest-environment happy-dom
// The live page's app on index.html's own elements (happy-dom: no WebGL, no canvas drawing, so
// the 3D view says it is unavailable, as a browser without WebGL does), with a fake socket and
// fake timers: what it binds and asks for while it runs, and that dispose leaves none of it.

import { readFileSync } from "node:fs";
import { join } from "node:path";
import { afterEach, beforeEach, describe, expect, it, vi } from "vitest";
import { Sounds } from "../src/audio";
import { LiveApp } from "../src/live";
import { Screens } from "../src/screens";

/** index.html's body, without its script (the test builds the app itself). */
function loadPage(): void {
  const html = readFileSync(join(__dirname, "../index.html"), "utf8");
  const body = /<body[^>]*>([\s\S]*)<\/body>/.exec(html)?.[1] ?? "";
  document.body.innerHTML = body.replace(/<script[\s\S]*?<\/script>/g, "");
}

interface Bound {
  target: EventTarget;
  type: string;
  listener: EventListenerOrEventListenerObject;
  signal: AbortSignal | undefined;
}

/** The object that holds `addEventListener` for `o` (happy-dom's EventTarget, or the test's global for `window`). */
function listenerOwner(o: object): object {
  let p: object | null = o;
  while (p && !Object.prototype.hasOwnProperty.call(p, "addEventListener")) p = Object.getPrototypeOf(p) as object | null;
  if (!p) throw new Error("no addEventListener");
  return p;
}

/**
 * The listeners added to the page since (its elements, the document, the window): `bound()` lists
 * those still there, that is not removed with removeEventListener nor by their signal's abort,
 * and on the window, the document or an element still in it (an element taken out of the page
 * goes with its listeners).
 */
function listenerLedger(): () => Bound[] {
  const added = new Set<Bound>();
  for (const owner of new Set([listenerOwner(document.body), listenerOwner(window)])) {
    const o = owner as EventTarget;
    const add = o.addEventListener;
    const remove = o.removeEventListener;
    vi.spyOn(o, "addEventListener").mockImplementation(function (this: EventTarget, type, listener, options) {
      const signal = typeof options === "object" ? options.signal : undefined;
      // happy-dom's own abort listeners on the signals are how a signal removes a listener.
      if (listener && !(this instanceof AbortSignal)) added.add({ target: this, type, listener, signal });
      return add.call(this, type, listener, options);
    });
    vi.spyOn(o, "removeEventListener").mockImplementation(function (this: EventTarget, type, listener, options) {
      for (const b of added) if (b.target === this && b.type === type && b.listener === listener) added.delete(b);
      return remove.call(this, type, listener, options);
    });
  }
  return () => [...added].filter((b) => !b.signal?.aborted && (!(b.target instanceof Node) || b.target.isConnected));
}

const named = (bs: Bound[]) => bs.map((b) => `${b.target === window ? "window" : b.target instanceof Element ? `#${b.target.id || b.target.tagName}` : b.target.constructor.name} ${b.type}`);

/** A 2D context that draws nothing (happy-dom has none): every method a no-op, every field kept. */
function blankContext(canvas: HTMLCanvasElement): CanvasRenderingContext2D {
  const fields: Record<string | symbol, unknown> = { canvas };
  return new Proxy(fields, {
    get: (f, k) => (k in f ? f[k] : () => ({ width: 0 })),
    set: (f, k, v) => ((f[k] = v), true),
  }) as unknown as CanvasRenderingContext2D;
}

/** A socket that never opens unless told to, and records what it was sent. */
class FakeSocket {
  static readonly OPEN = 1;
  readyState = 0;
  readonly sent: string[] = [];
  closed: { code?: number; reason?: string } | null = null;
  onopen: (() => void) | null = null;
  onmessage: ((e: { data: string }) => void) | null = null;
  onclose: ((e: { code: number; reason: string }) => void) | null = null;
  onerror: (() => void) | null = null;
  send(data: string): void {
    this.sent.push(data);
  }
  close(code?: number, reason?: string): void {
    this.closed = { code, reason };
    this.readyState = 3;
  }
}

describe("the live app", () => {
  let sockets: FakeSocket[];
  let bound: () => Bound[];

  beforeEach(() => {
    vi.useFakeTimers();
    // The set-up's preview, the station's trainees and device: never answered here.
    vi.stubGlobal("fetch", vi.fn(() => new Promise(() => {})));
    // The plots and the section draw on a blank 2D context; there is no WebGL.
    vi.spyOn(HTMLCanvasElement.prototype, "getContext").mockImplementation(function (this: HTMLCanvasElement, kind: string) {
      return kind === "2d" ? blankContext(this) : null;
    } as typeof HTMLCanvasElement.prototype.getContext);
    vi.spyOn(console, "warn").mockImplementation(() => {});
    loadPage();
    sockets = [];
    bound = listenerLedger();
  });

  afterEach(() => {
    vi.useRealTimers();
    vi.unstubAllGlobals();
    vi.restoreAllMocks();
    document.body.innerHTML = "";
  });

  function build(): LiveApp {
    return new LiveApp({
      params: new URLSearchParams(""),
      url: "ws://station/api/live",
      storage: null,
      screens: new Screens(),
      socket: () => {
        const s = new FakeSocket();
        sockets.push(s);
        return s as unknown as WebSocket;
      },
    });
  }

  it("keeps the preview's depths to itself when every aid is off at the set-up", () => {
    const app = build();
    app.start();
    const blindNote = () => document.getElementById("pv-blind")!.hidden;
    expect([blindNote(), document.getElementById("preview")!.hasAttribute("data-blind")]).toEqual([true, false]);
    for (const id of ["aid-depth", "aid-layers", "aid-angles", "aid-force"]) {
      const box = document.getElementById(id) as HTMLInputElement;
      box.checked = false;
      box.dispatchEvent(new Event("change"));
    }
    expect([blindNote(), document.getElementById("preview")!.hasAttribute("data-blind")]).toEqual([false, true]);
    const one = document.getElementById("aid-angles") as HTMLInputElement;
    one.checked = true;
    one.dispatchEvent(new Event("change"));
    expect(blindNote()).toBe(true);
    app.dispose();
  });

  it("binds its listeners, opens its socket, starts its clocks and shows the set-up", () => {
    const app = build();
    app.start();
    const types = new Set(bound().filter((b) => b.target === window).map((b) => b.type));
    for (const t of ["keydown", "keyup", "blur", "pointerdown", "resize"]) expect(types).toContain(t);
    expect(sockets).toHaveLength(1);
    // The device poll and the stylus's clock, the next frame's wait, the set-up's preview.
    expect(vi.getTimerCount()).toBeGreaterThanOrEqual(4);
    expect(document.getElementById("setup")?.hidden).toBe(false);
    expect(document.getElementById("trainer")?.hidden).toBe(true);
    app.dispose();
  });

  it("leaves no listener, timer, interval, frame or open socket once disposed", () => {
    const before = vi.getTimerCount();
    const intervals = vi.spyOn(globalThis, "setInterval");
    const cleared = vi.spyOn(globalThis, "clearInterval");
    const app = build();
    app.start();
    // Some of its life: frames drawn, the stylus ticked, the socket retried once, a toast up.
    vi.advanceTimersByTime(1000);
    sockets[0]?.onclose?.({ code: 1006, reason: "" });
    vi.advanceTimersByTime(1000);
    document.getElementById("end")?.click();
    expect(document.querySelector("#toasts .toast")?.textContent).toMatch(/^Not connected/);
    expect(bound().length).toBeGreaterThan(20);
    expect(vi.getTimerCount()).toBeGreaterThan(before);

    app.dispose();
    expect(named(bound())).toEqual([]);
    expect(vi.getTimerCount()).toBe(before);
    expect(intervals.mock.calls.map((c) => c[1])).toEqual([3000, 10]);
    expect(cleared).toHaveBeenCalledTimes(2);
    // The first socket was lost (its retry opened the second); the one open is closed.
    expect(sockets).toHaveLength(2);
    expect(sockets[1]?.closed).toEqual({ code: 1000, reason: "page closed" });
    // Nothing runs later either: no reconnect, no frame, no clock.
    const opened = sockets.length;
    vi.advanceTimersByTime(60_000);
    expect(sockets).toHaveLength(opened);
    expect(vi.getTimerCount()).toBe(before);
  });

  it("follows an attempt through its screens (set-up, trainer, summary, set-up), and leaves nothing once disposed", () => {
    const example = (f: string) => readFileSync(join(__dirname, "../../shared-schema/examples", f), "utf8");
    const session = (outcome: string) => {
      const m = JSON.parse(example("server-session.json")) as { session: { outcome: string } };
      m.session.outcome = outcome;
      return JSON.stringify(m);
    };
    const before = vi.getTimerCount();
    const app = build();
    app.start();
    const ws = sockets[0]!;
    ws.readyState = FakeSocket.OPEN;
    ws.onopen?.();
    ws.onmessage?.({ data: example("server-welcome.json") });
    const shown = () => ["setup", "trainer", "summary"].filter((id) => !document.getElementById(id)?.hidden);
    vi.advanceTimersByTime(500);
    expect(shown()).toEqual(["setup"]);
    ws.onmessage?.({ data: session("running") });
    vi.advanceTimersByTime(500);
    expect(shown()).toEqual(["trainer"]);
    ws.onmessage?.({ data: session("ended") });
    vi.advanceTimersByTime(500);
    expect(shown()).toEqual(["trainer", "summary"]);
    expect(document.getElementById("s-title")?.textContent).toMatch(/^Attempt 3/);
    document.getElementById("again")?.click();
    expect(shown()).toEqual(["setup"]);
    ws.onmessage?.({ data: session("running") });
    // One frame: it shows the trainer, which asks for a frame of its own to size the plots.
    vi.advanceTimersToNextFrame();
    expect(shown()).toEqual(["trainer"]);
    expect(vi.getTimerCount()).toBeGreaterThan(before);
    app.dispose();
    expect(named(bound())).toEqual([]);
    expect(vi.getTimerCount()).toBe(before);
    expect(ws.closed).toEqual({ code: 1000, reason: "page closed" });
  });

  it("is blind while an unaided session runs: no trainer words, readings or sounds; the summary shows everything", () => {
    const example = (f: string) => JSON.parse(readFileSync(join(__dirname, "../../shared-schema/examples", f), "utf8")) as Record<string, unknown>;
    const session = (outcome: string, aidsOn: boolean) => {
      const m = example("server-session.json") as { session: { outcome: string; options: { aids: Record<string, boolean> } } };
      m.session.outcome = outcome;
      for (const k of Object.keys(m.session.options.aids)) m.session.options.aids[k] = aidsOn;
      return JSON.stringify(m);
    };
    const event = (kind: string, layer: string) => {
      const m = example("server-event.json") as { event: { kind: string; layer: string } };
      m.event.kind = kind;
      m.event.layer = layer;
      return JSON.stringify(m);
    };
    const played = vi.spyOn(Sounds.prototype, "play");
    // The plots draw the guided attempt's samples: uPlot's paths on a Path2D that draws nothing (happy-dom has none).
    vi.stubGlobal(
      "Path2D",
      class {
        constructor() {
          return new Proxy(this, { get: (t, k) => (k in t ? (t as Record<string | symbol, unknown>)[k] : () => {}) });
        }
      },
    );
    const app = build();
    app.start();
    const ws = sockets[0]!;
    ws.readyState = FakeSocket.OPEN;
    ws.onopen?.();
    const send = (m: unknown) => ws.onmessage?.({ data: typeof m === "string" ? m : JSON.stringify(m) });
    send(example("server-welcome.json"));
    const text = (id: string) => document.getElementById(id)?.textContent ?? "";
    const toasts = () => [...document.querySelectorAll("#toasts .toast")].map((t) => t.textContent);
    const attempt = (aidsOn: boolean) => {
      played.mockClear();
      document.getElementById("toasts")?.replaceChildren();
      send(session("running", aidsOn));
      vi.advanceTimersByTime(100);
      // The needle in the interspinous ligament, the plunger pressed; a puncture, a completed challenge, bone, a dural puncture.
      const state = example("server-state.json") as { sample: Record<string, unknown> };
      state.sample.syringe = { contents: "saline", pressure_kpa: 18.2, plunger_mm: 1.5, barrel_ml: 3.2, force_n: 4.1, injected_ml: 0.4 };
      send(state);
      send(event("puncture", "interspinous_ligament"));
      send(example("server-trainer.json"));
      send(event("bone_contact", "bone"));
      const dural = example("server-trainer.json") as { event: Record<string, unknown> };
      dural.event = { type: "warning", warning: "dural_puncture", t_ns: 2_000_000_000, text: "Dural puncture: the needle went through the dura." };
      send(dural);
      send(event("loss_of_resistance", "epidural_space"));
      vi.advanceTimersByTime(500);
    };

    attempt(false);
    expect(document.getElementById("trainer")?.dataset.blind).toBe("true");
    expect(played).not.toHaveBeenCalled();
    expect(toasts()).toEqual([]);
    expect(text("alarm")).toBe("⚠ Clear fluid drips back from the needle's hub.");
    for (const id of ["h-score", "h-step", "h-next"]) expect(text(id), id).toBe("hidden until the summary");
    for (const id of ["h-depth", "h-force", "h-tissue", "h-vert", "h-horiz"]) expect(text(id), id).toBe("off (aid)");
    expect(text("h-bevel")).toBe("facing lateral");
    expect(text("g-syringe")).toBe("saline · plunger pressed");
    expect(text("g-value")).toBe("—");
    expect(document.getElementById("gauge")?.dataset.state).toBe("blind");
    // The end: everything is shown again, and the summary does not list display aids that were not shown.
    send(session("ended", false));
    vi.advanceTimersByTime(500);
    expect(document.getElementById("trainer")?.dataset.blind).toBeUndefined();
    expect(text("h-score")).toBe("1,900");

    // The same attempt at the guided level: the trainer's words, the readings and the sounds.
    document.getElementById("again")?.click();
    attempt(true);
    expect(document.getElementById("trainer")?.dataset.blind).toBeUndefined();
    expect(played.mock.calls.map((c) => c[0]).sort()).toEqual(["bone", "chime", "click", "dural"]);
    expect(toasts()).toEqual(["✓ Reach skin tissue +50", "Epidural space at 49.9 mm"]);
    expect(text("alarm")).toBe("⚠ Dural puncture: the needle went through the dura.");
    expect(text("h-score")).toBe("1,900");
    expect(text("h-tissue")).toBe("Interspinous ligament");
    expect(text("g-syringe")).toBe("saline 3.2 mL · plunger 1.5 mm, 4.1 N");
    app.dispose();
  });

  it("no longer answers the page once disposed: keys, buttons and the panels' sliders are gone", () => {
    const app = build();
    app.start();
    const sliders = () => document.querySelectorAll("#sliders input").length;
    const details = () => document.querySelectorAll("#dt dd").length;
    expect(sliders()).toBe(8);
    expect(details()).toBe(12);
    const mute = document.getElementById("mute")!;
    mute.click();
    expect(mute.getAttribute("aria-pressed")).toBe("true");
    app.dispose();
    mute.click();
    expect(mute.getAttribute("aria-pressed")).toBe("true");
    expect(sliders()).toBe(0);
    expect(details()).toBe(0);
    // A second app on the same page starts as the first did.
    const again = build();
    again.start();
    expect(sliders()).toBe(8);
    expect(details()).toBe(12);
    again.dispose();
    expect(named(bound())).toEqual([]);
  });
});

describe("the live socket's URL", () => {
  const at = (href: string) => new URL(href) as unknown as Location;
  it("is the station's own, or at /watch/{id} the hub's relay of that station", async () => {
    const { liveUrl, watchedStation } = await import("../src/net/live");
    expect(liveUrl(at("http://127.0.0.1:8080/"))).toBe("ws://127.0.0.1:8080/api/live");
    expect(liveUrl(at("https://hub.example:8443/watch/7"))).toBe("wss://hub.example:8443/api/hub/v1/live/stations/7");
    expect(watchedStation(at("https://hub.example/watch/7/"))).toBe(7);
    expect(watchedStation(at("https://hub.example/watch/x"))).toBeNull();
    expect(watchedStation(at("https://hub.example/review/sessions"))).toBeNull();
  });
});
