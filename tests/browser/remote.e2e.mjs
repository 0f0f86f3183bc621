// Remote review against a real `tuohy serve --device sim` with its second listener over TLS (a
// self-signed certificate), an instructor added with `tuohy instructor add`, and real sessions:
// trainee ann (cohort Year 1) inserts to the loss of resistance at the station, bob (Year 2) makes
// a short attempt. Then, in Debian's chromium: a signed-out request is refused; an instructor of
// Year 1 signs in remotely (a wrong password first, said in words), sees the board with ann, her
// trainee page's CUSUM curve, the sessions list, opens her recording, seeks by the loss of
// resistance's mark and sees the HUD show the epidural space, leaves a comment and rates the
// attempt (checklist, global rating, comment; by the keyboard), seen on ann's page; ann at the
// station cannot reach bob's data; failed sign-ins are rate-limited, in words. Screenshots 16-21.
// Run by scripts/test-web (TUOHY_BIN, TUOHY_CONFIG, TUOHY_WEB_DIR).
import assert from "node:assert/strict";
import { mkdirSync } from "node:fs";
import { join } from "node:path";
import { after, before, describe, it } from "node:test";
import { insertToLossOfResistance, launch, openPage, startAttempt, startServer, until } from "./lib.mjs";

const SHOTS = process.env.SHOTS_DIR ?? "/tmp/tuohy-shots";
mkdirSync(SHOTS, { recursive: true });
const PASSWORD = "correct horse battery";

let browser;
let server;
/** The station's browser (loopback), and an instructor's elsewhere (the remote listener). */
let station;
let remote;
let annSession;
let bobSession;

/** Signs a trainee in at the station with a cohort, as the set-up does. */
async function stationTrainee(ctx, name, cohort) {
  const r = await ctx.request.put(`${server.url}/api/station/trainee`, { data: { name, cohort }, headers: { Origin: server.url } });
  assert.equal(r.status(), 200, await r.text());
  return r.json();
}

before(async () => {
  const bin = process.env.TUOHY_BIN;
  const config = process.env.TUOHY_CONFIG;
  const webDir = process.env.TUOHY_WEB_DIR;
  assert.ok(bin && config && webDir, "TUOHY_BIN, TUOHY_CONFIG and TUOHY_WEB_DIR are set by scripts/test-web");
  server = await startServer({ bin, config, webDir, remote: true, instructors: [{ name: "ida", cohorts: ["Year 1"], password: PASSWORD }, { name: "una", cohorts: ["Year 2"], password: PASSWORD }] });
  browser = await launch();
  station = await browser.newContext({ viewport: { width: 1280, height: 720 } });
  remote = await browser.newContext({ viewport: { width: 1280, height: 720 }, ignoreHTTPSErrors: true });

  // The set-up signs each trainee in at the station with their cohort as it starts the attempt.
  const { p } = await openPage(station, server.url);
  try {
    await until(() => p.textContent("#link").then((t) => t === "Connected · controlling"), 8000, "the controlling connection");
    const start = (name, cohort) => startAttempt(p, name, cohort);
    // bob, of Year 2: a short attempt, ended at once (failed, with its recording).
    bobSession = await start("bob", "Year 2");
    await p.waitForTimeout(500);
    await p.keyboard.press("Escape");
    await until(() => p.isVisible("#summary"), 8000, "bob's summary");
    await p.click("#again");
    // ann, of Year 1: an insertion with the keys to the loss of resistance, the plunger held.
    annSession = await start("ann", "Year 1");
    await p.waitForTimeout(300);
    await insertToLossOfResistance(p);
    await p.keyboard.press("Escape");
    await until(() => p.isVisible("#summary"), 8000, "the summary");
  } finally {
    await p.close();
  }
});

after(async () => {
  await browser?.close();
  await server?.stop();
});

