// The review pages in Debian's chromium, served by the real server (its web app and its SPA
// fallback) with the review API answered by the test as docs/review.md shapes it (the server side
// lands separately): the boards with the trainee's window, a trainee's CUSUM curve, the sign-in's
// 401, 429 and return to `next`, and a 401 elsewhere sending the user to the sign-in.
// Screenshots 13-15 in SHOTS_DIR. Run by scripts/test-web.
import assert from "node:assert/strict";
import { mkdirSync } from "node:fs";
import { join } from "node:path";
import { after, before, describe, it } from "node:test";
import { launch, until } from "./lib.mjs";

const URL = process.env.TUOHY_URL;
const SHOTS = process.env.SHOTS_DIR ?? "/tmp/tuohy-shots";
if (!URL) throw new Error("TUOHY_URL is not set: run scripts/test-web");
mkdirSync(SHOTS, { recursive: true });

const row = (rank, id, display, best, extra = {}) => ({ rank, trainee_id: id, display, best_score: best, attempts: 3, title: "Resident", badges: [], is_me: false, best_session_id: 100 + id, ...extra });
const ME = { kind: "trainee", trainee: { id: 7, name: "Ann Smith", alias: "ann", display: "ann", cohort: "Year 1" } };
const BOARD = {
  mode: "needle_insertion", difficulty: "guided", period: "week", cohort: "Year 1", week_start_s: 1765152000, entries: 37,
  top: [row(1, 1, "zed", 1900, { badges: ["first_success"] }), row(2, 2, "amy", 1800), row(2, 3, "bob", 1800), row(4, 4, "cy", 1700)],
  window: [row(11, 5, "dee", 900), row(12, 7, "ann", 840, { is_me: true, badges: ["first_success"] }), row(13, 8, "eve", 800)],
  me: { rank: 12, best_score: 840, attempts: 9, previous_best: 610, improvement: 230, personal_best_at_s: 1765300000 },
};
const attempt = (i, ok) => ({ session_id: 200 + i, started_at_s: 1765000000 + i * 3600, mode: "needle_insertion", difficulty: "guided", score: ok ? 1000 + i * 50 : 0, attempt_outcome: ok ? "success" : "failed", success: ok, metrics: { time_to_epidural_s: 60 - i * 3, overshoot_mm: 1, redirections: 1, vertical_deviation_deg: 0, horizontal_deviation_deg: 0, pressure_checks: 4, bone_contacts: 0, dural_puncture: false } });
const OUTCOMES = [false, true, true, true, true, true, true, true, true, true];
const TRAINEE = {
  trainee: ME.trainee, status: { total_score: 9000, title: "Resident", badges: [] },
  attempts: OUTCOMES.map((ok, i) => attempt(i, ok)),
  cusum: { p0: 0.2, p1: 0.35, alpha: 0.05, beta: 0.2, s: 0.27, h0: 2.03, h1: 3.61, values: [0.73, 0.46, 0.19, -0.08, -0.35, -0.62, -0.89, -1.16, -1.43, -1.7], competent_at: null, unacceptable_at: null },
};

let browser;
before(async () => {
  browser = await launch();
});
after(async () => {
  await browser?.close();
});

async function page(api) {
  const p = await browser.newPage({ viewport: { width: 1280, height: 720 } });
  const errors = [];
  p.on("pageerror", (e) => errors.push(e.message));
  await p.route(/\/api\/(auth|board|cohorts|trainees|references|station)/, (route) => api(route, new globalThis.URL(route.request().url())));
  return { p, errors };
}
const json = (route, body, status = 200, headers = {}) => route.fulfill({ status, contentType: "application/json", headers, body: JSON.stringify(body) });

