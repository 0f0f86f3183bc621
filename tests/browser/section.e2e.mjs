// The cross-section draws the tissues along the needle's actual path: a paramedian insertion to
// L3-L4 with the keyboard (12 mm left of the midline, 8 mm caudal of the interspace, 8 degrees
// medial, 15 cephalad: 2 mm more cephalad than the model's paramedian test, whose line passes so
// near L4's lamina that 30 of the 81 lines within 1 mm and 1 degree of it meet bone) against a
// real `tuohy serve --device sim`; the section's layers are the gateway's cast of that path (skin,
// fat, fascia, muscle, flavum, epidural space: no supra- or interspinous ligament), the stack's
// before the track; the player draws the same at the session's end. Its screenshot goes to
// SHOTS_DIR and, with TUOHY_FIGURES=1, to docs/figures/section-paramedian.png. At 1280x720 no
// overlay covers another or the section.
// Run by scripts/test-web (TUOHY_URL), or alone with TUOHY_BIN, TUOHY_CONFIG and TUOHY_WEB_DIR
// (it then starts a server of its own).
import assert from "node:assert/strict";
import { copyFileSync, mkdirSync } from "node:fs";
import { dirname, join } from "node:path";
import { fileURLToPath } from "node:url";
import { after, before, describe, it } from "node:test";
import { launch, openPage, overlapping, shownBoxes, startServer, until } from "./lib.mjs";

const SHOTS = process.env.SHOTS_DIR ?? "/tmp/tuohy-shots";
const FIGURES = join(dirname(fileURLToPath(import.meta.url)), "../../docs/figures");
mkdirSync(SHOTS, { recursive: true });

let browser;
let server = null;
let url = process.env.TUOHY_URL;
before(async () => {
  if (!url) {
    const { TUOHY_BIN: bin, TUOHY_CONFIG: config, TUOHY_WEB_DIR: webDir } = process.env;
    assert.ok(bin && config && webDir, "set TUOHY_URL (scripts/test-web does), or TUOHY_BIN, TUOHY_CONFIG and TUOHY_WEB_DIR");
    server = await startServer({ bin, config, webDir });
    url = server.url;
  }
  browser = await launch();
});
after(async () => {
  await browser?.close();
  await server?.stop();
});

/** Holds `key` for `ms` (the stylus moves at its speed meanwhile: 10 mm/s, 10 degrees/s). */
async function hold(p, key, ms) {
  await p.keyboard.down(key);
  await p.waitForTimeout(ms);
  await p.keyboard.up(key);
}

/** A readout's number ("+15.3°", "(4.3, −1.0, 12.0) mm"), the typographic minus read as one. */
const numbers = (text) => (text.replace(/−/g, "-").match(/[-+]?\d+(\.\d+)?/g) ?? []).map(Number);

/**
 * Where the needle's line meets the skin (z = 0) and its angles, from the details panel's tip and
 * direction and the HUD's angles: the stylus's pose as the server has it.
 */
async function pose(p) {
  return p.evaluate(() => {
    const dd = (k) => [...document.querySelectorAll("#dt dt")].find((e) => e.textContent === k).nextElementSibling.textContent;
    return { tip: dd("Tip"), dir: dd("Direction"), vert: document.getElementById("h-vert").textContent, horiz: document.getElementById("h-horiz").textContent };
  }).then((r) => {
    const [tx, ty, tz] = numbers(r.tip);
    const [dx, dy, dz] = numbers(r.dir);
    const k = tz / dz;
    return { x: tx - dx * k, y: ty - dy * k, vertical: numbers(r.vert)[0], horizontal: numbers(r.horiz)[0] };
  });
}

/**
 * Moves the stylus until its pose's `what` is within `tol` of `want`, with `more` and `less`
 * held for as long as the difference needs at `rate` units a second: timed holds alone miss by
 * as much as the machine's load delays a key's release.
 */
async function aim(p, what, want, more, less, rate, tol) {
  for (let i = 0; i < 30; i++) {
    const have = (await pose(p))[what];
    const diff = want - have;
    if (Math.abs(diff) <= tol) return have;
    await hold(p, diff > 0 ? more : less, Math.max(20, Math.min(1500, (Math.abs(diff) / rate) * 900)));
    await p.waitForTimeout(150);
  }
  throw new Error(`the stylus's ${what} did not reach ${want}: ${JSON.stringify(await pose(p))}`);
}

const section = (p) => p.evaluate(() => ({ ...document.getElementById("section").dataset }));