describe("remote review", () => {
  it("refuses every review route without credentials, on both listeners", async () => {
    const anon = await browser.newContext({ ignoreHTTPSErrors: true });
    try {
      for (const base of [server.remoteUrl, server.url]) {
        for (const path of ["/api/board?mode=needle_insertion", "/api/sessions", `/api/sessions/${annSession}`, `/api/sessions/${annSession}/recording`, "/api/trainees", "/api/cohorts", "/api/auth/me"]) {
          const r = await anon.request.get(`${base}${path}`);
          assert.equal(r.status(), 401, `${base}${path}`);
          assert.equal((await r.json()).code, "unauthenticated");
        }
      }
      // The station's control socket is not on the remote listener at all.
      assert.equal((await anon.request.get(`${server.remoteUrl}/api/live`)).status(), 404);
    } finally {
      await anon.close();
    }
  });

  it("signs an instructor in remotely: the board, a trainee's curve, the recording at the loss of resistance", async (t) => {
    const { p, errors } = await openPage(remote, `${server.remoteUrl}/review`);
    t.after(() => p.close());
    p.setDefaultTimeout(8000);
    // Signed out: the sign-in, which comes back here.
    await until(() => p.url().includes("/review/sign-in"), 5000, "the sign-in page");
    await p.fill("#si-name", "ida");
    await p.fill("#si-password", "not the password");
    await p.click("#si-submit");
    await until(() => p.textContent("#si-error").then((x) => /do not match/.test(x)), 5000, "the wrong password's message");
    await p.fill("#si-password", PASSWORD);
    await p.click("#si-submit");
    // Back to the board (which then writes its choices into the URL's query).
    await p.waitForURL((u) => u.pathname === "/review");
    await until(() => p.$("#rv-board table"), 8000, "the board");
    const cookies = await remote.cookies(server.remoteUrl);
    const session = cookies.find((c) => c.name === "tuohy_session");
    assert.ok(session && session.httpOnly && session.secure && session.sameSite === "Strict", JSON.stringify(cookies));

    // A station's bar: the trainer, boards and sessions; live watching is the hub's.
    await until(() => p.$("#sign-out"), 5000, "the sign-out in the bar");
    assert.deepEqual(await p.$$eval("#nav a", (a) => a.map((x) => x.getAttribute("href"))), ["/", "/review", "/review/sessions"]);
    // The board of Year 1: ann, scored; bob (Year 2) is not on it.
    await until(() => p.textContent("#rv-board").then((x) => /ann/.test(x)), 5000, "ann on the board");
    assert.doesNotMatch(await p.textContent("#rv-board"), /bob/);
    await p.screenshot({ path: join(SHOTS, "16-remote-board.png") });

    // The cohort's study export (docs/exports.md), downloaded with the instructor's cookie: ann's
    // attempt is a row, bob's is not.
    const csvHref = await p.getAttribute("#rv-export a[data-format='csv']", "href");
    assert.equal(csvHref, "/api/exports?cohort=Year+1&format=csv");
    assert.ok(await p.$("#rv-export a[data-format='parquet'][download]"), "the Parquet link");
    const csv = await p.evaluate(async (href) => {
      const r = await fetch(href, { credentials: "same-origin" });
      return { status: r.status, type: r.headers.get("content-type"), text: await r.text() };
    }, csvHref);
    assert.equal(csv.status, 200, csv.text);
    assert.equal(csv.type, "text/csv; charset=utf-8");
    const lines = csv.text.trim().split("\r\n");
    assert.ok(lines[0].startsWith("session_id,trainee_id,trainee_name,"), lines[0]);
    assert.ok(lines.some((l) => l.includes(",ann,")), csv.text);
    assert.ok(!lines.some((l) => l.includes(",bob,")), csv.text);

    // ann's page: her attempts and the CUSUM curve.
    await p.click("#rv-board a[href^='/review/trainees/']");
    await until(() => p.textContent("#rv-verdict").then((x) => x.length > 0), 8000, "ann's page");
    assert.equal(await p.$$eval("#rv-cusum canvas", (c) => c.length), 1, "the CUSUM curve");
    assert.equal(await p.$$eval("#rv-attempts tr", (trs) => trs.length), 2, "a header and ann's one attempt");
    await p.screenshot({ path: join(SHOTS, "17-remote-trainee.png") });
    // The server checks the CUSUM's rates: p0 must be under p1.
    await p.fill("#rv-p0", "0.5");
    await p.dispatchEvent("#rv-p0", "change");
    await until(() => p.textContent("#rv-error").then((x) => /p0/.test(x) && /p1/.test(x)), 5000, "the refusal of p0 >= p1");

    // The sessions list, then ann's recording in the player, read over the remote listener.
    await p.goto(`${server.remoteUrl}/review/sessions`);
    await until(() => p.$(`#rv-sessions a[href='/review/sessions/${annSession}']`), 8000, "ann's session in the list");
    assert.equal(await p.$(`#rv-sessions a[href='/review/sessions/${bobSession}']`), null, "bob's session is not listed");
    await p.click(`#rv-sessions a[href='/review/sessions/${annSession}']`);
    await until(() => p.$("#tl-marks .mark[data-kind=loss_of_resistance]"), 15000, "the loss of resistance on the timeline");
    // By its selector, not a handle: the marks are redrawn as the recording loads.
    await p.locator("#tl-marks .mark[data-kind=loss_of_resistance]").first().click();
    await until(() => p.textContent("#h-tissue").then((x) => x === "Epidural space"), 5000, "the HUD at the loss of resistance");
    // The 3D view has drawn that moment (in its worker).
    await p.evaluate(() => window.__tuohy.scene.whenDrawn());
    assert.ok((await p.evaluate(() => window.__tuohy.scene.drawn)) >= 2, "the 3D view drew the first frame and the seek");
    // The spine the session felt, from the recording's set-up: the model's bone, not the stand-in.
    await until(() => p.evaluate(() => window.__tuohy.scene.built?.source === "bones"), 5000, "the player's spine built from the recorded bone");
    await p.screenshot({ path: join(SHOTS, "18-remote-player-lor.png") });

    // A comment on the attempt and the reference mark, stored by the server.
    await p.click("#pl-review summary");
    await until(() => p.isVisible("#pl-comment-form"), 3000, "the instructor's comment box");
    await p.fill("#pl-comment", "Good pressure checks; slow down in the ligamentum flavum.");
    await p.click("#pl-comment-add");
    await until(() => p.textContent("#pl-comments").then((x) => /ida, .*: Good pressure checks/.test(x)), 5000, "the comment listed");
    await p.check("#pl-reference");
    await until(async () => {
      const r = await remote.request.get(`${server.remoteUrl}/api/sessions/${annSession}`);
      const d = r.ok() ? await r.json() : null;
      return d && d.reference === true && d.comments?.some((c) => c.instructor === "ida" && /slow down/.test(c.text));
    }, 5000, "the comment and the reference stored");
    await p.screenshot({ path: join(SHOTS, "19-remote-comment.png") });

    // A rating during playback: the checklist by its labels, the global rating and the comment by
    // the keyboard, saved and stored; then shown on ann's page, and the agreement page answers.
    await p.click("#pl-rating summary");
    await until(() => p.isVisible("#pl-rating-form"), 5000, "the instructor's rating form");
    assert.equal(await p.$$eval("#pl-checklist input[type=checkbox]", (c) => c.length), 10, "needle insertion's ten checklist items");
    await p.click("#pl-rating-save");
    await until(() => p.textContent("#pl-rating-status").then((x) => /Choose a global rating/.test(x)), 3000, "the form refuses a rating without a global one");
    await p.getByRole("checkbox", { name: "Reach skin tissue", exact: true }).check();
    await p.getByRole("checkbox", { name: "Achieve epidural space (ES)", exact: true }).check();
    await p.focus("#pl-global-3");
    await p.keyboard.press("Space");
    await p.keyboard.press("ArrowRight"); // the radio group's arrow keys move the choice to 4
    await p.fill("#pl-rating-comment", "Clean insertion.");
    await p.keyboard.press("Tab");
    await p.keyboard.press("Enter"); // the save button, reached by the keyboard
    await until(() => p.textContent("#pl-rating-status").then((x) => /^Saved at/.test(x)), 5000, "the rating saved");
    const rated = await (await remote.request.get(`${server.remoteUrl}/api/sessions/${annSession}/ratings`)).json();
    assert.equal(rated.ratings.length, 1);
    const [mine] = rated.ratings;
    assert.equal(mine.instructor, "ida");
    assert.equal(mine.global, 4);
    assert.equal(mine.comment, "Clean insertion.");
    assert.deepEqual(mine.checklist.filter((m) => m.done).map((m) => m.item), ["reach_skin", "achieve_epidural_space"]);
    assert.match(await p.textContent("#pl-ratings"), /ida: 4\/5, 2 of 10 steps done — Clean insertion\./);
    await p.screenshot({ path: join(SHOTS, "19b-remote-rating.png") });
    const ann = (await (await remote.request.get(`${server.remoteUrl}/api/trainees`)).json()).find((t) => t.name === "ann");
    await p.goto(`${server.remoteUrl}/review/trainees/${ann.id}`);
    await until(() => p.textContent("#rv-attempts").then((x) => /ida: 4\/5/.test(x)), 8000, "the rating on ann's page");
    // The roster: ida places ann in a new cohort of hers and back, each change logged on the page.
    await until(() => p.$("#rv-place-cohort"), 8000, "the instructor's placement form");
    await p.selectOption("#rv-place-cohort", { label: "A new cohort…" });
    await p.fill("#rv-new-cohort", "Year 1 nights");
    await p.click("#rv-place");
    await until(() => p.textContent("#rv-place-said").then((x) => x === "Placed in Year 1 nights."), 8000, "ann placed in the new cohort");
    await p.selectOption("#rv-place-cohort", "Year 1");
    await p.click("#rv-place");
    await until(() => p.textContent("#rv-place-said").then((x) => x === "Placed in Year 1."), 8000, "ann placed back");
    const log = await p.$$eval("#rv-cohort-changes li", (li) => li.map((x) => x.textContent));
    assert.equal(log.length, 2, log.join(" | "));
    assert.match(log[0], /: Year 1 → Year 1 nights, by ida$/);
    assert.match(log[1], /: Year 1 nights → Year 1, by ida$/);
    assert.match(await p.textContent("#rv-standing"), /Novice/);
    await p.screenshot({ path: join(SHOTS, "19c-remote-roster.png") });
    await p.goto(`${server.remoteUrl}/review/agreement?cohort=Year%201`);
    await until(() => p.textContent("#rv-agreement").then((x) => /No attempt of Year 1 has been rated by two instructors yet/.test(x)), 8000, "the agreement page");
    // Signing out revokes the token: the cookie no longer works.
    await p.click("#sign-out");
    await until(() => p.url().includes("/review/sign-in"), 5000, "the sign-in page after signing out");
    assert.equal((await remote.request.get(`${server.remoteUrl}/api/auth/me`)).status(), 401);
    // The instructor's one expected error is the wrong password's 401.
    assert.deepEqual(errors.filter((e) => !/status of 401/.test(e)), []);
  });

  it("keeps a trainee at the station to their own cohort", async () => {
    const ctx = await browser.newContext();
    try {
      const ann = await stationTrainee(ctx, "ann", "Year 1");
      const get = (path) => ctx.request.get(`${server.url}${path}`);
      assert.equal((await get(`/api/sessions/${annSession}`)).status(), 200, "ann's own session");
      assert.equal((await get(`/api/sessions/${annSession}/recording`)).status(), 200, "ann's own recording");
      for (const path of [`/api/sessions/${bobSession}`, `/api/sessions/${bobSession}/recording`]) assert.equal((await get(path)).status(), 404, path);
      const list = await (await get("/api/sessions")).json();
      assert.deepEqual([...new Set(list.map((s) => s.trainee_id))], [ann.id], "only ann's sessions are listed");
      const cohorts = await (await get("/api/cohorts")).json();
      assert.deepEqual(cohorts, ["Year 1"]);
      const board = await get("/api/board?mode=needle_insertion&cohort=Year%202");
      assert.ok([403, 404].includes(board.status()), `another cohort's board: ${board.status()}`);
      // And in the page: the player of bob's session says it is not there.
      const { p } = await openPage(ctx, `${server.url}/review/sessions/${bobSession}`);
      let text = "";
      await until(() => p.textContent("#pl-status").then((x) => /did not load: .*\(404\)/.test((text = x))), 8000, "the player's refusal").catch((e) => {
        throw new Error(`${e.message}; the page says: ${text.replace(/\s+/g, " ").slice(0, 600)}`);
      });
      await p.screenshot({ path: join(SHOTS, "20-other-cohort.png") });
      await p.close();
    } finally {
      await ctx.close();
    }
  });

  it("rate-limits failed sign-ins, even with the right password after them", async () => {
    const ctx = await browser.newContext({ ignoreHTTPSErrors: true });
    try {
      const signIn = (password) => ctx.request.post(`${server.remoteUrl}/api/auth/sign-in`, { data: { name: "ida", password } });
      let r;
      // The instructor test's wrong password counted once already (the limit is 5 in 15 minutes).
      for (let i = 0; i < 5; i++) r = await signIn(`wrong ${i}`);
      assert.equal(r.status(), 429);
      assert.ok(Number(r.headers()["retry-after"]) > 0, "Retry-After in seconds");
      assert.equal((await signIn(PASSWORD)).status(), 429, "the right password is refused while limited");
      // And the sign-in page says so in words.
      const { p } = await openPage(ctx, `${server.remoteUrl}/review/sign-in`);
      await p.fill("#si-name", "ida");
      await p.fill("#si-password", PASSWORD);
      await p.click("#si-submit");
      await until(() => p.textContent("#si-error").then((x) => /try again in \d+ (seconds|minutes)/.test(x)), 5000, "the 429's message");
      await p.screenshot({ path: join(SHOTS, "21-sign-in-rate-limited.png") });
      await p.close();
    } finally {
      await ctx.close();
    }
  });
});
