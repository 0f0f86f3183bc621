//! The sounds (Web Audio, synthesised: no files): a soft click on each puncture, a clear warning
//! on a dural puncture, a dull knock on bone, a chime when a challenge is completed. Muted by a
//! switch that is remembered. The context starts on the first user gesture (browsers' rule).

export type Cue = "click" | "dural" | "bone" | "chime" | "lor";

export class Sounds {
  private ctx: AudioContext | null = null;
  muted: boolean;

  constructor(private readonly storage: Storage | null) {
    this.muted = storage?.getItem("tuohy.muted") === "1";
  }

  setMuted(m: boolean): void {
    this.muted = m;
    this.storage?.setItem("tuohy.muted", m ? "1" : "0");
  }

  /** Call from a user gesture: creates or resumes the audio context. */
  unlock(): void {
    try {
      this.ctx ??= new AudioContext();
      if (this.ctx.state === "suspended") void this.ctx.resume();
    } catch {
      this.ctx = null; // no audio on this machine: the cues are also shown on screen
    }
  }

  /** Closes the audio context (a later `unlock` makes another). */
  dispose(): void {
    void this.ctx?.close().catch(() => {});
    this.ctx = null;
  }

  play(cue: Cue): void {
    const c = this.ctx;
    if (this.muted || !c || c.state !== "running") return;
    const t = c.currentTime;
    const tone = (freq: number, start: number, dur: number, gain: number, type: OscillatorType = "sine") => {
      const o = c.createOscillator();
      const g = c.createGain();
      o.type = type;
      o.frequency.setValueAtTime(freq, t + start);
      g.gain.setValueAtTime(0, t + start);
      g.gain.linearRampToValueAtTime(gain, t + start + 0.005);
      g.gain.exponentialRampToValueAtTime(0.0001, t + start + dur);
      o.connect(g).connect(c.destination);
      o.start(t + start);
      o.stop(t + start + dur + 0.02);
    };
    switch (cue) {
      case "click":
        tone(1800, 0, 0.03, 0.12, "triangle");
        break;
      case "lor":
        tone(660, 0, 0.12, 0.1);
        break;
      case "bone":
        tone(120, 0, 0.18, 0.3, "square");
        break;
      case "chime":
        tone(880, 0, 0.35, 0.12);
        tone(1320, 0.12, 0.45, 0.1);
        break;
      case "dural":
        for (let i = 0; i < 3; i++) tone(440, i * 0.28, 0.22, 0.25, "sawtooth");
        break;
    }
  }
}
