//! The /api/live client: hello, welcome, then messages into a handler; reconnects with a
//! backoff and says why it is not connected. Asks for control; when another client has it,
//! follows as a watcher. No DOM beyond WebSocket, no three.js.

import {
  CLOSE_REASONS,
  PROTOCOL_VERSION,
  decodeServer,
  encodeClient,
  type ClientMessage,
  type Role,
  type ServerMessage,
  type UnknownMessage,
} from "./protocol";

export type LinkState =
  | { kind: "connecting"; attempt: number }
  | { kind: "open"; role: Role }
  | { kind: "closed"; reason: string; retryAt: number; fatal: boolean };

export interface LiveHandlers {
  message(m: ServerMessage): void;
  unknown(m: UnknownMessage): void;
  link(s: LinkState): void;
  /** A frame that did not decode: reported, never thrown into the socket's callback. */
  bad(error: string): void;
}

export interface LiveOptions {
  url: string;
  rateHz: number;
  /** Ask for control (the station's own browser) or only watch. */
  wantControl: boolean;
  /** Seam for tests and the bench: the socket constructor. */
  socket?: (url: string) => WebSocket;
  /** Clock seam (ms). */
  now?: () => number;
}

/** The page's hub station at `/watch/{id}` (docs/hub.md, "Live watching"), if it is one. */
export function watchedStation(loc: Location): number | null {
  const m = /^\/watch\/(\d+)\/?$/.exec(loc.pathname);
  return m ? Number(m[1]) : null;
}

/** The socket URL of the page's own server: the station's live socket, or at `/watch/{id}` the hub's relay of that station. */
export function liveUrl(loc: Location): string {
  const proto = loc.protocol === "https:" ? "wss:" : "ws:";
  const watched = watchedStation(loc);
  return watched === null ? `${proto}//${loc.host}/api/live` : `${proto}//${loc.host}/api/hub/v1/live/stations/${watched}`;
}

export class LiveClient {
  private ws: WebSocket | null = null;
  private attempt = 0;
  private role: Role;
  private timer: ReturnType<typeof setTimeout> | null = null;
  private stopped = false;
  private readonly now: () => number;
  state: LinkState = { kind: "connecting", attempt: 0 };

  constructor(
    private readonly opts: LiveOptions,
    private readonly on: LiveHandlers,
  ) {
    this.role = opts.wantControl ? "control" : "watch";
    this.now = opts.now ?? (() => Date.now());
  }

  start(): void {
    this.stopped = false;
    this.open();
  }

  stop(): void {
    this.stopped = true;
    if (this.timer) clearTimeout(this.timer);
    this.ws?.close(1000, "page closed");
    this.ws = null;
  }

  /** Whether commands will be accepted (welcomed with control). */
  get controlling(): boolean {
    return this.state.kind === "open" && this.state.role === "control";
  }

  /** Sends a command; false when the socket is not open (the caller shows why). */
  send(m: ClientMessage): boolean {
    if (!this.ws || this.ws.readyState !== WebSocket.OPEN || this.state.kind !== "open") return false;
    this.ws.send(encodeClient(m));
    return true;
  }

  /** Gives up control and follows as a watcher, or asks for control again. */
  setWantControl(want: boolean): void {
    this.role = want ? "control" : "watch";
    this.ws?.close(1000, "changing role");
  }

  private setState(s: LinkState): void {
    this.state = s;
    this.on.link(s);
  }

  private open(): void {
    if (this.stopped) return;
    this.attempt += 1;
    this.setState({ kind: "connecting", attempt: this.attempt });
    let ws: WebSocket;
    try {
      ws = this.opts.socket ? this.opts.socket(this.opts.url) : new WebSocket(this.opts.url);
    } catch (e) {
      this.closed(`cannot open ${this.opts.url}: ${(e as Error).message}`, false);
      return;
    }
    this.ws = ws;
    let welcomed = false;
    ws.onopen = () => {
      ws.send(encodeClient({ type: "hello", version: PROTOCOL_VERSION, role: this.role, rate_hz: this.opts.rateHz }));
    };
    ws.onmessage = (ev: MessageEvent) => {
      if (typeof ev.data !== "string") {
        this.on.bad("a binary frame (the server sends JSON text)");
        return;
      }
      const d = decodeServer(ev.data);
      if (!d.ok) {
        this.on.bad(d.error);
        return;
      }
      if (!d.known) {
        this.on.unknown(d.message);
        return;
      }
      if (d.message.type === "welcome") {
        welcomed = true;
        this.attempt = 0;
        this.setState({ kind: "open", role: d.message.role });
      }
      this.on.message(d.message);
    };
    ws.onclose = (ev: CloseEvent) => {
      if (this.ws !== ws) return;
      this.ws = null;
      const known = CLOSE_REASONS[ev.code];
      const reason = ev.reason || known || (welcomed ? "the connection to the station was lost" : "the station does not answer");
      if (ev.code === 4002 && this.role === "control") {
        // Someone else drives the station: follow it rather than fight for it.
        this.role = "watch";
        this.closed(`${reason}; following as a watcher`, false, 300);
        return;
      }
      const fatal = ev.code === 4000;
      this.closed(reason, fatal);
    };
    ws.onerror = () => {
      /* onclose follows with the code; nothing to add here */
    };
  }

  private closed(reason: string, fatal: boolean, delayMs?: number): void {
    const delay = delayMs ?? Math.min(5000, 250 * 2 ** Math.min(this.attempt, 5));
    this.setState({ kind: "closed", reason, retryAt: this.now() + delay, fatal });
    if (fatal || this.stopped) return;
    this.timer = setTimeout(() => this.open(), delay);
  }
}
