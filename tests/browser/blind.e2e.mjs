// The blind attempt (issue 17, docs/trainer.md "The blind attempt") against a real
// `tuohy serve --device sim` in Debian's chromium: an unaided needle_insertion attempt (every
// scored aid off) with the keyboard, the needle knocked on a spinous process first, then taken
// layer by layer to the epidural space with the plunger held. Throughout it, every text the page
// shows (each change, as it is made, when its element is visible; and the whole page at each
// layer), every sound the page starts (its Web Audio wrapped before the app loads) and what the 3D
// view drew (the hook's `scene.shown`) are collected: none names a tissue, reads a depth, a force,
// an angle, a pressure or a score, no sound plays, and neither the cross-section nor the section
// camera is there. Ended, the summary shows the score and the layers passed. The control: the same
// attempt with every aid on finds the tissues, the numbers and the sounds, so the checks can fail.
// Screenshots: 30-blind-mid-attempt, 31-blind-bone, 32-blind-summary, 33-guided-mid-attempt.
// Run by scripts/test-web (TUOHY_URL), or alone with TUOHY_BIN, TUOHY_CONFIG and TUOHY_WEB_DIR.
import assert from "node:assert/strict";
import { mkdirSync } from "node:fs";
import { join } from "node:path";
import { after, before, describe, it } from "node:test";
import { launch, openPage, slideToTarget, startServer, until } from "./lib.mjs";

const SHOTS = process.env.SHOTS_DIR ?? "/tmp/tuohy-shots";
mkdirSync(SHOTS, { recursive: true });

/** The layers a midline insertion meets, as the model names them (the HUD's hidden data-layer). */
const ORDER = ["skin", "fat", "supraspinous_ligament", "interspinous_ligament", "ligamentum_flavum", "epidural_space"];

/**
 * What would give the needle's place away, each with what it is. The tissues by the words their
 * names and labels use (anatomy.ts's labels: "Subcutaneous fat", "Ligamentum flavum"...), the
 * readouts by their units, a score by its points.
 */
const REVEALS = [
  ["a tissue", /\b(skin|fat|supraspinous|interspinous|flavum|ligament|ligamentum|epidural|dura|dural|bone|lamina|laminae|spinous|muscle|fascia|space|tissue)\b/i],
  ["a depth", /\d\s*mm\b/],
  ["a force", /\d\s*N\b/],
  ["an angle", /\d\s*°/],
  ["a pressure", /kPa|\d\s*mL\b/],
  ["a score", /\bpoints?\b|[+−-]\d|\d,\d{3}|\b\d{2,}\b|\d\.\d/i],
  ["the loss of resistance", /loss of resistance/i],
];

/** The elements that show live text (everything the trainer's screen and the bar write into). */
const LIVE = ["link", "device", "loop", "banner", "hud", "alarm", "toasts", "lower", "no3d", "summary"];
/**
 * The fixed labels: the keys' help, the instruments' and the cameras' buttons, the pages' links and
 * the session's label (its mode, "Epidural needle insertion", names the procedure, not a place).
 * They are not searched; instead each must read the same all through the attempt.
 */
const FIXED = ["keys", "tools", "cams", "nav", "session-label"];

/** Wraps the page's Web Audio before the app loads: every source started, with its tone's pitch. */
function instrumentAudio() {
  window.__sounds = [];
  const Ctx = window.AudioContext;
  if (!Ctx) return;
  const make = Ctx.prototype.createOscillator;
  Ctx.prototype.createOscillator = function () {
    const o = make.call(this);
    const set = o.frequency.setValueAtTime.bind(o.frequency);
    o.frequency.setValueAtTime = (v, t) => ((o.__hz = v), set(v, t));
    return o;
  };
  const start = AudioScheduledSourceNode.prototype.start;
  AudioScheduledSourceNode.prototype.start = function (...a) {
    window.__sounds.push({ node: this.constructor.name, hz: this.__hz ?? null, state: this.context.state });
    return start.apply(this, a);
  };
  const play = HTMLMediaElement.prototype.play;
  HTMLMediaElement.prototype.play = function () {
    window.__sounds.push({ node: "media", src: this.currentSrc });
    return play.call(this);
  };
}

/** The page's cues by their pitch (audio.ts). */
const CUES = { 1800: "click", 660: "lor", 120: "bone", 880: "chime", 1320: "chime", 440: "dural" };