describe("the review pages", () => {
  it("show the board with the trainee's window, personal best and badges", async (t) => {
    const asked = [];
    const { p, errors } = await page((route, u) => {
      if (u.pathname === "/api/auth/me") return json(route, ME);
      if (u.pathname === "/api/cohorts") return json(route, ["Year 1", "Year 2"]);
      if (u.pathname === "/api/board") {
        asked.push(u.search);
        return json(route, BOARD);
      }
      return json(route, { error: "no", code: "not_found" }, 404);
    });
    t.after(() => p.close());
    await p.goto(`${URL}/review`);
    await until(() => p.$("#rv-me"), 5000, "the board");
    assert.match(await p.textContent("#rv-me"), /rank 12, personal best 840 \(up 230 from 610\)/);
    assert.match(await p.textContent("#rv-who"), /ann, Year 1/);
    const mine = await p.$$eval("#rv-board tr[data-me=true]", (trs) => trs.map((tr) => tr.textContent));
    assert.equal(mine.length, 1);
    assert.match(mine[0], /12ann · Resident/);
    assert.equal(await p.$$eval("#rv-board table", (ts) => ts.length), 2, "the window and the top 10");
    assert.match(asked[0], /mode=needle_insertion&difficulty=guided&period=week&limit=10&cohort=Year\+1/);
    await p.selectOption("#rv-period", "all");
    await until(() => asked.length === 2, 3000, "the board asked again");
    assert.match(asked[1], /period=all/);
    await p.screenshot({ path: join(SHOTS, "13-boards.png") });
    assert.deepEqual(errors, []);
  });

  it("draws a trainee's CUSUM curve and checks p0 < p1", async (t) => {
    let asked = "";
    const { p, errors } = await page((route, u) => {
      if (u.pathname === "/api/trainees/7") {
        asked = u.search;
        const body = structuredClone(TRAINEE);
        if (u.searchParams.get("p0") === "0.1") body.cusum.competent_at = 6;
        return json(route, body);
      }
      return json(route, { error: "no" }, 404);
    });
    t.after(() => p.close());
    await p.goto(`${URL}/review/trainees/7`);
    await until(() => p.textContent("#rv-verdict").then((x) => x.length > 0), 5000, "the trainee's page");
    assert.equal(await p.textContent("#rv-verdict"), "Neither limit reached yet.");
    assert.match(asked, /p0=0.2&p1=0.35/);
    assert.equal(await p.$$eval("#rv-cusum canvas, #rv-trend canvas", (c) => c.length), 2);
    assert.match(await p.textContent("#rv-cusum"), /h1 = 3\.61/);
    await p.fill("#rv-p0", "0.1");
    await p.dispatchEvent("#rv-p0", "change");
    await until(() => p.textContent("#rv-verdict").then((x) => x === "Competent at attempt 6 (the curve reached −h0)."), 3000, "the verdict for p0 = 0.1");
    assert.equal(await p.$$eval("#rv-attempts tr", (trs) => trs.length), 11);
    await p.$eval("#rv-cusum", (e) => e.scrollIntoView({ block: "end" }));
    await p.screenshot({ path: join(SHOTS, "14-trainee-cusum.png") });
    await p.fill("#rv-p0", "0.5");
    await p.dispatchEvent("#rv-p0", "change");
    await until(() => p.textContent("#rv-error").then((x) => /0 < p0 < p1 < 1/.test(x)), 3000, "the refusal of p0 >= p1");
    assert.deepEqual(errors, []);
  });

  it("signs an instructor in: 401 and 429 said in words, then back to next", async (t) => {
    const answers = [
      [401, { error: "bad", code: "bad_credentials" }, {}],
      [429, { error: "slow down", code: "rate_limited" }, { "retry-after": "42" }],
      [200, { token: "x", instructor: { id: 1, name: "dr who", cohorts: ["Year 1"] }, expires_at_s: 2e9 }, {}],
    ];
    const bodies = [];
    const { p, errors } = await page((route, u) => {
      if (u.pathname === "/api/auth/sign-in") {
        bodies.push(route.request().postDataJSON());
        const [s, b, h] = answers.shift();
        return json(route, b, s, h);
      }
      return json(route, { error: "no" }, 404);
    });
    t.after(() => p.close());
    await p.goto(`${URL}/review/sign-in?next=${encodeURIComponent("/review/sessions?mode=tutorial")}`);
    await p.fill("#si-name", "dr who");
    await p.fill("#si-password", "wrong");
    await p.click("#si-submit");
    await until(() => p.textContent("#si-error").then((x) => /do not match/.test(x)), 3000, "the 401's message");
    await p.click("#si-submit");
    await until(() => p.textContent("#si-error").then((x) => /try again in 42 seconds/.test(x)), 3000, "the 429's message");
    await p.screenshot({ path: join(SHOTS, "15-sign-in-429.png") });
    await p.click("#si-submit");
    await until(() => p.url().endsWith("/review/sessions?mode=tutorial"), 3000, "the return to next");
    assert.deepEqual(bodies[0], { name: "dr who", password: "wrong" });
    assert.deepEqual(errors.filter((e) => !/status of 40[14]|429/.test(e)), []);
  });

  it("sends a 401 on a review page to the sign-in, with the page to come back to", async (t) => {
    const p = await browser.newPage();
    t.after(() => p.close());
    await p.route(/\/api\/sessions/, (route) => json(route, { error: "who are you", code: "unauthenticated" }, 401));
    await p.goto(`${URL}/review/sessions?mode=tutorial`);
    await until(() => p.url().includes("/review/sign-in?next="), 5000, "the sign-in");
    assert.equal(new globalThis.URL(p.url()).searchParams.get("next"), "/review/sessions?mode=tutorial");
  });

  it("shows a signed-in instructor's name with a sign-out that revokes and goes to the sign-in", async (t) => {
    let signedOut = false;
    const { p, errors } = await page((route, u) => {
      if (u.pathname === "/api/auth/me") return json(route, { kind: "instructor", instructor: { id: 1, name: "dr who", cohorts: ["Year 1"] } });
      if (u.pathname === "/api/auth/sign-out") {
        signedOut = true;
        return route.fulfill({ status: 204 });
      }
      return json(route, { error: "no" }, 404);
    });
    t.after(() => p.close());
    await p.goto(`${URL}/review/sessions`);
    await until(() => p.$("#sign-out"), 5000, "the sign-out");
    assert.equal(await p.textContent("#sign-out"), "Sign out (dr who)");
    await p.click("#sign-out");
    await until(() => p.url().endsWith("/review/sign-in"), 3000, "the sign-in page");
    assert.equal(signedOut, true);
    assert.deepEqual(errors.filter((e) => !/status of 404/.test(e)), []);
  });
});
