// The player against a real `tuohy serve --device sim` in Debian's chromium: record a short
// scripted insertion with the trainer's keys (to the loss of resistance, the plunger held), open
// its player at /review/sessions/{id}, seek by the timeline's loss-of-resistance mark and check
// the HUD shows the epidural space, step by a sample, play at 4x, copy the link, and open the
// link with a ghost. Screenshots 9-12 in SHOTS_DIR. Run by scripts/test-web after trainer.e2e.mjs.
import assert from "node:assert/strict";
import { mkdirSync } from "node:fs";
import { join } from "node:path";
import { after, before, describe, it } from "node:test";
import { insertToLossOfResistance, launch, openPage, until } from "./lib.mjs";

const URL = process.env.TUOHY_URL;
const SHOTS = process.env.SHOTS_DIR ?? "/tmp/tuohy-shots";
if (!URL) throw new Error("TUOHY_URL is not set: run scripts/test-web");
mkdirSync(SHOTS, { recursive: true });

let browser;
/** One context for the test's pages: the station's trainee cookie (docs/review.md) is shared. */
let ctx;
before(async () => {
  browser = await launch();
  ctx = await browser.newContext({ viewport: { width: 1280, height: 720 } });
});
after(async () => {
  await browser?.close();
});

const page = (url) => openPage(ctx, url);

/** GET a JSON API path as the test's pages would (with their cookies). */
async function api(path) {
  const r = await ctx.request.get(`${URL}${path}`);
  assert.ok(r.ok(), `${path}: ${r.status()}`);
  return r.json();
}

/** An insertion with the keys, to the loss of resistance; returns the session's id. */
async function recordInsertion(trainee) {
  const { p } = await page(URL);
  try {
    await until(() => p.textContent("#link").then((t) => t === "Connected · controlling"), 8000, "the controlling connection");
    await p.fill("#trainee", trainee);
    await p.click("#start");
    await until(() => p.isVisible("#trainer"), 5000, "the trainer screen");
    await p.waitForTimeout(300);
    await insertToLossOfResistance(p);
    await p.keyboard.press("Escape");
    await until(() => p.isVisible("#summary"), 5000, "the summary");
  } finally {
    await p.close();
  }
  const rows = await api("/api/sessions?limit=20");
  const row = rows.find((r) => r.trainee === trainee);
  assert.ok(row, `a session of ${trainee} in /api/sessions`);
  await until(async () => (await api(`/api/sessions/${row.id}`)).session.outcome !== "running", 5000, "the session stored as ended");
  return row.id;
}

