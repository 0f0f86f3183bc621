// The review pages served by the hub (docs/hub.md, "Review on the hub"), against real parts: a
// `tuohy hub` on a PostgreSQL cluster of its own (scripts/postgres), recordings in a folder, and a
// `tuohy serve --device sim` station enrolled with it, whose real attempts reach the hub by its
// outbox: trainee ann (Year 1) inserts to the loss of resistance, bob (Year 1) makes a short
// attempt, cid (Year 2) another. Then, in Debian's chromium: an instructor of Year 1 on the hub
// (`tuohy hub instructor`, `grant`) signs in, sees the board with ann and bob and not cid, ann's
// page with her CUSUM, the cohort's export, the sessions list, ann's recording from the hub's
// object store at the loss of resistance, comments and rates it; the roster says it is the
// station's. Then it watches a running attempt of ann's through the hub, read-only, as the
// station relays it. Screenshots 30-35. Run by scripts/test-web (TUOHY_BIN, TUOHY_CONFIG, TUOHY_WEB_DIR).
import assert from "node:assert/strict";
import { mkdirSync } from "node:fs";
import { join } from "node:path";
import { after, before, describe, it } from "node:test";
import { insertToLossOfResistance, launch, openPage, slideToTarget, startAttempt, startHub, startPostgres, startServer, until } from "./lib.mjs";

const SHOTS = process.env.SHOTS_DIR ?? "/tmp/tuohy-shots";
mkdirSync(SHOTS, { recursive: true });
const PASSWORD = "correct horse battery";

let pg;
let hub;
let station;
let browser;
let context;

before(async () => {
  const bin = process.env.TUOHY_BIN;
  const config = process.env.TUOHY_CONFIG;
  const webDir = process.env.TUOHY_WEB_DIR;
  assert.ok(bin && config && webDir, "TUOHY_BIN, TUOHY_CONFIG and TUOHY_WEB_DIR are set by scripts/test-web");
  pg = startPostgres();
  hub = await startHub({ bin, webDir, database: pg.url });
  const token = hub.command(["enrol", "--site", "St Elsewhere", "--station", "sim-1"]).trim();
  hub.command(["instructor", "--name", "ines"], `${PASSWORD}\n`);
  hub.command(["grant", "--instructor", "ines", "--cohort", "Year 1"]);
  // The station's own instructor adds its cohorts to its roster.
  station = await startServer({ bin, config, webDir, hub: { url: hub.url, token }, instructors: [{ name: "ida", cohorts: ["Year 1", "Year 2"], password: PASSWORD }] });
  browser = await launch();
  context = await browser.newContext({ viewport: { width: 1280, height: 720 } });

  const { p } = await openPage(context, station.url);
  try {
    await until(() => p.textContent("#link").then((t) => t === "Connected · controlling"), 8000, "the controlling connection");
    const start = (name, cohort) => startAttempt(p, name, cohort);
    for (const [name, cohort] of [
      ["bob", "Year 1"],
      ["cid", "Year 2"],
    ]) {
      await start(name, cohort);
      await p.waitForTimeout(500);
      await p.keyboard.press("Escape");
      await until(() => p.isVisible("#summary"), 8000, `${name}'s summary`);
      await p.click("#again");
    }
    await start("ann", "Year 1");
    await p.waitForTimeout(300);
    await insertToLossOfResistance(p);
    await p.keyboard.press("Escape");
    await until(() => p.isVisible("#summary"), 8000, "ann's summary");
  } finally {
    await p.close();
  }
});

after(async () => {
  await browser?.close();
  await station?.stop();
  await hub?.stop();
  pg?.stop();
});

/** The attempts the hub holds for the instructor (signed in with `context`'s cookie). */
async function onHub() {
  const r = await context.request.get(`${hub.url}/api/sessions`);
  return r.ok() ? r.json() : [];
}