/** Records, in the page, every text set while its element is shown (toasts fade; this sees them all). */
function watchTexts(ids) {
  window.__texts = new Set();
  const note = (n) => {
    const e = n.nodeType === Node.ELEMENT_NODE ? n : n.parentElement;
    if (!e || !e.checkVisibility({ checkVisibilityCSS: true })) return;
    const t = e.innerText?.trim();
    if (t) window.__texts.add(t);
  };
  const obs = new MutationObserver((ms) => {
    for (const m of ms) {
      note(m.target);
      for (const n of m.addedNodes) note(n);
    }
  });
  for (const id of ids) obs.observe(document.getElementById(id), { subtree: true, childList: true, characterData: true });
}

/** What the page shows now: the live texts, the fixed ones, the sounds so far, the 3D view's drawn objects, the camera, the section. */
function snapshot([live, fixed]) {
  const shown = (id) => document.getElementById(id)?.checkVisibility({ checkVisibilityCSS: true }) ?? false;
  const text = (id) => (shown(id) ? document.getElementById(id).innerText.trim() : "");
  const cam = document.querySelector("[data-cam=section]");
  return {
    live: live.map(text).filter(Boolean),
    fixed: Object.fromEntries(fixed.map((id) => [id, text(id)])),
    sounds: window.__sounds.length,
    scene: window.__tuohy.scene.shown,
    preset: window.__tuohy.scene.preset,
    section: shown("section"),
    sectionCamera: cam.checkVisibility({ checkVisibilityCSS: true }),
    layer: document.getElementById("hud").dataset.layer ?? "",
  };
}

/** What in these texts would give the needle's place away, as "what: the text". */
function reveals(texts) {
  const out = [];
  for (const t of texts)
    for (const [what, re] of REVEALS) {
      const m = re.exec(t);
      if (m) out.push(`${what}: "${m[0]}" in ${JSON.stringify(t.slice(Math.max(0, m.index - 40), m.index + 40))}`);
    }
  return out;
}

/** What in the 3D view's drawing would show the needle against the anatomy. */
function sceneReveals(scene) {
  const out = [];
  if (!scene) return ["nothing drawn yet"];
  for (const o of ["tissue layers", "tip trail", "vertebra labels", "site marker"]) if (scene.objects.includes(o)) out.push(`the ${o} drawn`);
  if (scene.skinSeeThrough) out.push("the skin see-through");
  if (scene.cut) out.push("the patient cut open (the section's view)");
  return out;
}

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
  // Sounds play without a click first, so a sound the page means to play is heard (and counted).
  browser = await launch(["--autoplay-policy=no-user-gesture-required"]);
});
after(async () => {
  await browser?.close();
  await server?.stop();
});

/**
 * One needle_insertion attempt with these aids: the set-up, then (with `bone`) the needle on a
 * spinous process and back out, then the insertion to the epidural space with the plunger held.
 * Returns every text seen, the snapshots at each layer (and at the bone), the sounds and the page.
 */
