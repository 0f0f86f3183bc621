// scripts/bench-playback's measurement: the player of one recorded session in headless chromium
// at 1280x720. First frame: from navigation to the first drawn frame (the player's `ready`), the
// median of 3 page loads. Seeks: 20 to random times (a fixed seed), each timed by the player from
// the seek call to the drawn frame, with the background load still going as a user would meet it.
// `node --experimental-websocket tests/browser/bench-playback.mjs record MINUTES` records a session instead.
import { launch } from "./lib.mjs";
import { recordSession } from "./record.mjs";

const URL = process.env.TUOHY_URL;
if (!URL) throw new Error("TUOHY_URL is not set: run scripts/bench-playback");

if (process.argv[2] === "record") {
  const minutes = Number(process.argv[3] ?? 10);
  const id = await recordSession(URL, { seconds: minutes * 60, log: (m) => console.error(`# ${m}`) });
  console.log(`recorded_session ${id}`);
  process.exit(0);
}

/**
 * A browser context signed in as the station's trainee `bench` (who recorded the session), as the
 * review routes want (docs/review.md); a server without the route (404, 405) needs nothing.
 */
async function signedIn(browser) {
  const ctx = await browser.newContext({ viewport: { width: 1280, height: 720 } });
  await ctx.request.put(`${URL}/api/station/trainee`, { data: { name: "bench" }, headers: { origin: URL } }).catch(() => null);
  return ctx;
}

let seed = 12345;
const rand = () => ((seed = (seed * 1103515245 + 12345) % 2147483648) / 2147483648);
const q = (xs, p) => [...xs].sort((a, b) => a - b)[Math.min(xs.length - 1, Math.ceil(xs.length * p) - 1)];

const browser = await launch();
try {
  const look = await signedIn(browser);
  const sessions = await (await look.request.get(`${URL}/api/sessions?limit=1`)).json();
  if (!sessions.length) throw new Error("the server has no session to play");
  const id = Number(process.env.SESSION_ID || sessions[0].id);
  const head = await look.request.get(`${URL}/api/sessions/${id}/recording`, { headers: { range: "bytes=0-0" } });
  const size = Number(/\/(\d+)$/.exec(head.headers()["content-range"] ?? "")?.[1] ?? 0);
  await look.close();
  const firsts = [];
  /** Each load's steps (performance marks, ms from navigation), to see where the first frame goes. */
  const marks = [];
  let seeks = [];
  /** Each seek's wait for its chunk and its drawing, ms. */
  const parts = [];
  let duration = 0;
  let loadedAt = null;
  for (let run = 0; run < 3; run++) {
    const ctx = await signedIn(browser);
    const p = await ctx.newPage();
    const errors = [];
    p.on("pageerror", (e) => errors.push(e.message));
    await p.goto(`${URL}/review/sessions/${id}`);
    const first = await p.evaluate(async () => {
      for (let i = 0; i < 600 && !window.__tuohy?.player; i++) await new Promise((r) => setTimeout(r, 10));
      if (!window.__tuohy?.player) throw new Error("the player did not start");
      return window.__tuohy.player.ready;
    });
    firsts.push(first);
    marks.push(await p.evaluate(() => performance.getEntriesByType("mark").filter((m) => m.name.startsWith("tuohy:")).map((m) => `${m.name.slice(6)}=${m.startTime.toFixed(0)}`).join(" ")));
    if (run === 0) {
      duration = await p.evaluate(() => window.__tuohy.player.duration);
      const times = Array.from({ length: 20 }, () => rand() * duration);
      seeks = [];
      for (const t of times) {
        seeks.push(await p.evaluate((t) => window.__tuohy.player.seek(t), t));
        parts.push(await p.evaluate(() => ({ ...window.__tuohy.player.lastSeek })));
      }
      const t0 = Date.now();
      await p.evaluate(async () => {
        while (window.__tuohy.player.loaded < 1) await new Promise((r) => setTimeout(r, 50));
      });
      loadedAt = (Date.now() - t0) / 1000;
    }
    if (errors.length) throw new Error(`page errors: ${errors.join("; ")}`);
    await ctx.close();
  }
  console.log(`recording_session ${id}`);
  console.log(`recording_mb ${(size / 1e6).toFixed(1)}`);
  console.log(`recording_s ${duration.toFixed(1)}`);
  console.log(`playback_first_frame_runs_ms ${firsts.map((x) => x.toFixed(0)).join(" ")}`);
  console.log(`playback_first_frame_steps ${marks[firsts.indexOf(q(firsts, 0.5))]}`);
  console.log(`playback_seek_load_p50_ms ${q(parts.map((x) => x.load_ms), 0.5).toFixed(1)} draw_p50_ms ${q(parts.map((x) => x.draw_ms), 0.5).toFixed(1)} draw_p95_ms ${q(parts.map((x) => x.draw_ms), 0.95).toFixed(1)}`);
  console.log(`playback_seek_max_ms ${Math.max(...seeks).toFixed(1)}`);
  console.log(`playback_seek_p50_ms ${q(seeks, 0.5).toFixed(1)}`);
  console.log(`playback_full_load_after_seeks_s ${loadedAt.toFixed(1)}`);
  console.log(`playback_first_frame_ms ${q(firsts, 0.5).toFixed(0)}`);
  console.log(`playback_seek_p95_ms ${q(seeks, 0.95).toFixed(1)}`);
} finally {
  await browser.close();
}
