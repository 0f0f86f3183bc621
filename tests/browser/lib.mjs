// Shared by the browser tests and the bench: Debian's chromium through playwright-core (never a
// downloaded browser), and a tuohy server of our own when a test needs one.
import { spawn, spawnSync } from "node:child_process";
import { mkdtempSync, readFileSync, rmSync, writeFileSync } from "node:fs";
import { createRequire } from "node:module";
import { createServer } from "node:net";
import { tmpdir } from "node:os";
import { join } from "node:path";

// playwright-core is the web app's development dependency: resolved from web/node_modules, which
// scripts/build-web installs, so these tests need no package of their own.
const { chromium } = createRequire(new URL("../../web/package.json", import.meta.url))("playwright-core");

export const CHROMIUM = process.env.CHROMIUM ?? "/usr/bin/chromium";
export const ARGS = ["--no-sandbox", "--disable-gpu", "--disable-background-networking", "--disable-component-update", "--disable-sync", "--no-first-run"];

/** Debian's chromium, headless; `extra` arguments after the usual ones. */
export function launch(extra = []) {
  return chromium.launch({ executablePath: CHROMIUM, args: [...ARGS, ...extra], headless: true });
}

export function freePort() {
  return new Promise((resolve, reject) => {
    const s = createServer();
    s.once("error", reject);
    s.listen(0, "127.0.0.1", () => {
      const { port } = s.address();
      s.close(() => resolve(port));
    });
  });
}

/**
 * Starts `tuohy serve --device sim` on a free port with a temp data dir; resolves once healthy.
 * `instructors` are added first with `tuohy instructor add` (the password on stdin); `remote`
 * also opens the remote review listener over TLS, with a self-signed certificate made by openssl.
 */