async function attempt(t, { aids, trainee, bone = false, shot }) {
  const { p, errors } = await openPage(browser, url);
  t.after(() => p.close());
  await p.addInitScript(instrumentAudio);
  await p.reload();
  await until(() => p.textContent("#link").then((x) => x === "Connected · controlling"), 5000, "the controlling connection");
  await p.fill("#trainee", trainee);
  await p.selectOption("#mode", "needle_insertion");
  for (const id of ["#aid-depth", "#aid-layers", "#aid-angles", "#aid-force"]) await (aids ? p.check(id) : p.uncheck(id));
  await p.click("#start");
  await until(() => p.isVisible("#trainer"), 5000, "the trainer screen");
  await until(() => p.getAttribute("#hud", "data-trainer").then((x) => x === "seen"), 5000, "the trainer's first state");
  // The status line is redrawn four times a second: the first snapshot waits for its label.
  await until(() => p.textContent("#session-label").then((x) => x.startsWith(`Session `)), 3000, "the session label");
  await p.evaluate(watchTexts, LIVE);
  const snap = () => p.evaluate(snapshot, [LIVE, FIXED]);
  const first = await snap();
  const snaps = [];
  // The section camera (C cycles the cameras): a blind attempt skips it.
  const presets = [];
  for (let i = 0; i < 3; i++) {
    await p.keyboard.press("c");
    presets.push(await p.evaluate(() => window.__tuohy.scene.preset));
  }
  await until(() => p.evaluate(() => window.__tuohy.scene.preset).then((x) => x !== "section"), 1000, "back off the section's camera");
  if ((await p.evaluate(() => window.__tuohy.scene.preset)) !== "trainee") await p.keyboard.press("c");

  if ((await p.getAttribute("#g-syringe", "data-syringe")) !== "saline") await p.keyboard.press("1");
  await until(() => p.getAttribute("#g-syringe", "data-syringe").then((x) => x === "saline"), 3000, "the saline syringe fitted");
  await slideToTarget(p);
  if (bone) {
    // 16 mm cephalad of the interspace, over L3's spinous process, and straight in until the
    // needle stops on it (the model's bone holds the tip).
    await p.keyboard.down("ArrowUp");
    await p.waitForTimeout(1600);
    await p.keyboard.up("ArrowUp");
    await p.keyboard.down("Shift");
    await p.keyboard.down("w");
    await p.waitForTimeout(6000);
    await p.keyboard.up("w");
    await p.keyboard.up("Shift");
    await p.waitForTimeout(500);
    snaps.push({ at: "bone", ...(await snap()) });
    if (shot) await p.screenshot({ path: join(SHOTS, `31-${shot}-bone.png`) });
    // Out, and back over the interspace.
    await p.keyboard.down("Shift");
    await p.keyboard.down("s");
    await until(() => p.getAttribute("#hud", "data-layer").then((x) => !x), 20000, "the needle out of the patient");
    await p.keyboard.up("s");
    await p.keyboard.up("Shift");
    await slideToTarget(p);
  }
  // In: fast to the interspinous ligament, then slower with the plunger held, as a clinician does.
  await p.keyboard.down("Shift");
  await p.keyboard.down("w");
  let layer = "";
  const seen = [];
  const follow = async (until_) => {
    const s = await snap();
    if (s.layer && s.layer !== layer) {
      layer = s.layer;
      seen.push(layer);
      snaps.push({ at: layer, ...s });
      if (layer === "interspinous_ligament" && shot) await p.screenshot({ path: join(SHOTS, `30-${shot}-mid-attempt.png`) });
    }
    return until_(layer);
  };
  await until(() => follow((l) => l === "interspinous_ligament"), 30000, "the interspinous ligament");
  await p.keyboard.up("Shift");
  await p.keyboard.down("2");
  await until(() => follow((l) => l === "epidural_space"), 30000, "the epidural space");
  await p.keyboard.up("w");
  // The plunger held a while in the space (the saline goes in), then let go.
  await p.waitForTimeout(800);
  snaps.push({ at: "epidural_space, held", ...(await snap()) });
  await p.keyboard.up("2");
  await p.waitForTimeout(300);
  const last = await snap();
  const texts = [...new Set([...(await p.evaluate(() => [...window.__texts])), ...snaps.flatMap((s) => s.live), ...last.live])];
  const sounds = await p.evaluate(() => window.__sounds);
  return { p, errors, first, snaps, last, seen, texts, sounds, presets };
}

