// @vitest-environment happy-dom
// The tissue sliders follow the session: fixed at the model's own influences during a scored
// attempt, free (and sent again to the new model) during a practice one.
import { afterEach, beforeEach, describe, expect, it } from "vitest";
import { PropertiesPanel } from "../src/hud/panels";
import type { InfluencesMsg } from "../src/net/protocol";

const session = (outcome: string, practice: boolean) => ({ outcome, options: { practice } });

describe("the tissue sliders", () => {
  let sent: InfluencesMsg[];
  let panel: PropertiesPanel;
  const inputs = () => [...document.querySelectorAll<HTMLInputElement>("#sliders input")];
  const stiffness = () => document.querySelector<HTMLInputElement>('[data-influence="stiffness"]')!;
  const drag = (v: string) => {
    stiffness().value = v;
    stiffness().dispatchEvent(new Event("input"));
  };

  beforeEach(() => {
    document.body.innerHTML = '<p id="props-note" hidden></p><div id="sliders"></div>';
    sent = [];
    panel = new PropertiesPanel((v) => (sent.push(v), true));
  });
  // A drag's coalesced message must not land in the next test.
  afterEach(() => panel.dispose());

  it("are put back to 1 and disabled for a scored attempt, and freed at its end", () => {
    drag("0.4");
    expect(panel.values.stiffness).toBe(0.4);
    panel.follow(session("running", false));
    expect(inputs().length).toBe(8);
    expect(inputs().every((i) => i.disabled)).toBe(true);
    expect([panel.values.stiffness, stiffness().value]).toEqual([1, "1"]);
    expect(document.getElementById("props-note")!.hidden).toBe(false);
    expect(document.getElementById("props-note")!.textContent).toContain("scored attempt");
    expect(sent).toEqual([]); // the model starts at 1 itself: nothing to send
    panel.follow(session("ended", false));
    expect(inputs().some((i) => i.disabled)).toBe(false);
    expect(document.getElementById("props-note")!.hidden).toBe(true);
  });

  it("stay where they were for a practice attempt and are sent to its model", () => {
    drag("0.4");
    panel.follow(session("running", true));
    expect(inputs().some((i) => i.disabled)).toBe(false);
    expect(sent.map((v) => v.stiffness)).toEqual([0.4]);
    // At their defaults nothing needs sending.
    drag("1");
    sent.length = 0;
    panel.follow(session("running", true));
    expect(sent).toEqual([]);
  });
});