export async function startServer({ bin, config, webDir, instructors = [], remote = false, hub = null }) {
  const port = await freePort();
  const dir = mkdtempSync(join(tmpdir(), "tuohy-e2e-"));
  let cfg = readFileSync(config, "utf8").replace(/^web_dir = .*$/m, `web_dir = "${webDir}"`);
  if (hub) {
    // The [hub] table's own url and token (the first `url = ""` after its header).
    const before = cfg;
    cfg = cfg.replace(/^(\[hub\][^[]*?)^url = ""$([^[]*?)^token = ""$/m, `$1url = "${hub.url}"$2token = "${hub.token}"`);
    if (cfg === before) throw new Error("the configuration has no [hub] url and token to set");
  }
  writeFileSync(join(dir, "tuohy.toml"), cfg);
  for (const i of instructors) {
    const r = spawnSync(bin, ["instructor", "add", i.name, ...i.cohorts.flatMap((c) => ["--cohort", c]), "--data", dir], { input: `${i.password}\n`, encoding: "utf8" });
    if (r.status !== 0) {
      rmSync(dir, { recursive: true, force: true });
      throw new Error(`tuohy instructor add ${i.name}: ${r.stderr}`);
    }
  }
  const args = ["serve", "--device", "sim", "--listen", `127.0.0.1:${port}`, "--data", dir, "--config", join(dir, "tuohy.toml")];
  let remoteUrl = null;
  if (remote) {
    const cert = join(dir, "cert.pem");
    const key = join(dir, "key.pem");
    const r = spawnSync("openssl", ["req", "-x509", "-newkey", "ec", "-pkeyopt", "ec_paramgen_curve:prime256v1", "-nodes", "-days", "1", "-subj", "/CN=localhost", "-addext", "subjectAltName=IP:127.0.0.1,DNS:localhost", "-keyout", key, "-out", cert], { encoding: "utf8" });
    if (r.status !== 0) throw new Error(`openssl: ${r.stderr}`);
    const rport = await freePort();
    args.push("--remote", `127.0.0.1:${rport}`, "--tls-cert", cert, "--tls-key", key);
    remoteUrl = `https://127.0.0.1:${rport}`;
  }
  const child = spawn(bin, args, { stdio: ["ignore", "ignore", "pipe"] });
  let log = "";
  child.stderr.on("data", (d) => (log += d));
  const url = `http://127.0.0.1:${port}`;
  for (let i = 0; i < 100; i++) {
    if (child.exitCode !== null) {
      rmSync(dir, { recursive: true, force: true });
      throw new Error(`tuohy serve exited: ${log}`);
    }
    try {
      if ((await fetch(`${url}/api/health`)).ok) return { url, remoteUrl, child, dir, stop: () => stopAndRemove(child, dir), log: () => log };
    } catch {
      /* not up yet */
    }
    await new Promise((r) => setTimeout(r, 100));
  }
  await stopAndRemove(child, dir);
  throw new Error(`tuohy serve did not answer on ${url}: ${log}`);
}

/**
 * Starts a needle insertion for trainee `name` of `cohort` from the station's set-up page `p`
 * (controlling): the session's number once the page names it.
 */
export async function startAttempt(p, name, cohort) {
  await p.fill("#trainee", name);
  await p.fill("#cohort", cohort);
  await p.selectOption("#mode", "needle_insertion");
  await p.click("#start");
  await until(() => p.textContent("#session-label").then((x) => new RegExp(`Session \\d+ · ${name}`).test(x)), 8000, `${name}'s session`);
  return Number(/Session (\d+)/.exec(await p.textContent("#session-label"))[1]);
}

/**
 * A throwaway PostgreSQL cluster of its own (scripts/postgres, Debian's server) in a temp folder:
 * its URL, and `stop` that stops it and removes the folder.
 */
export function startPostgres() {
  const dir = mkdtempSync(join(tmpdir(), "tuohy-e2e-pg-"));
  const script = new URL("../../scripts/postgres", import.meta.url).pathname;
  const r = spawnSync(script, ["start", dir], { encoding: "utf8" });
  if (r.status !== 0) {
    rmSync(dir, { recursive: true, force: true });
    throw new Error(`scripts/postgres start: ${r.stderr}`);
  }
  const url = r.stdout.trim().split("\n").pop();
  return {
    url,
    stop: () => {
      spawnSync(script, ["stop", dir], { encoding: "utf8" });
      rmSync(dir, { recursive: true, force: true });
    },
  };
}

/**
 * Starts `tuohy hub` on PostgreSQL at `database`, recordings in a temp folder, plain HTTP on a
 * free port, serving `webDir`; resolves once healthy. `hub(args)` runs a `tuohy hub` command
 * against the same database (its stdout; `input` on its stdin), throwing with its stderr when it
 * fails.
 */
export async function startHub({ bin, webDir, database }) {
  const port = await freePort();
  const dir = mkdtempSync(join(tmpdir(), "tuohy-e2e-hub-"));
  const child = spawn(bin, ["hub", "--database", database, "--store", `file://${dir}`, "--listen", `127.0.0.1:${port}`, "--plain", "--web", webDir], { stdio: ["ignore", "ignore", "pipe"] });
  let log = "";
  child.stderr.on("data", (d) => (log += d));
  const url = `http://127.0.0.1:${port}`;
  const command = (args, input = "") => {
    const r = spawnSync(bin, ["hub", ...args, "--database", database], { input, encoding: "utf8" });
    if (r.status !== 0) throw new Error(`tuohy hub ${args.join(" ")}: ${r.stderr}`);
    return r.stdout;
  };
  for (let i = 0; i < 150; i++) {
    if (child.exitCode !== null) {
      rmSync(dir, { recursive: true, force: true });
      throw new Error(`tuohy hub exited: ${log}`);
    }
    try {
      if ((await fetch(`${url}/api/hub/v1/health`)).ok) return { url, command, stop: () => stopAndRemove(child, dir), log: () => log };
    } catch {
      /* not up yet */
    }
    await new Promise((r) => setTimeout(r, 100));
  }
  await stopAndRemove(child, dir);
  throw new Error(`tuohy hub did not answer on ${url}: ${log}`);
}

/** Stops the server, then removes its data folder (its database and recordings are the test's). */
async function stopAndRemove(child, dir) {
  await stop(child);
  rmSync(dir, { recursive: true, force: true });
}

function stop(child) {
  return new Promise((resolve) => {
    if (child.exitCode !== null) return resolve();
    child.once("exit", () => resolve());
    child.kill("SIGTERM");
    setTimeout(() => child.exitCode === null && child.kill("SIGKILL"), 3000);
  });
}

/**
 * The scripted insertion of the tests and benches, with the trainer's keys: the syringe fitted,
 * fast to the interspinous ligament, then slower with the plunger held until the loss of
 * resistance (or the epidural space); the plunger held `holdMs` longer, then everything let go.
 */
export async function insertToLossOfResistance(p, { holdMs = 600, ms = 30000 } = {}) {
  await slideToTarget(p);
  if ((await p.getAttribute("#g-syringe", "data-syringe")) !== "saline") await p.keyboard.press("1");
  await until(() => p.getAttribute("#g-syringe", "data-syringe").then((x) => x === "saline"), 3000, "the saline syringe fitted");
  await p.keyboard.down("Shift");
  await p.keyboard.down("w");
  await until(() => p.getAttribute("#hud", "data-layer").then((l) => l === "interspinous_ligament"), ms, "the interspinous ligament");
  await p.keyboard.up("Shift");
  await p.keyboard.down("2");
  await until(async () => (await p.getAttribute("#hud", "data-layer")) === "epidural_space" || (await p.getAttribute("#gauge", "data-state")) === "lor", ms, "the loss of resistance");
  await p.keyboard.up("w");
  if (holdMs) await p.waitForTimeout(holdMs);
  await p.keyboard.up("2");
}

/**
 * Slides the simulated hand (the arrow keys) along the back until its entry point lies over the
 * target interspace, within half a millimetre: each patient's spine lies where the session's
 * seed put it, so a script finds the level as a trainee does before going in.
 */
export async function slideToTarget(p) {
  const read = async () => {
    const [t, e] = await Promise.all([p.getAttribute("#hud", "data-target-y"), p.getAttribute("#hud", "data-entry-y")]);
    return t === null || e === null ? null : parseFloat(t) - parseFloat(e);
  };
  await until(() => read().then((d) => d !== null), 5000, "the target interspace's place");
  for (let tries = 0; tries < 6; tries++) {
    const d = await read();
    if (Math.abs(d) <= 0.5) return;
    const key = d > 0 ? "ArrowUp" : "ArrowDown";
    await p.keyboard.down(key);
    try {
      await until(() => read().then((x) => Math.abs(x) <= 0.3 || Math.sign(x) !== Math.sign(d)), 15000, "the hand over the target interspace");
    } finally {
      await p.keyboard.up(key);
    }
    await p.waitForTimeout(50);
  }
  throw new Error(`the hand did not settle over the target interspace (${await read()} mm off)`);
}

/** Polls `f` every 20 ms until it returns something truthy, or fails after `ms` saying `what`. */
export async function until(f, ms, what) {
  const end = Date.now() + ms;
  for (;;) {
    const v = await f();
    if (v) return v;
    if (Date.now() > end) throw new Error(`timed out after ${ms} ms waiting for ${what}`);
    await new Promise((r) => setTimeout(r, 20));
  }
}

/**
 * A 1280x720 page at `url` (in `target`, a browser or a context whose cookies it shares) whose
 * uncaught errors and console errors are collected in `errors`.
 */
export async function openPage(target, url) {
  const p = "newContext" in target ? await target.newPage({ viewport: { width: 1280, height: 720 } }) : await target.newPage();
  const errors = [];
  p.on("pageerror", (e) => errors.push(e.message));
  p.on("console", (m) => m.type() === "error" && errors.push(m.text()));
  await p.goto(url);
  return { p, errors };
}

/** The elements of these ids that are shown, with their boxes (CSS pixels). */
export function shownBoxes(p, ids) {
  return p.evaluate(
    (ids) =>
      ids
        .map((id) => {
          const e = document.getElementById(id);
          const r = e.getBoundingClientRect();
          return { id, shown: getComputedStyle(e).display !== "none" && r.width > 0 && r.height > 0, x: r.x, y: r.y, w: r.width, h: r.height };
        })
        .filter((b) => b.shown),
    ids,
  );
}

/** Pairs of boxes that overlap by more than half a pixel each way. */
export function overlapping(boxes) {
  const out = [];
  for (let i = 0; i < boxes.length; i++)
    for (let j = i + 1; j < boxes.length; j++) {
      const a = boxes[i];
      const b = boxes[j];
      const dx = Math.min(a.x + a.w, b.x + b.w) - Math.max(a.x, b.x);
      const dy = Math.min(a.y + a.h, b.y + b.h) - Math.max(a.y, b.y);
      if (dx > 0.5 && dy > 0.5) out.push(`${a.id} and ${b.id} overlap by ${dx.toFixed(0)} x ${dy.toFixed(0)} px`);
    }
  return out;
}