describe("the cross-section", () => {
  it("draws the tissues along a paramedian needle's path, from the gateway's cast", async (t) => {
    // At twice the pixels (the layout is 1280x720's): the section's figure is legible.
    const context = await browser.newContext({ viewport: { width: 1280, height: 720 }, deviceScaleFactor: 2 });
    const { p, errors } = await openPage(context, url);
    t.after(() => context.close());
    await until(() => p.textContent("#link").then((x) => x === "Connected · controlling"), 5000, "the controlling connection");
    await p.click("[data-preset=average]");
    await p.fill("#trainee", "e2e-paramedian");
    await p.selectOption("#approach", "paramedian");
    await p.click("#start");
    await until(() => p.isVisible("#trainer"), 5000, "the trainer screen");
    await until(() => p.textContent("#session-label").then((x) => /Session \d+ · e2e-paramedian/.test(x)), 5000, "the session label");
    // Before the track: the midline stack, as before.
    const stack = await until(() => section(p).then((d) => (d.layersFrom ? d : null)), 3000, "the section's first drawing");
    assert.equal(stack.layersFrom, "stack");
    assert.match(stack.tissues, /supraspinous_ligament interspinous_ligament/);
    // The entry 12 mm to the patient's left (x) and 8 mm caudal of the target interspace (each
    // session's spine lies where its seed put it), the needle 15 degrees cephalad (from 12) and 8
    // medial (towards -x), the tip still above the skin.
    const targetY = parseFloat(await until(() => p.getAttribute("#hud", "data-target-y"), 5000, "the target interspace's place"));
    await aim(p, "vertical", 15, "i", "k", 10, 0.3);
    await aim(p, "horizontal", -8, "l", "j", 10, 0.3);
    await aim(p, "x", 12, "ArrowRight", "ArrowLeft", 10, 0.4);
    await aim(p, "y", targetY - 8, "ArrowUp", "ArrowDown", 10, 0.4);
    const angles = JSON.stringify(await pose(p));
    // In, fast through the skin and the fat, then slower to the epidural space.
    await p.keyboard.down("Shift");
    await p.keyboard.down("w");
    await until(() => p.getAttribute("#hud", "data-layer").then((l) => l === "paraspinal_muscle" || l === "ligamentum_flavum"), 20000, `the paraspinal muscle (pose: ${angles})`);
    await p.keyboard.up("Shift");
    try {
      await until(() => p.getAttribute("#hud", "data-layer").then((l) => l === "epidural_space"), 30000, "the epidural space");
    } catch (e) {
      await p.screenshot({ path: join(SHOTS, "22-section-paramedian-failed.png") });
      throw new Error(`${e.message}; HUD: ${await p.textContent("#hud")}; section: ${JSON.stringify(await section(p))}`);
    }
    await p.keyboard.up("w");
    const d = await until(() => section(p).then((x) => (x.layersFrom === "path" ? x : null)), 3000, "the section drawn from the path");
    const tissues = d.tissues.split(" ");
    assert.deepEqual(tissues.slice(0, 6), ["skin", "fat", "thoracolumbar_fascia", "paraspinal_muscle", "ligamentum_flavum", "epidural_space"], d.tissues);
    assert.ok(!tissues.some((x) => x.includes("spinous")), d.tissues);
    await p.waitForTimeout(300); // the section's next turn
    const shot = join(SHOTS, "22-section-paramedian.png");
    await p.locator("#section").screenshot({ path: shot });
    if (process.env.TUOHY_FIGURES === "1") copyFileSync(shot, join(FIGURES, "section-paramedian.png"));
    await p.screenshot({ path: join(SHOTS, "23-paramedian-1280x720.png") });
    assert.deepEqual(overlapping(await shownBoxes(p, ["cams", "alarm", "toasts", "tools", "keys", "section"])), [], "no overlay covers another or the section at 1280x720");
    await p.keyboard.press("Escape");
    await until(() => p.isVisible("#summary"), 5000, "the summary");
    assert.deepEqual(errors, []);

    // The player draws the recorded path: the session's end, the needle still in.
    const rows = await (await context.request.get(`${url}/api/sessions?limit=20`)).json();
    const row = rows.find((r) => r.trainee === "e2e-paramedian");
    assert.ok(row, "the session in /api/sessions");
    const player = await openPage(context, `${url}/review/sessions/${row.id}`);
    await until(() => player.p.evaluate(() => window.__tuohy?.player?.ready), 10000, "the player's first frame");
    await until(() => player.p.evaluate(() => window.__tuohy.player.loaded === 1), 15000, "the whole recording");
    await player.p.evaluate(() => window.__tuohy.player.seek(window.__tuohy.player.duration - 0.3));
    const played = await until(() => section(player.p).then((x) => (x.layersFrom === "path" ? x : null)), 3000, "the player's section drawn from the recorded path");
    assert.equal(played.tissues, d.tissues, "the player draws the path the trainee's section drew");
    await player.p.locator("#section").screenshot({ path: join(SHOTS, "24-section-paramedian-player.png") });
    assert.deepEqual(player.errors, []);
  });
});
