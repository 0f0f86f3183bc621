// The web trainer against a real `tuohy serve --device sim` in Debian's chromium: set up a
// patient, insert the needle with the keyboard (the app's own control path), check the HUD's
// layers and the saline gauge's loss of resistance, end the attempt and read the summary;
// screenshots of the set-up, mid-insertion, the loss of resistance and the summary.
// Run by scripts/test-web, which starts the server and sets TUOHY_URL and SHOTS_DIR.
import assert from "node:assert/strict";
import { mkdirSync } from "node:fs";
import { join } from "node:path";
import { after, before, describe, it } from "node:test";
import { launch, startServer, until } from "./lib.mjs";

const URL = process.env.TUOHY_URL;
const SHOTS = process.env.SHOTS_DIR ?? "/tmp/tuohy-shots";
if (!URL) throw new Error("TUOHY_URL is not set: run scripts/test-web");
mkdirSync(SHOTS, { recursive: true });

const ORDER = ["skin", "fat", "supraspinous_ligament", "interspinous_ligament", "ligamentum_flavum", "epidural_space"];

let browser;
before(async () => {
  browser = await launch();
});
after(async () => {
  await browser?.close();
});

async function page(url = URL) {
  const p = await browser.newPage({ viewport: { width: 1280, height: 720 } });
  const errors = [];
  p.on("pageerror", (e) => errors.push(e.message));
  p.on("console", (m) => m.type() === "error" && errors.push(m.text()));
  await p.goto(url);
  return { p, errors };
}

