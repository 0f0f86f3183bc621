// The web trainer against a real `tuohy serve --device sim` in Debian's chromium: set up a
// patient, insert the needle with the keyboard (the app's own control path), check the HUD's
// layers and the saline gauge's loss of resistance, end the attempt and read the summary; a
// needle_insertion session with the server's trainer (tools, bevel, pressure checks, the epidural
// challenge's message, the summary's challenges and metrics); visual aids switched off; the
// spine drawn from the model's bone, from behind and from the side, and the 3D view's overlays
// clear of each other at 1280x720 and 1920x1080.
// Screenshots: set-up, mid-insertion, loss of resistance, summary, and the trainer's; the spine's
// two views also go to docs/figures/ when TUOHY_FIGURES=1.
// Run by scripts/test-web, which starts the server and sets TUOHY_URL and SHOTS_DIR.
import assert from "node:assert/strict";
import { copyFileSync, mkdirSync, writeFileSync } from "node:fs";
import { dirname, join } from "node:path";
import { fileURLToPath } from "node:url";
import { after, before, describe, it } from "node:test";
import { launch, openPage, overlapping, shownBoxes, slideToTarget, startServer, until } from "./lib.mjs";

const URL = process.env.TUOHY_URL;
const SHOTS = process.env.SHOTS_DIR ?? "/tmp/tuohy-shots";
if (!URL) throw new Error("TUOHY_URL is not set: run scripts/test-web");
mkdirSync(SHOTS, { recursive: true });

/** A server without PUT /api/station/trainee yet (docs/review.md) answers the set-up's sign-in 405. */
const STATION_TRAINEE_MISSING = /status of 405/;

const ORDER = ["skin", "fat", "supraspinous_ligament", "interspinous_ligament", "ligamentum_flavum", "epidural_space"];

let browser;
before(async () => {
  browser = await launch();
});
after(async () => {
  await browser?.close();
});

const page = (url = URL) => openPage(browser, url);

const FIGURES = join(dirname(fileURLToPath(import.meta.url)), "../../docs/figures");

/** The 3D view's overlays that are shown, with their boxes (CSS pixels). */
const overlayBoxes = (p) => shownBoxes(p, ["cams", "alarm", "toasts", "tools", "keys"]);

