// Records a session over the live socket, as a controlling client does: hello, start_session (once
// the needle is out: a scripted hand goes in and out), wait, end_session. Node 20 needs
// --experimental-websocket for the global WebSocket. Used by scripts/bench-playback.

/** Runs a session of `seconds` on the server at `url`; resolves with its id once it has ended. */
export async function recordSession(url, { seconds, trainee = "bench", mode = "needle_insertion", log = () => {} }) {
  if (typeof WebSocket === "undefined") throw new Error("no global WebSocket: run node with --experimental-websocket");
  const ws = new WebSocket(url.replace(/^http/, "ws") + "/api/live");
  const inbox = [];
  let wake = () => {};
  ws.onmessage = (e) => {
    const m = JSON.parse(e.data);
    if (m.type !== "state") inbox.push(m);
    else inbox.lastState = m;
    wake();
  };
  const closed = new Promise((r) => (ws.onclose = r));
  await new Promise((resolve, reject) => {
    ws.onopen = resolve;
    ws.onerror = () => reject(new Error(`cannot open ${url}/api/live`));
  });
  const next = async (pred, ms, what) => {
    const end = Date.now() + ms;
    for (;;) {
      const i = inbox.findIndex(pred);
      if (i >= 0) return inbox.splice(i, 1)[0];
      if (Date.now() > end) throw new Error(`timed out waiting for ${what}`);
      await new Promise((r) => {
        wake = r;
        setTimeout(r, 200);
      });
    }
  };
  ws.send(JSON.stringify({ type: "hello", version: 1, role: "control", rate_hz: 30 }));
  const welcome = await next((m) => m.type === "welcome", 5000, "the welcome");
  if (welcome.role !== "control") throw new Error("another client controls the station");
  const start = { type: "start_session", trainee, patient: { weight_kg: 70, height_m: 1.7, age_years: 30 }, mode, options: { false_lor: false, gauge: "18G", tip: "beveled", seed: 7, aids: { depth: true, layers_visible: true, angles: true, force_readout: true }, spine_flexion: 0.5, blood_probability: 0 } };
  let session = null;
  for (let tries = 0; tries < 300 && !session; tries++) {
    ws.send(JSON.stringify(start));
    const m = await next((x) => (x.type === "session" && x.session.outcome === "running") || x.type === "error", 5000, "the session to start");
    if (m.type === "session") session = m.session;
    else await new Promise((r) => setTimeout(r, 100)); // the needle is in: try again when it is out
  }
  if (!session) throw new Error("the session did not start");
  log(`session ${session.id} started; recording ${seconds} s`);
  const t0 = Date.now();
  while (Date.now() - t0 < seconds * 1000) {
    await new Promise((r) => setTimeout(r, Math.min(30000, seconds * 1000 - (Date.now() - t0))));
    if (seconds > 60) log(`${Math.round((Date.now() - t0) / 1000)} s of ${seconds}`);
  }
  ws.send(JSON.stringify({ type: "end_session" }));
  await next((x) => x.type === "session" && x.session.id === session.id && x.session.outcome !== "running", 10000, "the session to end");
  ws.close();
  await closed;
  return session.id;
}