describe("the blind attempt", () => {
  it("names no tissue, reads no depth, force, angle or score and plays nothing until the summary", async (t) => {
    const a = await attempt(t, { aids: false, trainee: "e2e-blind", bone: true, shot: "blind" });
    const { p } = a;
    assert.deepEqual(a.seen.filter((l, i) => a.seen.indexOf(l) === i), ORDER, `the needle went through ${a.seen.join(" > ")}`);
    assert.equal(await p.getAttribute("#trainer", "data-blind"), "true");
    // What the page said, all through the attempt.
    assert.ok(a.texts.some((x) => x.includes("saline · plunger pressed")), `the page's texts were collected as they changed: ${JSON.stringify(a.texts)}`);
    assert.deepEqual(reveals(a.texts), [], "no text gives the needle's place away");
    // The readouts say they are hidden, not blank.
    assert.equal(await p.textContent("#h-score"), "hidden until the summary");
    assert.equal(await p.textContent("#h-next"), "hidden until the summary");
    // The readouts of the aids are not there at all (each would say "off (aid)").
    for (const id of ["#h-depth", "#h-force", "#h-tissue", "#h-vert", "#h-horiz", "#gauge .gauge-bar", "#g-value", "#h-layers"]) assert.equal(await p.isVisible(id), false, `${id} hidden`);
    assert.match(await p.textContent("#g-syringe"), /^saline · /);
    // The fixed labels read the same all through.
    for (const s of [...a.snaps, a.last]) assert.deepEqual(s.fixed, a.first.fixed, `the fixed labels at ${s.at ?? "the end"}`);
    // No sound at all: not the punctures' clicks, the knock on bone, the challenges' chimes.
    assert.deepEqual(a.sounds, [], "no sound played");
    // The 3D view: the patient, opaque, and the needle with its syringe; no layers, trail, labels or cut.
    for (const s of a.snaps) {
      assert.deepEqual(sceneReveals(s.scene), [], `the 3D view at ${s.at}: ${JSON.stringify(s.scene)}`);
      for (const o of ["patient", "needle", "Tuohy needle", "loss-of-resistance syringe", "plunger"]) assert.ok(s.scene.objects.includes(o), `${o} drawn at ${s.at}`);
      assert.equal(s.section, false, `the cross-section hidden at ${s.at}`);
      assert.equal(s.sectionCamera, false, `the section camera's button hidden at ${s.at}`);
      assert.notEqual(s.preset, "section");
    }
    assert.ok(!a.presets.includes("section"), `C cycled ${a.presets.join(", ")}`);

    // A second browser watching the station is blind too (the trainee could open one beside theirs).
    const w = await openPage(browser, `${url}/?watch`);
    t.after(() => w.p.close());
    await until(() => w.p.getAttribute("#trainer", "data-blind").then((x) => x === "true"), 5000, "the watcher's screen blind");
    assert.equal(await w.p.textContent("#h-score"), "hidden until the summary");
    assert.equal(await w.p.isVisible("#section"), false);
    await w.p.close();

    // The end: the summary, with the score, the bone and the layers passed.
    await p.keyboard.press("Escape");
    await until(() => p.isVisible("#summary"), 5000, "the summary");
    await until(() => p.$("#s-challenges li[data-status]"), 5000, "the trainer's summary");
    assert.equal(await p.getAttribute("#trainer", "data-blind"), null);
    assert.match(await p.textContent("#s-score"), /^\d[\d,]*$/);
    assert.match(await p.textContent("#s-calc"), /points × \d\.\d\d = /);
    assert.match(await p.textContent("#s-aids"), /^Visual aids on: none\.$/);
    const metrics = await p.textContent("#s-metrics");
    assert.match(metrics, /Bone contacts[1-9]/, "the needle met bone (and nothing said so until now)");
    const events = await p.textContent("#s-events");
    for (const label of ["Skin", "Subcutaneous fat", "Supraspinous ligament", "Interspinous ligament", "Ligamentum flavum", "Epidural space"]) assert.ok(events.includes(label), `the summary's events name ${label}: ${events}`);
    assert.match(events, /\d+\.\d mm/, "and their depths");
    // Behind it, the HUD shows everything again.
    await until(() => p.textContent("#h-score").then((x) => /^\d[\d,]*$/.test(x)), 3000, "the HUD's score again");
    await p.screenshot({ path: join(SHOTS, "32-blind-summary.png") });
    assert.deepEqual(a.errors, []);
  });

  it("(the control) finds the tissues, the numbers and the sounds when every aid is on", async (t) => {
    const a = await attempt(t, { aids: true, trainee: "e2e-guided", shot: "guided" });
    const { p } = a;
    assert.equal(await p.getAttribute("#trainer", "data-blind"), null);
    const found = reveals(a.texts).map((r) => r.split(":")[0]);
    for (const what of ["a tissue", "a depth", "a force", "an angle", "a score"]) assert.ok(found.includes(what), `the guided attempt shows ${what}: ${JSON.stringify(a.texts)}`);
    const cues = new Set(a.sounds.map((s) => CUES[Math.round(s.hz)]));
    assert.ok(cues.has("click") && cues.has("chime"), `the guided attempt's sounds: ${JSON.stringify(a.sounds)}`);
    assert.ok(a.presets.includes("section"), `C cycled ${a.presets.join(", ")}`);
    const at = a.snaps.find((s) => s.at === "interspinous_ligament");
    assert.deepEqual(sceneReveals(at.scene).sort(), ["the skin see-through", "the tip trail drawn", "the tissue layers drawn", "the vertebra labels drawn"]);
    assert.equal(at.section, true);
    await p.keyboard.press("Escape");
    await until(() => p.isVisible("#summary"), 5000, "the summary");
    assert.deepEqual(a.errors, []);
  });
});