describe("the web trainer", () => {
  it("sets up a patient, runs an insertion to the loss of resistance, and summarises it", async (t) => {
    const { p, errors } = await page();
    t.after(() => p.close());
    await until(() => p.textContent("#link").then((t) => t === "Connected · controlling"), 5000, "the controlling connection");
    const ids = await p.$$eval("[id]", (es) => es.map((e) => e.id));
    assert.deepEqual(ids.filter((id, i) => ids.indexOf(id) !== i), [], "every id on the page is unique");
    // The set-up's live preview follows the presets.
    await p.click("[data-preset=obese]");
    await until(() => p.textContent("#pv-bmi").then((t) => t.startsWith("49.1")), 3000, "the thesis's obese patient (BMI 49.1)");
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
    await until(() => p.getAttribute("#g-syringe", "data-syringe").then((x) => x === "saline"), 3000, "the saline syringe fitted");

    // Advance fast to the interspinous ligament, watching the tissue the HUD names.
    const seen = [];
    const watch = async () => {
      const t = await p.getAttribute("#hud", "data-layer");
      if (t && seen[seen.length - 1] !== t) seen.push(t);
      return t;
    };
    await slideToTarget(p);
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
    // The syringe's own line: saline gone out of the barrel through the needle, the plunger in.
    const line = await p.textContent("#g-syringe");
    const m = /^saline (\d+\.\d) mL · plunger (\d+\.\d) mm, (\d+\.\d) N$/.exec(line);
    assert.ok(m, `the syringe's line: ${line}`);
    assert.ok(parseFloat(m[1]) < 4 && parseFloat(m[2]) > 0.5, `the plunger went in as the space took saline: ${line}`);
    await p.screenshot({ path: join(SHOTS, "3-loss-of-resistance.png") });
    // The 3D view draws in its worker (OffscreenCanvas), and the worker has drawn the insertion.
    assert.equal(await p.getAttribute("#scene", "data-draws-in"), "worker");
    assert.equal(await p.isVisible("#no3d"), false, "no '3D view not available' message");
    const drawn = await p.evaluate(() => window.__tuohy.scene.drawn);
    assert.ok(drawn >= 10, `the worker drew ${drawn} frames of the insertion`);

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
    await until(() => p.$("#s-challenges li[data-status]"), 5000, "the trainer's summary");
    const metrics = await p.textContent("#s-metrics");
    assert.match(metrics, /Time to the epidural space\d+\.\d s/);
    assert.match(metrics, /Dural punctureno/);
    const events = await p.textContent("#s-events");
    assert.match(events, /loss of resistance — Epidural space/);
    await p.screenshot({ path: join(SHOTS, "4-summary.png") });
    // The one failed request is the preview of 20 kg, refused with 422 on purpose (and, until the
    // server has PUT /api/station/trainee, the set-up's sign-in at the station: 405, tolerated).
    assert.deepEqual(errors.filter((e) => !/status of 422/.test(e) && !STATION_TRAINEE_MISSING.test(e)), []);
  });

  it("runs a needle_insertion session with the trainer: challenges, the epidural space's, and the summary", async (t) => {
    const { p, errors } = await page();
    t.after(() => p.close());
    await until(() => p.textContent("#link").then((x) => x === "Connected · controlling"), 5000, "the controlling connection");
    // Every toast the page shows, as it shows it (they fade after a few seconds).
    await p.evaluate(() => {
      window.__toasts = [];
      new MutationObserver((ms) => {
        for (const m of ms) for (const n of m.addedNodes) window.__toasts.push([n.dataset?.tone ?? "", n.textContent ?? ""]);
      }).observe(document.getElementById("toasts"), { childList: true });
    });
    await p.fill("#trainee", "e2e-trainer");
    await p.selectOption("#mode", "needle_insertion");
    await p.click("#start");
    await until(() => p.isVisible("#trainer"), 5000, "the trainer screen");
    await until(() => p.textContent("#session-label").then((x) => /Session \d+ · e2e-trainer · Epidural needle insertion/.test(x)), 5000, "the session label");
    // The HUD's step and next challenge come from the server's trainer state.
    await until(() => p.getAttribute("#hud", "data-trainer").then((x) => x === "seen"), 5000, "the trainer's first state");
    assert.equal(await p.textContent("#h-step"), "Epidural needle insertion");
    assert.match(await p.textContent("#h-next"), /\(\+\d+\)$/, "the next challenge with its points");
    assert.equal(await p.textContent("#h-tool"), "Tuohy needle");

    // A tool by its key goes to the server and back.
    await p.keyboard.press("6");
    await until(() => p.textContent("#h-tool").then((x) => x === "Palpation (fingers)"), 3000, "palpation in hand");
    assert.equal(await p.getAttribute("#tools [data-tool=palpation]", "aria-pressed"), "true");
    await p.keyboard.press("3");
    await until(() => p.textContent("#h-tool").then((x) => x === "Tuohy needle"), 3000, "the Tuohy back in hand");
    // The bevel turns by E (the server's state shows it with its next event: see below).
    const bevel0 = parseFloat(await p.textContent("#h-bevel"));
    await p.keyboard.press("e");

    // Fit the syringe, advance, and check the pressure in each layer (intermittent probing), as a
    // clinician does, until the loss of resistance.
    // (The station keeps the syringe from the attempt before: 1 toggles it, so fit it only if off.)
    await p.waitForTimeout(300);
    if ((await p.getAttribute("#g-syringe", "data-syringe")) !== "saline") await p.keyboard.press("1");
    await until(() => p.getAttribute("#g-syringe", "data-syringe").then((x) => x === "saline"), 3000, "the saline syringe fitted");
    const layer = () => p.getAttribute("#hud", "data-layer");
    const check = async () => {
      await p.keyboard.down("2");
      await until(() => p.getAttribute("#gauge", "data-state").then((x) => x !== "idle"), 3000, "the gauge to read");
      // Held about a second (the trainer asks for half a second at least).
      await p.waitForTimeout(900);
      await p.keyboard.up("2");
    };
    const checked = new Set();
    let shot = false;
    await slideToTarget(p);
    await p.keyboard.down("w");
    await until(async () => {
      const l = await layer();
      if (l && l !== "skin" && l !== "fat" && !checked.has(l)) {
        checked.add(l);
        // A little further in (about a millimetre), so the check is well inside the layer.
        if (l !== "epidural_space") await p.waitForTimeout(250);
        await p.keyboard.up("w");
        await p.waitForTimeout(100);
        await check();
        if (l === "interspinous_ligament" && !shot) {
          shot = true;
          await p.screenshot({ path: join(SHOTS, "5-trainer-mid-insertion.png") });
        }
        if (l !== "epidural_space") await p.keyboard.down("w");
      }
      return l === "epidural_space";
    }, 60000, "the epidural space");
    await p.keyboard.up("w");
    // The epidural challenge: the server's event, shown as a toast with its points.
    const toasts = await until(async () => {
      const ts = await p.evaluate(() => window.__toasts);
      return ts.some(([tone, text]) => tone === "ok" && /^✓ .*epidural space.* \+\d+/i.test(text)) ? ts : null;
    }, 5000, "the epidural challenge's toast");
    console.log(`# toasts: ${toasts.map(([, x]) => x).join(" | ")}`);
    assert.ok(Number((await p.textContent("#h-score")).replace(/,/g, "")) > 0, "the score grew");
    const bevel = parseFloat(await p.textContent("#h-bevel"));
    assert.ok(Math.abs(((bevel - bevel0 - 90 + 540) % 360) - 180) < 1, `the bevel turned 90° from ${bevel0}° to ${bevel}°`);
    await p.screenshot({ path: join(SHOTS, "6-trainer-epidural.png") });

    await p.keyboard.press("Escape");
    await until(() => p.isVisible("#summary"), 5000, "the summary");
    await until(() => p.$("#s-challenges li[data-status]"), 5000, "the trainer's summary");
    const items = await p.$$eval("#s-challenges li", (lis) => lis.map((li) => [li.dataset.status, li.dataset.challenge, li.textContent]));
    assert.ok(items.some(([s, id, text]) => s === "done" && id === "achieve_epidural_space" && /\(\+\d+\)/.test(text)), `the summary's challenges: ${JSON.stringify(items)}`);
    const metrics = await p.textContent("#s-metrics");
    const checks = Number(/Pressure checks(\d+)/.exec(metrics)?.[1]);
    assert.ok(checks >= 3, `pressure checks in the summary: ${metrics}`);
    // Each check (up to twelve) a row of its own in the table across the card.
    const rows = await p.$$eval("#s-checks tbody tr", (trs) => trs.map((tr) => [...tr.cells].map((c) => c.textContent)));
    assert.equal(rows.length, Math.min(checks, 12), `the checks' table: ${JSON.stringify(rows)}`);
    assert.ok(rows.every((r, i) => r[0] === String(i + 1) && /^\d+\.\d s$/.test(r[1]) && /at a stop|advancing/.test(r[3])), `the checks' rows: ${JSON.stringify(rows)}`);
    assert.match(metrics, /Time to the epidural space\d+\.\d s/);
    assert.match(metrics, /Dural punctureno/);
    assert.match(await p.textContent("#s-calc"), /points × \d\.\d\d = /);
    assert.match(await p.textContent("#s-aids"), /Visual aids on: depth readout, tissue layers drawn, angle readout, force readout and plot/);
    assert.notEqual(await p.textContent("#s-score"), "—");
    await p.screenshot({ path: join(SHOTS, "7-trainer-summary.png") });
    await p.locator("#s-checks-box").scrollIntoViewIfNeeded();
    await p.screenshot({ path: join(SHOTS, "7b-trainer-summary-checks.png") });
    assert.deepEqual(errors.filter((e) => !STATION_TRAINEE_MISSING.test(e)), []);
  });

  it("fixes the tissue sliders for a scored attempt and frees them for a practice one", async (t) => {
    const { p, errors } = await page();
    t.after(() => p.close());
    await until(() => p.textContent("#link").then((x) => x === "Connected · controlling"), 5000, "the controlling connection");
    const slider = '[data-influence="stiffness"]';
    const attempt = async (practice) => {
      await p.fill("#trainee", "e2e-sliders");
      await p.selectOption("#mode", "needle_insertion");
      await p.setChecked("#practice", practice);
      await p.click("#start");
      // A running session's label (the last one's says "(ended)" until the status line's redraw).
      await until(() => p.textContent("#session-label").then((x) => /Session \d+ · e2e-sliders · [^(]*$/.test(x)), 5000, "the session label");
    };
    await attempt(false);
    await p.click("#props summary");
    assert.equal(await p.$eval(slider, (i) => i.disabled), true, "a scored attempt's sliders are disabled");
    assert.match(await p.textContent("#props-note"), /Fixed during a scored attempt/);
    assert.doesNotMatch(await p.textContent("#session-label"), /practice/);
    await p.click("#end");
    await until(() => p.isVisible("#summary"), 8000, "the summary");
    await p.click("#again");
    await until(() => p.isVisible("#setup"), 5000, "the set-up");
    await attempt(true);
    assert.match(await p.textContent("#session-label"), /· practice/);
    assert.equal(await p.$eval(slider, (i) => i.disabled), false, "a practice attempt's sliders move");
    assert.equal(await p.isVisible("#props-note"), false);
    await p.screenshot({ path: join(SHOTS, "7c-practice-sliders.png") });
    assert.deepEqual(errors.filter((e) => !STATION_TRAINEE_MISSING.test(e)), []);
  });

  it("hides what a visual aid switched off hides, and the summary says which were on", async (t) => {
    const { p } = await page();
    t.after(() => p.close());
    await until(() => p.textContent("#link").then((x) => x === "Connected · controlling"), 5000, "the controlling connection");
    await p.fill("#trainee", "e2e-no-aids");
    await p.uncheck("#aid-depth");
    await p.uncheck("#aid-force");
    await p.uncheck("#aid-angles");
    await p.click("#start");
    await until(() => p.isVisible("#trainer"), 5000, "the trainer screen");
    await p.keyboard.down("w");
    await until(() => p.getAttribute("#hud", "data-layer").then((l) => l === "fat"), 20000, "the fat");
    // On a little further, clear of the skin's edge, so the tip stays in a layer once the key is up.
    await p.waitForTimeout(400);
    await p.keyboard.up("w");
    for (const id of ["#h-depth", "#h-force", "#h-vert", "#h-horiz"]) assert.equal(await p.textContent(id), "off (aid)", id);
    assert.equal(await p.isVisible("#p-force"), false, "the force plot is hidden");
    assert.equal(await p.isVisible("#p-force-off"), true);
    // The layers aid is still on: the tissue's name shows (on the HUD's next refresh).
    await until(
      () => p.textContent("#h-tissue").then((x) => /^(Subcutaneous fat|Supraspinous ligament|Interspinous ligament)$/.test(x)),
      3000,
      "the tissue's name, the layers aid being on",
    );
    await p.screenshot({ path: join(SHOTS, "8-aids-off.png") });
    await p.keyboard.press("Escape");
    await until(() => p.textContent("#s-aids").then((x) => x.startsWith("Visual aids on:")), 5000, "the summary's aids");
    assert.match(await p.textContent("#s-aids"), /^Visual aids on: tissue layers drawn \(/);
  });

  it("draws the model's spine, seen from behind and from the side, with no overlay over another", async (t) => {
    const { p, errors } = await page();
    t.after(() => p.close());
    await until(() => p.textContent("#link").then((x) => x === "Connected · controlling"), 5000, "the controlling connection");
    // Before a session there is no bone from the model: the procedural spine stands in.
    const before = await until(() => p.evaluate(() => window.__tuohy.scene.built), 5000, "the scene's first build");
    assert.deepEqual(before, { source: "procedural", pieces: 0, meshes: 3, labels: ["L1", "L2", "L3", "L4", "L5"] });
    // Nor a back from a session's anatomy: the back is flat, no crests.
    assert.deepEqual(await p.evaluate(() => window.__tuohy.scene.back), { crests: false, crest_raise_mm: 0 });
    await p.fill("#trainee", "e2e-spine");
    await p.click("#start");
    await until(() => p.isVisible("#trainer"), 5000, "the trainer screen");
    // The scene is built from the session's bone pieces: 8 per lumbar vertebra (spinous process,
    // two laminae, two pedicles, two transverse processes, the body), two articular processes per
    // interspace (5) and the sacrum's two; merged into one mesh per material (bone, L3 and L4, discs).
    const built = await until(() => p.evaluate(() => (window.__tuohy.scene.built?.source === "bones" ? window.__tuohy.scene.built : null)), 5000, "the spine built from the model's bone");
    assert.equal(built.pieces, 5 * 8 + 5 * 2 + 2, JSON.stringify(built));
    assert.equal(built.meshes, 3);
    assert.deepEqual(built.labels, ["L1", "L2", "L3", "L4", "L5"]);
    // The back is raised over the iliac crests as palpation feels them: near a crest's top the
    // skin stands several millimetres out (10 mm over the scale factor: about 8 for this patient).
    const back = await until(() => p.evaluate(() => (window.__tuohy.scene.back?.crests ? window.__tuohy.scene.back : null)), 5000, "the back built with the crests");
    assert.ok(back.crest_raise_mm > 4, `the skin near a crest's top is raised ${back.crest_raise_mm} mm`);

    // The overlays: four long toasts (the most the page keeps) and the alarm shown at once.
    await p.evaluate(() => {
      const host = document.getElementById("toasts");
      for (let i = 0; i < 4; i++) {
        const d = document.createElement("div");
        d.className = "toast";
        d.dataset.tone = "ok";
        d.textContent = `✓ Reach the epidural space with the loss of resistance, step ${i + 1} +100`;
        host.append(d);
      }
      const alarm = document.getElementById("alarm");
      alarm.textContent = "Dural puncture: withdraw the needle";
      alarm.hidden = false;
    });
    for (const [w, h] of [[1280, 720], [1920, 1080]]) {
      await p.setViewportSize({ width: w, height: h });
      await p.waitForTimeout(100);
      const boxes = await overlayBoxes(p);
      assert.deepEqual(boxes.map((b) => b.id), ["cams", "alarm", "toasts", "tools", "keys"], `at ${w}x${h}`);
      assert.deepEqual(overlapping(boxes), [], `at ${w}x${h}: ${JSON.stringify(boxes)}`);
      // All four toasts fit in theirs, and everything is in the 3D view.
      const clipped = await p.$$eval("#toasts .toast", (ts) => {
        const r = document.getElementById("toasts").getBoundingClientRect();
        return ts.filter((t) => t.getBoundingClientRect().bottom > r.bottom + 0.5).length;
      });
      assert.equal(clipped, 0, `toasts cut off at ${w}x${h}`);
      const stage = await p.$eval("#stage", (e) => e.getBoundingClientRect().toJSON());
      for (const b of boxes) assert.ok(b.x >= stage.x && b.y >= stage.y && b.x + b.w <= stage.x + stage.width + 0.5 && b.y + b.h <= stage.y + stage.height + 0.5, `${b.id} is outside the 3D view at ${w}x${h}`);
      if (w === 1280) await p.screenshot({ path: join(SHOTS, "13-overlays-1280x720.png") });
    }
    await p.evaluate(() => {
      document.getElementById("toasts").replaceChildren();
      document.getElementById("alarm").hidden = true;
    });
    await p.setViewportSize({ width: 1280, height: 720 });

    // From behind (the trainee's view) and from the side (lateral, further away), zoomed in by a
    // turn of the wheel (the orbit's dolly), the overlays hidden for the picture. On a software rasteriser the
    // view draws at half its pixels, so the picture is taken at 2560x1440 and halved: the 3D
    // view's own resolution, about 1130 x 580.
    await p.setViewportSize({ width: 2560, height: 1440 });
    const view = async (cam, file, wheel) => {
      await p.click(`[data-cam=${cam}]`);
      const box = await p.$eval("#scene", (e) => e.getBoundingClientRect().toJSON());
      await p.mouse.move(box.x + box.width / 2, box.y + box.height / 2);
      await p.mouse.wheel(0, -wheel);
      await p.evaluate(() => (document.getElementById("overlays").style.visibility = "hidden"));
      // The frame loop asks for the zoomed frame, the worker draws it (slowly, on a software
      // rasteriser), the compositor shows it: the picture once two taken 400 ms apart agree.
      await p.waitForTimeout(600);
      let full = null;
      for (let i = 0; i < 15; i++) {
        await p.evaluate(() => window.__tuohy.scene.whenDrawn());
        const shot = await p.locator("#scene").screenshot();
        if (full && shot.equals(full)) break;
        full = shot;
        await p.waitForTimeout(400);
      }
      await p.evaluate(() => (document.getElementById("overlays").style.visibility = ""));
      const half = await p.evaluate(async (b64) => {
        const img = new Image();
        img.src = `data:image/png;base64,${b64}`;
        await img.decode();
        const c = Object.assign(document.createElement("canvas"), { width: Math.round(img.width / 2), height: Math.round(img.height / 2) });
        const g = c.getContext("2d");
        g.imageSmoothingQuality = "high";
        g.drawImage(img, 0, 0, c.width, c.height);
        return c.toDataURL("image/png").split(",")[1];
      }, full.toString("base64"));
      const path = join(SHOTS, file);
      writeFileSync(path, Buffer.from(half, "base64"));
      if (process.env.TUOHY_FIGURES === "1") copyFileSync(path, join(FIGURES, file));
    };
    await view("trainee", "spine-behind.png", 150);
    await view("lateral", "spine-side.png", 900);
    assert.deepEqual(errors.filter((e) => !STATION_TRAINEE_MISSING.test(e)), []);
  });

  it("draws an air syringe compressed under the thumb in a ligament, and given back when let go", async (t) => {
    const { p, errors } = await page();
    t.after(() => p.close());
    await until(() => p.textContent("#link").then((x) => x === "Connected · controlling"), 5000, "the controlling connection");
    await p.fill("#trainee", "e2e-air");
    await p.click("#start");
    await until(() => p.isVisible("#trainer"), 5000, "the trainer screen");
    await p.waitForTimeout(300);
    // Off with any syringe left on, then 9: a full syringe of air.
    if ((await p.getAttribute("#g-syringe", "data-syringe")) !== "off") await p.keyboard.press("1");
    await until(() => p.getAttribute("#g-syringe", "data-syringe").then((x) => x === "off"), 3000, "no syringe");
    await p.keyboard.press("9");
    await until(() => p.getAttribute("#g-syringe", "data-syringe").then((x) => x === "air"), 3000, "the air syringe fitted");
    await slideToTarget(p);
    await p.keyboard.down("Shift");
    await p.keyboard.down("w");
    await until(() => p.getAttribute("#hud", "data-layer").then((l) => l === "interspinous_ligament"), 20000, "the interspinous ligament");
    await p.keyboard.up("w");
    await p.keyboard.up("Shift");
    const line = () => p.textContent("#g-syringe");
    const read = (x) => /^air (\d+\.\d) mL · (?:plunger (\d+\.\d) mm, (\d+\.\d) N|hold 2 to press)$/.exec(x);
    // Held a second: the air compresses (the plunger goes in, nothing much leaves a ligament).
    await p.keyboard.down("2");
    await p.waitForTimeout(1000);
    const pressed = read(await line());
    assert.ok(pressed && pressed[2] !== undefined, `the pressed line: ${await line()}`);
    assert.ok(parseFloat(pressed[2]) > 3 && parseFloat(pressed[1]) < 3.5 && parseFloat(pressed[3]) > 5, `air under the thumb: ${pressed[0]}`);
    await p.click("[data-cam=lateral]");
    await p.waitForTimeout(600);
    await p.evaluate(() => window.__tuohy.scene.whenDrawn());
    await p.screenshot({ path: join(SHOTS, "25-air-syringe-pressed.png") });
    // Let go: the air gives the plunger back.
    await p.keyboard.up("2");
    await until(async () => {
      const m = read(await line());
      return m && m[2] === undefined && parseFloat(m[1]) > 3.8;
    }, 3000, "the air to give the plunger back");
    assert.deepEqual(errors.filter((e) => !STATION_TRAINEE_MISSING.test(e)), []);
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
    // (The set-up signs the trainee in at the station first: the answer comes after a request.)
    await until(() => b.p.textContent("#setup-error").then((x) => /another client controls the station/.test(x)), 3000, "the watcher's refusal");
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