describe("the player", () => {
  let id;
  it("plays a recorded insertion: the loss of resistance by its mark, steps, 4x, the link, a ghost", async (t) => {
    id = await recordInsertion("e2e-playback");
    const { p, errors } = await page(`${URL}/review/sessions/${id}`);
    t.after(() => p.close());
    const first = await until(() => p.evaluate(() => window.__tuohy?.player?.ready), 10000, "the player's first frame");
    console.log(`# first frame at ${first.toFixed(0)} ms after navigation`);
    assert.equal(await p.isVisible("#player"), true);
    assert.equal(await p.isVisible("#tools"), false, "no station controls in the player");
    assert.match(await p.textContent("#session-label"), new RegExp(`Session ${id} · e2e-playback · .* · recorded`));
    const duration = await p.evaluate(() => window.__tuohy.player.duration);
    assert.ok(duration > 2, `the recording lasts ${duration} s`);
    await until(() => p.evaluate(() => window.__tuohy.player.loaded === 1), 10000, "the whole recording");
    await p.screenshot({ path: join(SHOTS, "9-player.png") });

    // The timeline marks the loss of resistance; a click there shows the epidural space.
    await until(() => p.$("#tl-marks .mark[data-kind=loss_of_resistance]"), 5000, "the loss of resistance on the timeline");
    // The pressure checks are marked from the samples, as their chunks load (after the events).
    let kinds = [];
    await until(async () => {
      kinds = await p.$$eval("#tl-marks .mark", (ms) => [...new Set(ms.map((m) => m.dataset.kind))]);
      return kinds.includes("puncture") && kinds.includes("pressure_check");
    }, 10000, "punctures and pressure checks on the timeline").catch((e) => assert.fail(`${e.message}; marks: ${kinds.join(", ")}`));
    // By its selector, not a handle: the marks are redrawn as the recording loads.
    await p.locator("#tl-marks .mark[data-kind=loss_of_resistance]").first().click();
    await until(() => p.getAttribute("#hud", "data-layer").then((l) => l === "epidural_space"), 3000, "the HUD at the epidural space");
    assert.equal(await p.textContent("#h-tissue"), "Epidural space");
    const passed = await p.$$eval("#h-layers li[data-passed=true]", (lis) => lis.map((li) => li.dataset.layer));
    assert.ok(passed.includes("ligamentum_flavum"), `layers passed: ${passed}`);
    const lorT = await p.evaluate(() => window.__tuohy.player.t);
    await p.screenshot({ path: join(SHOTS, "10-player-loss-of-resistance.png") });

    // One sample on: a millisecond later.
    await p.click("#pl-sample-fwd");
    await until(() => p.evaluate((t0) => Math.abs(window.__tuohy.player.t - t0 - 0.001) < 0.0006, lorT), 2000, "one sample on");

    // Play at 4x from the start.
    await p.evaluate(() => window.__tuohy.player.seek(0));
    await p.selectOption("#pl-speed", "4");
    const wall0 = Date.now();
    await p.click("#pl-play");
    await p.waitForTimeout(1000);
    await p.screenshot({ path: join(SHOTS, "11-player-4x.png") });
    const tPlayed = await p.evaluate(() => window.__tuohy.player.t);
    const wall = (Date.now() - wall0) / 1000;
    await p.click("#pl-play");
    assert.ok(tPlayed >= Math.min(duration, 2.5 * wall) && tPlayed <= 4.5 * wall + 0.2, `${tPlayed.toFixed(2)} s played in ${wall.toFixed(2)} s at 4x`);

    // The link to this moment.
    await p.evaluate(() => window.__tuohy.player.seek(1.5));
    await p.click("#pl-copy");
    await until(() => p.textContent("#pl-status").then((s) => /\/review\/sessions\/\d+\?t=1\.500/.test(s)), 2000, "the copied link");
    assert.deepEqual(errors, []);
  });

  it("opens a share link at its time, with a ghost", async (t) => {
    assert.ok(id, "the first test recorded a session");
    const lor = await api(`/api/sessions/${id}`);
    assert.ok(lor.events.some((e) => e.kind === "loss_of_resistance"), "the stored events have the loss of resistance");
    const { p, errors } = await page(`${URL}/review/sessions/${id}?ghost=${id}`);
    t.after(() => p.close());
    await until(() => p.evaluate(() => window.__tuohy?.player?.ready), 10000, "the player's first frame");
    await until(() => p.textContent("#pl-status").then((s) => s.startsWith("Ghost: session")), 10000, "the ghost");
    const tLor = await p.$eval("#tl-marks .mark[data-kind=loss_of_resistance]", (m) => Number(/at ([\d.]+) s/.exec(m.title)[1]));
    await p.goto(`${URL}/review/sessions/${id}?t=${tLor + 0.05}&ghost=${id}`);
    await until(() => p.evaluate(() => window.__tuohy?.player?.ready), 10000, "the share link's first frame");
    await until(() => p.getAttribute("#hud", "data-layer").then((l) => l === "epidural_space"), 5000, "the share link at the epidural space");
    await until(() => p.textContent("#pl-status").then((s) => s.startsWith("Ghost: session")), 10000, "the ghost");
    await p.screenshot({ path: join(SHOTS, "12-player-share-link-ghost.png") });
    assert.deepEqual(errors, []);
  });
});