describe("the web trainer", () => {
  it("sets up a patient, runs an insertion to the loss of resistance, and summarises it", async (t) => {
    const { p, errors } = await page();
    t.after(() => p.close());
    await until(() => p.textContent("#link").then((t) => t === "Connected · controlling"), 5000, "the controlling connection");
    const ids = await p.$$eval("[id]", (es) => es.map((e) => e.id));
    assert.deepEqual(ids.filter((id, i) => ids.indexOf(id) !== i), [], "every id on the page is unique");
    // The set-up's live preview follows the presets.
    await p.click("[data-preset=obese]");
    await until(() => p.textContent("#pv-bmi").then((t) => t.startsWith("45.7")), 3000, "the obese preview (BMI 45.7)");
    const obeseDse = parseFloat(await p.textContent("#pv-dse"));
    await p.click("[data-preset=average]");
    await until(() => p.textContent("#pv-bmi").then((t) => t.startsWith("24.2")), 3000, "the average preview (BMI 24.2)");
    const dse = parseFloat(await p.textContent("#pv-dse"));
    assert.ok(obeseDse > dse + 15, `obese DSE ${obeseDse} mm should be well past average ${dse} mm`);
    assert.equal((await p.$$("#pv-layers tbody tr")).length, 10);
    // A bad measure gets the server's own error.
    await p.fill("#weight", "20");
    await until(() => p.textContent("#pv-error").then((t) => /weight/i.test(t)), 3000, "the preview's error for 20 kg");
    await p.fill("#weight", "70");
    await until(() => p.textContent("#pv-error").then((t) => t === ""), 3000, "the error to clear");
    await p.fill("#trainee", "e2e-resident");
    await p.screenshot({ path: join(SHOTS, "1-setup.png") });

    await p.click("#start");
    await until(() => p.isVisible("#trainer"), 5000, "the trainer screen");
    await until(() => p.textContent("#session-label").then((t) => /Session \d+ · e2e-resident/.test(t)), 5000, "the session label");
    await p.waitForTimeout(300);
    // Button 1: fit the saline syringe.
    await p.keyboard.press("1");
    await until(() => p.textContent("#g-syringe").then((t) => t.startsWith("fitted")), 3000, "the syringe fitted");

    // Advance fast to the interspinous ligament, watching the tissue the HUD names.
    const seen = [];
    const watch = async () => {
      const t = await p.getAttribute("#hud", "data-layer");
      if (t && seen[seen.length - 1] !== t) seen.push(t);
      return t;
    };
    await p.keyboard.down("Shift");
    await p.keyboard.down("w");
    await until(async () => (await watch()) === "interspinous_ligament", 20000, "the interspinous ligament");
    // Slow down, hold the plunger (button 2) and keep advancing, as a clinician does for the loss
    // of resistance.
    await p.keyboard.up("Shift");
    await p.keyboard.down("2");
    await until(() => p.getAttribute("#gauge", "data-state").then((s) => s === "pressing"), 3000, "the gauge to read");
    let ligamentKpa = 0;
    await until(async () => {
      const layer = await watch();
      if (layer === "interspinous_ligament" || layer === "ligamentum_flavum") ligamentKpa = Math.max(ligamentKpa, parseFloat(await p.textContent("#g-value")) || 0);
      if (layer === "interspinous_ligament" && ligamentKpa > 0 && !seen.shot) {
        seen.shot = true;
        await p.screenshot({ path: join(SHOTS, "2-mid-insertion.png") });
      }
      // Stop at the loss of resistance, as the clinician does.
      return layer === "epidural_space" || (await p.getAttribute("#gauge", "data-state")) === "lor";
    }, 30000, "the epidural space");
    await p.keyboard.up("w");
    const gaugeState = await until(() => p.getAttribute("#gauge", "data-state").then((s) => (s === "lor" ? s : null)), 3000, "the gauge's loss of resistance");
    assert.equal(gaugeState, "lor");
    assert.equal(await p.$eval("#g-lor", (e) => getComputedStyle(e).visibility), "visible", "LOSS OF RESISTANCE is shown");
    const epiduralKpa = parseFloat(await p.textContent("#g-value"));
    assert.ok(ligamentKpa >= 14, `the ligaments read ${ligamentKpa} kPa`);
    assert.ok(epiduralKpa <= ligamentKpa / 2, `the epidural space reads ${epiduralKpa} kPa against ${ligamentKpa} kPa in the ligaments`);
    await p.screenshot({ path: join(SHOTS, "3-loss-of-resistance.png") });

    // The HUD's layers, in order, as the server reported entering them.
    for (let i = 0; i < 5; i++) {
      await watch();
      await p.waitForTimeout(50);
    }
    const firsts = seen.filter((l, i) => seen.indexOf(l) === i);
    assert.deepEqual(firsts, ORDER, `the tissue line showed ${seen.join(" > ")}`);
    const passed = await p.$$eval("#h-layers li[data-passed=true]", (lis) => lis.map((li) => [Number(li.dataset.order), li.dataset.layer]).sort((a, b) => a[0] - b[0]).map((x) => x[1]));
    assert.deepEqual(passed, ORDER);
    assert.match(await p.textContent("#h-tissue"), /^Epidural space$/);
    const depth = parseFloat(await p.textContent("#h-depth"));
    assert.ok(Math.abs(depth - dse) < 6, `the HUD's depth ${depth} mm is within the epidural space from ${dse} mm`);
    await p.keyboard.up("2");

    // End the attempt: the summary.
    await p.keyboard.press("Escape");
    await until(() => p.isVisible("#summary"), 5000, "the summary");
    const metrics = await p.textContent("#s-metrics");
    assert.match(metrics, /Loss of resistance\s*at (\d+\.\d) mm/);
    assert.match(metrics, /Dural punctureno/);
    const events = await p.textContent("#s-events");
    assert.match(events, /loss of resistance — Epidural space/);
    await p.screenshot({ path: join(SHOTS, "4-summary.png") });
    // The one failed request is the preview of 20 kg, refused with 422 on purpose.
    assert.deepEqual(errors.filter((e) => !/status of 422/.test(e)), []);
  });

  it("lists the epidural challenge in the summary when the server runs the trainer", async (t) => {
    const { p } = await page();
    t.after(() => p.close());
    await until(() => p.textContent("#link").then((x) => x.startsWith("Connected")), 5000, "a connection");
    await p.fill("#trainee", "e2e-trainer");
    await p.click("#start");
    await until(() => p.isVisible("#trainer"), 5000, "the trainer screen");
    await p.keyboard.down("Shift");
    await p.keyboard.down("w");
    await until(() => p.getAttribute("#hud", "data-layer").then((l) => l === "epidural_space" || l === "dura_mater"), 30000, "the epidural space");
    await p.keyboard.up("w");
    await p.keyboard.up("Shift");
    await p.waitForTimeout(500);
    if ((await p.getAttribute("#hud", "data-trainer")) !== "seen") {
      t.skip("the server sent no trainer messages (issue 6, the trainer, is not in this server yet)");
      console.log("# SKIPPED: the epidural challenge's message and summary need the trainer (issue 6); this server sends no trainer messages");
      await p.keyboard.press("Escape");
      return;
    }
    const toasts = await p.textContent("#toasts");
    assert.match(toasts, /epidural/i, "a challenge message names the epidural space");
    await p.keyboard.press("Escape");
    await until(() => p.isVisible("#summary"), 5000, "the summary");
    const items = await p.$$eval("#s-challenges li", (lis) => lis.map((li) => [li.dataset.status, li.textContent]));
    assert.ok(items.some(([s, name]) => s === "done" && /epidural/i.test(name)), `the summary's challenges: ${JSON.stringify(items)}`);
  });

  it("a second browser follows as a watcher and says so", async (t) => {
    const a = await page();
    t.after(() => a.p.close());
    await until(() => a.p.textContent("#link").then((t) => t === "Connected · controlling"), 5000, "the first controller");
    const b = await page();
    t.after(() => b.p.close());
    await until(() => b.p.textContent("#link").then((t) => t === "Connected · watching"), 8000, "the second as a watcher");
    assert.match(await b.p.textContent("#banner"), /Another client controls the station/);
    await b.p.fill("#trainee", "intruder");
    await b.p.click("#start");
    assert.match(await b.p.textContent("#setup-error"), /another client controls the station/);
  });

  it("says when the station goes away", async (t) => {
    const bin = process.env.TUOHY_BIN;
    const config = process.env.TUOHY_CONFIG;
    const webDir = process.env.TUOHY_WEB_DIR;
    assert.ok(bin && config && webDir, "TUOHY_BIN, TUOHY_CONFIG and TUOHY_WEB_DIR are set by scripts/test-web");
    const server = await startServer({ bin, config, webDir });
    try {
      const { p } = await page(server.url);
      t.after(() => p.close());
      await until(() => p.textContent("#link").then((t) => t === "Connected · controlling"), 5000, "the connection");
      await server.stop();
      await until(() => p.textContent("#banner").then((t) => /^Disconnected: .*Retrying/.test(t)), 5000, "the disconnected banner");
      assert.equal(await p.textContent("#link"), "Not connected");
    } finally {
      await server.stop();
    }
  });
});