describe("review on the hub", () => {
  it("shows an instructor of Year 1 the station's attempts: board, trainee, export, player, comment, rating", async (t) => {
    const { p, errors } = await openPage(context, `${hub.url}/`);
    t.after(() => p.close());
    p.setDefaultTimeout(8000);
    await until(() => p.url().includes("/review/sign-in"), 5000, "the hub's sign-in page");
    await p.fill("#si-name", "ines");
    await p.fill("#si-password", PASSWORD);
    await p.click("#si-submit");
    await until(() => p.url().includes("/review") && !p.url().includes("sign-in"), 5000, "signed in");
    // The station sends each ended attempt with its recording; ann's, the last, within seconds.
    let listed = [];
    await until(async () => {
      listed = await onHub();
      const ann = listed.find((s) => s.trainee === "ann");
      return ann && (await context.request.get(`${hub.url}/api/sessions/${ann.id}/recording`, { headers: { Range: "bytes=0-7" } })).status() === 206;
    }, 30000, "ann's attempt and recording on the hub");
    assert.deepEqual(listed.map((s) => s.trainee).sort(), ["ann", "bob"], "Year 1's attempts, not cid's (Year 2)");
    const ann = listed.find((s) => s.trainee === "ann");

    // The board of Year 1, as on a station: ann and bob, each with a title.
    await p.goto(`${hub.url}/review?mode=needle_insertion`);
    await until(() => p.textContent("#rv-board").then((x) => /ann/.test(x) && /bob/.test(x)), 8000, "ann and bob on the board");
    assert.doesNotMatch(await p.textContent("#rv-board"), /cid/);
    // The hub's bar: no trainer to go to, and its live watching.
    await until(() => p.$("#sign-out"), 5000, "the sign-out in the bar");
    assert.deepEqual(await p.$$eval("#nav a", (a) => a.map((x) => x.getAttribute("href"))), ["/review", "/review/sessions", "/review/live"]);
    await p.screenshot({ path: join(SHOTS, "30-hub-board.png") });

    // The cohort's study export from the hub.
    const csvHref = await p.getAttribute("#rv-export a[data-format='csv']", "href");
    const csv = await p.evaluate(async (href) => {
      const r = await fetch(href, { credentials: "same-origin" });
      return { status: r.status, text: await r.text() };
    }, csvHref);
    assert.equal(csv.status, 200, csv.text);
    const lines = csv.text.trim().split("\r\n");
    assert.ok(lines[0].startsWith("session_id,trainee_id,trainee_name,"), lines[0]);
    assert.ok(lines.some((l) => l.includes(",ann,")), csv.text);
    assert.ok(!lines.some((l) => l.includes(",cid,")), csv.text);
    // With the patient and options the station sent: ann's preset, weight and gauge are there.
    const header = lines[0].split(",");
    const annRow = lines.find((l) => l.includes(",ann,")).split(",");
    for (const column of ["patient_preset", "weight_kg", "gauge", "interspace"]) assert.notEqual(annRow[header.indexOf(column)], "", `${column} in ${lines[0]}`);

    // ann's page: her attempt and the CUSUM curve; the roster is the station's, in words.
    await p.click("#rv-board a[href^='/review/trainees/']:text('ann')");
    await until(() => p.textContent("#rv-verdict").then((x) => x.length > 0), 8000, "ann's page");
    assert.equal(await p.$$eval("#rv-cusum canvas", (c) => c.length), 1, "the CUSUM curve");
    assert.equal(await p.$$eval("#rv-attempts tr", (trs) => trs.length), 2, "a header and ann's one attempt");
    await until(() => p.textContent("#rv-place-said").then((x) => /Rosters are kept at each station/.test(x)), 5000, "the roster's note");
    assert.equal(await p.$("#rv-place"), null, "no placement form on the hub");
    await p.screenshot({ path: join(SHOTS, "31-hub-trainee.png") });

    // The sessions list, then ann's recording in the player, read from the hub's object store.
    await p.goto(`${hub.url}/review/sessions`);
    await until(() => p.$(`#rv-sessions a[href='/review/sessions/${ann.id}']`), 8000, "ann's session in the list");
    await p.click(`#rv-sessions a[href='/review/sessions/${ann.id}']`);
    await until(() => p.$("#tl-marks .mark[data-kind=loss_of_resistance]"), 15000, "the loss of resistance on the timeline");
    await p.locator("#tl-marks .mark[data-kind=loss_of_resistance]").first().click();
    await until(() => p.textContent("#h-tissue").then((x) => x === "Epidural space"), 5000, "the HUD at the loss of resistance");
    await p.evaluate(() => window.__tuohy.scene.whenDrawn());
    await p.screenshot({ path: join(SHOTS, "32-hub-player-lor.png") });

    // A comment and the reference mark, kept by the hub.
    await p.click("#pl-review summary");
    await until(() => p.isVisible("#pl-comment-form"), 3000, "the instructor's comment box");
    await p.fill("#pl-comment", "Seen from the hub: steady through the ligament.");
    await p.click("#pl-comment-add");
    await until(() => p.textContent("#pl-comments").then((x) => /ines, .*: Seen from the hub/.test(x)), 5000, "the comment listed");
    await p.check("#pl-reference");
    await until(async () => {
      const d = await (await context.request.get(`${hub.url}/api/sessions/${ann.id}`)).json();
      return d.reference === true && d.comments?.some((c) => c.instructor === "ines");
    }, 5000, "the comment and the reference on the hub");

    // A rating, saved on the hub and shown on the player and ann's page.
    await p.click("#pl-rating summary");
    await until(() => p.isVisible("#pl-rating-form"), 5000, "the rating form");
    assert.equal(await p.$$eval("#pl-checklist input[type=checkbox]", (c) => c.length), 10, "needle insertion's ten checklist items");
    await p.getByRole("checkbox", { name: "Reach skin tissue", exact: true }).check();
    await p.check("#pl-global-4");
    await p.fill("#pl-rating-comment", "Clean insertion.");
    await p.click("#pl-rating-save");
    await until(() => p.textContent("#pl-rating-status").then((x) => /^Saved at/.test(x)), 5000, "the rating saved");
    assert.match(await p.textContent("#pl-ratings"), /ines: 4\/5, 1 of 10 steps done — Clean insertion\./);
    await p.screenshot({ path: join(SHOTS, "33-hub-rating.png") });
    await p.goto(`${hub.url}/review/trainees/${ann.trainee_id}`);
    await until(() => p.textContent("#rv-attempts").then((x) => /ines: 4\/5/.test(x)), 8000, "the rating on ann's page");
    await p.screenshot({ path: join(SHOTS, "34-hub-trainee-rated.png") });

    // Signing out revokes the token.
    await p.click("#sign-out");
    await until(() => p.url().includes("/review/sign-in"), 5000, "the sign-in page after signing out");
    assert.equal((await context.request.get(`${hub.url}/api/auth/me`)).status(), 401);
    // The one expected error: the page's first look at who is signed in, before the sign-in.
    assert.deepEqual(errors.filter((e) => !/status of 401/.test(e)), []);
  });

  it("lets an instructor watch a running attempt through the hub, read-only", async (t) => {
    const watcher = await browser.newContext({ viewport: { width: 1280, height: 720 } });
    const trainee = await browser.newContext({ viewport: { width: 1280, height: 720 } });
    t.after(() => Promise.all([watcher.close(), trainee.close()]));
    const signed = await watcher.request.post(`${hub.url}/api/auth/sign-in`, { data: { name: "ines", password: PASSWORD } });
    assert.equal(signed.status(), 200, await signed.text());
    // ann starts again at the station; the station relays it to the hub.
    const { p: s } = await openPage(trainee, station.url);
    await until(() => s.textContent("#link").then((x) => x === "Connected · controlling"), 8000, "the station's controlling connection");
    await startAttempt(s, "ann", "Year 1");
    const { p, errors } = await openPage(watcher, `${hub.url}/review/live`);
    await until(() => p.$("#rv-live-table a[data-station]"), 10000, "ann's running attempt on the Live page");
    assert.match(await p.textContent("#rv-live-table"), /ann/);
    await p.click("#rv-live-table a[data-station]");
    await until(() => p.textContent("#link").then((x) => x === "Watching through the hub"), 8000, "the watcher's socket through the hub");
    assert.match(await p.textContent("#banner"), /read-only/);
    for (const id of ["#tools", "#keys", "#end"]) assert.equal(await p.isVisible(id), false, `${id} is not offered to a watcher`);
    await until(() => p.$("#sign-out"), 5000, "the hub's bar on the watch page");
    assert.deepEqual(await p.$$eval("#nav a", (a) => a.map((x) => x.getAttribute("href"))), ["/review", "/review/sessions", "/review/live"]);
    await until(() => p.textContent("#session-label").then((x) => /· ann ·/.test(x)), 8000, "ann's attempt on the watcher");
    // The trainee goes in at the station: the watcher's HUD follows into the tissue.
    await slideToTarget(s);
    await s.keyboard.down("w");
    await until(() => s.getAttribute("#hud", "data-layer").then((l) => l === "muscle" || l === "interspinous_ligament"), 20000, "the needle in the muscle at the station");
    await s.keyboard.up("w");
    // Stopped, the needle settles where the hand left it (at a layer's edge it may settle back
    // across it): the watcher shows what the station shows, layer and depth.
    const both = () => Promise.all([s, p].map((x) => x.evaluate(() => [document.querySelector("#hud")?.getAttribute("data-layer"), document.querySelector("#h-depth")?.textContent])));
    let seen = [];
    await until(async () => {
      seen = await both();
      const [[layer, depth], [watched, watchedDepth]] = seen;
      return !!layer && layer === watched && depth === watchedDepth;
    }, 10000, "the watcher's HUD showing the station's layer and depth").catch(async (e) => {
      await p.screenshot({ path: join(SHOTS, "35-hub-watch-failed.png") });
      const shown = await p.evaluate(() => [document.querySelector("#link")?.textContent, document.querySelector("#banner")?.textContent, document.querySelector("#session-label")?.textContent]);
      throw new Error(`${e.message}; the station and the watcher show ${JSON.stringify(seen)}, the watcher's bar ${JSON.stringify(shown)}`);
    });
    await p.screenshot({ path: join(SHOTS, "35-hub-watch.png") });
    // The end at the station reaches the watcher, whose way on is back to the list.
    await s.keyboard.press("Escape");
    await until(() => p.isVisible("#summary"), 8000, "the summary on the watcher");
    assert.equal((await p.textContent("#again")).trim(), "Back to the running attempts");
    assert.deepEqual(errors.filter((e) => !/status of (401|404)/.test(e)), []);
  });
});
