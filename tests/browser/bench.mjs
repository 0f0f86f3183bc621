// scripts/bench-web's measurement: headless chromium at 1280x720, a scripted insertion driven by
// the keyboard (fast to the interspinous ligament, then slowly with the plunger held to the loss
// of resistance), the app's own count of main-thread script time per animation frame (?perf:
// every entry point - frame callback, socket messages, keys, the stylus clock - adds its time to
// the frame it falls in), and the built bundle's gzipped size. Two insertions in one run: the
// baseline with the 3D renderer on the page's main thread (?render=page), then the app as it ships
// (the renderer in a worker where the browser can); the last lines are the shipped app's.
import { readdirSync, readFileSync } from "node:fs";
import { join } from "node:path";
import { gzipSync } from "node:zlib";
import { insertToLossOfResistance, launch, until } from "./lib.mjs";

const URL = process.env.TUOHY_URL;
if (!URL) throw new Error("TUOHY_URL is not set: run scripts/bench-web");
const dist = join(import.meta.dirname, "../../web/dist/assets");

const q = (xs, p) => xs[Math.min(xs.length - 1, Math.floor(xs.length * p))];

/** One scripted insertion in a fresh page at `query`: the frames' script times and the draws'. */
async function insertion(browser, query) {
  const p = await browser.newPage({ viewport: { width: 1280, height: 720 } });
  try {
    await p.goto(`${URL}/?perf${query}`);
    await until(() => p.textContent("#link").then((t) => t === "Connected · controlling"), 10000, "the connection");
    await until(() => p.textContent("#pv-dse").then((t) => t !== "—"), 5000, "the preview");
    await p.fill("#trainee", "bench");
    await p.click("#start");
    await until(() => p.isVisible("#trainer"), 5000, "the trainer screen");
    await p.waitForTimeout(500);
    const n0 = await p.evaluate(() => [window.__tuohy.perf.frames.length, window.__tuohy.perf.draws.length]);
    const t0 = Date.now();
    await insertToLossOfResistance(p, { holdMs: 0, ms: 40000 });
    const seconds = (Date.now() - t0) / 1000;
    const { frames, draws, totals, drawsIn } = await p.evaluate(([f, d]) => ({
      frames: window.__tuohy.perf.frames.slice(f),
      draws: window.__tuohy.perf.draws.slice(d),
      totals: window.__tuohy.perf.totals,
      drawsIn: document.getElementById("scene").dataset.drawsIn ?? "page",
    }), n0);
    return { seconds, frames: frames.sort((a, b) => a - b), draws: draws.sort((a, b) => a - b), totals, drawsIn };
  } finally {
    await p.close();
  }
}

const browser = await launch();
try {
  // The baseline, in the same run: the renderer on the page's main thread (?render=page).
  const page = await insertion(browser, "&render=page");
  const worker = await insertion(browser, "");
  const software = await (async () => {
    const p = await browser.newPage();
    try {
      return await p.evaluate(() => /swiftshader|llvmpipe|software/i.test((() => { const gl = document.createElement("canvas").getContext("webgl"); const e = gl?.getExtension("WEBGL_debug_renderer_info"); return gl && e ? gl.getParameter(e.UNMASKED_RENDERER_WEBGL) : ""; })()));
    } finally {
      await p.close();
    }
  })();
  let gz = 0;
  for (const f of readdirSync(dist)) if (/\.(js|css)$/.test(f)) gz += gzipSync(readFileSync(join(dist, f)), { level: 9 }).length;
  gz += gzipSync(readFileSync(join(dist, "../index.html")), { level: 9 }).length;
  for (const [name, r] of [["page", page], ["worker", worker]]) {
    console.log(`${name}: drawn in ${r.drawsIn}; script_ms_by_entry ${Object.entries(r.totals).map(([k, v]) => `${k}=${v.toFixed(0)}`).join(" ")}`);
    console.log(`${name}: insertion_s ${r.seconds.toFixed(1)} frames ${r.frames.length} fps ${(r.frames.length / r.seconds).toFixed(1)} draws ${r.draws.length} draw_p50_ms ${q(r.draws, 0.5).toFixed(2)} draw_p95_ms ${q(r.draws, 0.95).toFixed(2)}`);
    console.log(`${name}: frame_script_p50_ms ${q(r.frames, 0.5).toFixed(2)} frame_script_p95_ms ${q(r.frames, 0.95).toFixed(2)} frame_script_max_ms ${r.frames[r.frames.length - 1].toFixed(2)}`);
  }
  console.log(`webgl_software ${software ? 1 : 0}`);
  console.log(`frame_script_p95_ratio_worker_to_page ${(q(worker.frames, 0.95) / q(page.frames, 0.95)).toFixed(2)}`);
  console.log(`frame_script_p50_ms ${q(worker.frames, 0.5).toFixed(2)}`);
  console.log(`frame_script_p95_ms ${q(worker.frames, 0.95).toFixed(2)}`);
  console.log(`bundle_gzip_kb ${(gz / 1024).toFixed(1)}`);
} finally {
  await browser.close();
}
