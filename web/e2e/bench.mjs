// scripts/bench-web's measurement: headless chromium at 1280x720, a scripted insertion driven by
// the keyboard (fast to the interspinous ligament, then slowly with the plunger held to the loss
// of resistance), the app's own count of main-thread script time per animation frame (?perf:
// every entry point - frame callback, socket messages, keys, the stylus clock - adds its time to
// the frame it falls in), and the built bundle's gzipped size.
import { readdirSync, readFileSync } from "node:fs";
import { join } from "node:path";
import { gzipSync } from "node:zlib";
import { launch, until } from "./lib.mjs";

const URL = process.env.TUOHY_URL;
if (!URL) throw new Error("TUOHY_URL is not set: run scripts/bench-web");
const dist = join(import.meta.dirname, "../dist/assets");

const q = (xs, p) => xs[Math.min(xs.length - 1, Math.floor(xs.length * p))];

const browser = await launch();
try {
  const p = await browser.newPage({ viewport: { width: 1280, height: 720 } });
  await p.goto(`${URL}/?perf`);
  await until(() => p.textContent("#link").then((t) => t === "Connected · controlling"), 10000, "the connection");
  await until(() => p.textContent("#pv-dse").then((t) => t !== "—"), 5000, "the preview");
  await p.fill("#trainee", "bench");
  await p.click("#start");
  await until(() => p.isVisible("#trainer"), 5000, "the trainer screen");
  await p.waitForTimeout(500);
  await p.keyboard.press("1");
  const n0 = await p.evaluate(() => window.__tuohyPerf.frames.length);
  const t0 = Date.now();
  await p.keyboard.down("Shift");
  await p.keyboard.down("w");
  await until(() => p.getAttribute("#hud", "data-layer").then((l) => l === "interspinous_ligament"), 30000, "the interspinous ligament");
  await p.keyboard.up("Shift");
  await p.keyboard.down("2");
  await until(async () => (await p.getAttribute("#gauge", "data-state")) === "lor" || (await p.getAttribute("#hud", "data-layer")) === "epidural_space", 40000, "the loss of resistance");
  await p.keyboard.up("w");
  await p.keyboard.up("2");
  const seconds = (Date.now() - t0) / 1000;
  const frames = (await p.evaluate((n) => window.__tuohyPerf.frames.slice(n), n0)).sort((a, b) => a - b);
  const software = await p.evaluate(() => /swiftshader|llvmpipe|software/i.test((() => { const gl = document.createElement("canvas").getContext("webgl"); const e = gl?.getExtension("WEBGL_debug_renderer_info"); return gl && e ? gl.getParameter(e.UNMASKED_RENDERER_WEBGL) : ""; })()));
  let gz = 0;
  for (const f of readdirSync(dist)) if (/\.(js|css)$/.test(f)) gz += gzipSync(readFileSync(join(dist, f)), { level: 9 }).length;
  gz += gzipSync(readFileSync(join(dist, "../index.html")), { level: 9 }).length;
  const totals = await p.evaluate(() => window.__tuohyPerf.totals);
  console.log(`script_ms_by_entry ${Object.entries(totals).map(([k, v]) => `${k}=${v.toFixed(0)}`).join(" ")}`);
  console.log(`insertion_s ${seconds.toFixed(1)}`);
  console.log(`frames ${frames.length}`);
  console.log(`fps ${(frames.length / seconds).toFixed(1)}`);
  console.log(`webgl_software ${software ? 1 : 0}`);
  console.log(`frame_script_p50_ms ${q(frames, 0.5).toFixed(2)}`);
  console.log(`frame_script_max_ms ${frames[frames.length - 1].toFixed(2)}`);
  console.log(`frame_script_p95_ms ${q(frames, 0.95).toFixed(2)}`);
  console.log(`bundle_gzip_kb ${(gz / 1024).toFixed(1)}`);
} finally {
  await browser.close();
}
