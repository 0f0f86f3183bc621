// Generated from gateway/crates/protocol by scripts/gen-schema. Do not edit.

export type Time = { 
/**
 * Whole seconds.
 */
sec: number, 
/**
 * Nanoseconds within the second, 0 to 999,999,999.
 */
nsec: number, };

export type Role = "control" | "watch";

export type Tool = "tuohy" | "anaesthetic_syringe" | "swab" | "palpation" | "catheter";

export type VisualAids = { 
/**
 * The needle's depth readout.
 */
depth: boolean, 
/**
 * The tissue layers drawn.
 */
layers_visible: boolean, 
/**
 * The needle's angle readout.
 */
angles: boolean, 
/**
 * The force readout and plot.
 */
force_readout: boolean, };

export type Mode = "tutorial" | "local_anaesthesia" | "needle_insertion" | "full_procedure";

export type ProcedureStep = "tutorial" | "local_anaesthesia" | "epidural_insertion" | "catheter";

export type ChallengeView = { 
/**
 * Its id.
 */
id: string, 
/**
 * Its name.
 */
name: string, 
/**
 * What to do.
 */
description: string, 
/**
 * Its points.
 */
points: number, };

export type CatheterView = { 
/**
 * Length threaded past the needle's tip, mm.
 */
beyond_tip_mm: number, 
/**
 * Length in the epidural space, mm.
 */
in_space_mm: number, 
/**
 * Blood is in it.
 */
blood: boolean, 
/**
 * The needle is out.
 */
needle_removed: boolean, 
/**
 * It is fixed.
 */
fixed: boolean, };

export type TrainerState = { 
/**
 * The mode.
 */
mode: Mode, 
/**
 * The current step; `None` once every step is done.
 */
step: ProcedureStep | null, 
/**
 * The first pending challenge of the step.
 */
next_challenge: ChallengeView | null, 
/**
 * Points earned so far (penalties included).
 */
points: number, 
/**
 * The score so far: points times the multiplier, 0 after a dural puncture penalty.
 */
score: number, 
/**
 * The tool in hand.
 */
tool: Tool, 
/**
 * The mark on the skin, mm.
 */
mark_mm: [number, number] | null, 
/**
 * The bevel's signed angle from cephalad about the needle's axis, degrees.
 */
bevel_deg: number, 
/**
 * The swab's coverage of its disc, 0 to 1.
 */
swab_coverage: number, 
/**
 * The catheter.
 */
catheter: CatheterView, };

export type Warning = "dural_puncture" | "bone_contact" | "blood_in_catheter";

export type TrainerEvent = { "type": "challenge_completed", 
/**
 * When, ns (the servo's clock).
 */
t_ns: number, 
/**
 * The challenge's id.
 */
id: string, 
/**
 * Its name.
 */
name: string, 
/**
 * Its points.
 */
points: number, } | { "type": "challenge_failed", 
/**
 * When, ns.
 */
t_ns: number, 
/**
 * The challenge's id.
 */
id: string, 
/**
 * Its name.
 */
name: string, 
/**
 * Why, in a sentence.
 */
reason: string, } | { "type": "step_changed", 
/**
 * When, ns.
 */
t_ns: number, 
/**
 * The step.
 */
step: ProcedureStep | null, } | { "type": "message", 
/**
 * When, ns.
 */
t_ns: number, 
/**
 * What to say.
 */
text: string, } | { "type": "warning", 
/**
 * When, ns.
 */
t_ns: number, 
/**
 * What.
 */
warning: Warning, 
/**
 * What to say.
 */
text: string, };

export type AttemptOutcome = "success" | "failed" | "dural_puncture";

export type ChallengeResult = { 
/**
 * Its id.
 */
id: string, 
/**
 * Its name.
 */
name: string, 
/**
 * Its step.
 */
step: ProcedureStep, 
/**
 * Its points.
 */
points: number, 
/**
 * When it completed or failed, s from the attempt's first sample.
 */
t_s: number | null, 
/**
 * Why it failed.
 */
reason: string | null, };

export type PatientPreset = { "preset": "thin" } | { "preset": "average" } | { "preset": "obese" } | { "preset": "random", 
/**
 * The draw's seed.
 */
seed: number, } | { "preset": "custom" };

export type TargetInterspace = "L2-L3" | "L3-L4" | "L4-L5";

export type Approach = "midline" | "paramedian";

export type Sex = "female" | "male";

export type Difficulty = { 
/**
 * The patient.
 */
patient: PatientPreset, 
/**
 * The patient's sex; absent, drawn from the attempt's seed.
 */
sex: Sex | null, 
/**
 * The spine's flexion, 0 (straight: narrow interspaces) to 1 (fully flexed).
 */
spine_flexion: number, 
/**
 * The interspace the attempt aims at.
 */
interspace: TargetInterspace, 
/**
 * The approach the attempt takes (its challenges follow it).
 */
approach: Approach, 
/**
 * The aids on.
 */
aids: VisualAids, 
/**
 * Whether the model has a false loss of resistance (the server builds the model with it).
 */
false_lor: boolean, 
/**
 * The chance, 0 to 1, that the catheter meets a vein (blood in the catheter).
 */
blood_probability: number, };

export type Probing = "none" | "intermittent" | "continuous";

export type PressureCheck = { 
/**
 * When it began, s from the attempt's first sample.
 */
t_s: number, 
/**
 * How long the plunger was held, s.
 */
held_s: number, 
/**
 * The tissue at the tip when it began (the stack's name for it), if any.
 */
layer: string | null, 
/**
 * The needle's depth when it began, mm.
 */
depth_mm: number, 
/**
 * How far the needle went in while the plunger was held, mm: about 0 for a check at a stop,
 * the distance covered for the continuous technique.
 */
advanced_mm: number, 
/**
 * The plunger's largest force during the check, N.
 */
peak_force_n: number, 
/**
 * Its force at the release, N.
 */
end_force_n: number, };

export type Metrics = { 
/**
 * From the first skin entry to the epidural space, s.
 */
time_to_epidural_s: number | null, 
/**
 * Plunger presses with the syringe fitted, in the tissue.
 */
pressure_checks: number, 
/**
 * Continuous or intermittent.
 */
probing: Probing, 
/**
 * Past the epidural space's top, mm.
 */
overshoot_mm: number | null, 
/**
 * Entries into bone.
 */
bone_contacts: number, 
/**
 * Withdraw-and-re-advance on one track.
 */
redirections: number, 
/**
 * Skin entries after the first.
 */
reinsertions: number, 
/**
 * Whether the dura was punctured.
 */
dural_puncture: boolean, 
/**
 * The entry point on the skin's plane, mm.
 */
entry_mm: [number, number, number] | null, 
/**
 * Its distance from the midline, mm.
 */
entry_from_midline_mm: number | null, 
/**
 * Its distance from the target interspace along the spine, mm.
 */
entry_from_interspace_mm: number | null, 
/**
 * The vertical angle at the skin, degrees.
 */
vertical_deg: number | null, 
/**
 * The horizontal angle at the skin, degrees.
 */
horizontal_deg: number | null, 
/**
 * How far the vertical angle was outside 10-15 degrees.
 */
vertical_deviation_deg: number | null, 
/**
 * How far the horizontal angle was from 0.
 */
horizontal_deviation_deg: number | null, 
/**
 * The largest model force on a needle, N.
 */
peak_force_n: number, 
/**
 * The attempt's length, s.
 */
duration_s: number, 
/**
 * The pressure checks, in order (the first [`MAX_CHECKS`]; absent from summaries stored
 * before they were kept).
 */
checks: Array<PressureCheck>, };

export type Summary = { 
/**
 * The mode.
 */
mode: Mode, 
/**
 * How it ended.
 */
outcome: AttemptOutcome, 
/**
 * The points earned, penalties included.
 */
points: number, 
/**
 * The difficulty's multiplier.
 */
multiplier: number, 
/**
 * `max(points, 0) * multiplier`, rounded; 0 after a dural puncture.
 */
score: number, 
/**
 * Challenges completed (penalties that happened included), in the file's order.
 */
completed: Array<ChallengeResult>, 
/**
 * Challenges failed, with why.
 */
failed: Array<ChallengeResult>, 
/**
 * Challenges neither completed nor failed (penalties that did not happen are not listed).
 */
missed: Array<ChallengeResult>, 
/**
 * The mode's challenges the approach cannot complete (their points are made up by the
 * multiplier), each with the reason.
 */
not_applicable: Array<ChallengeResult>, 
/**
 * The aids that were on.
 */
aids: VisualAids, 
/**
 * The whole difficulty.
 */
difficulty: Difficulty, 
/**
 * Whether the catheter met a vein.
 */
blood_in_catheter: boolean, 
/**
 * The metrics.
 */
metrics: Metrics, };

export type Badge = "first_success" | "first_epidural_without_bone" | "ten_clean_in_a_row" | "competent_guided" | "competent_reduced" | "competent_unaided";

export type Earned = { 
/**
 * The badge.
 */
badge: Badge, 
/**
 * The index in the history of the attempt that earned it.
 */
attempt: number, };

export type Record = { 
/**
 * The level (`guided`, `reduced`, `unaided`), or the levels joined by `+`.
 */
level: string, 
/**
 * Needle attempts at it, in all.
 */
attempts: number, 
/**
 * The 1-based attempt (at this level) at which its CUSUM crossed the competence line.
 */
competent_at: number | null, 
/**
 * How many of the latest attempts the rates below are over (at most the window asked).
 */
recent: number, 
/**
 * The share of those that reached their goal; null without any.
 */
success_rate: number | null, 
/**
 * Dural punctures per attempt among them.
 */
dural_punctures_per_attempt: number | null, 
/**
 * Bone contacts per attempt among them.
 */
bone_contacts_per_attempt: number | null, };

export type NextTitle = { 
/**
 * The title.
 */
title: string, 
/**
 * What is missing, such as "a success rate of 80 % over the last 10 unaided attempts (now 60 %)".
 */
needs: Array<string>, };

export type Status = { 
/**
 * The title the record earns now.
 */
title: string, 
/**
 * Its place among the titles, 0 for the first: what orders trainees by standing.
 */
rank: number, 
/**
 * The next title and what it needs; null at the last.
 */
next_title: NextTitle | null, 
/**
 * The record at each level, easiest first, over the last 10 attempts at it.
 */
records: Array<Record>, 
/**
 * Badges earned, in the order earned.
 */
badges: Array<Earned>, 
/**
 * Clean attempts at the end of the history, in a row.
 */
clean_streak: number, 
/**
 * The sum of every attempt's score: shown, never ranked.
 */
total_score: number, };

export type Interspace = { 
/**
 * Such as `L3-L4`.
 */
name: string, 
/**
 * Its centre on the skin, `y`, mm.
 */
y_mm: number, };

export type SpinousProcess = { 
/**
 * `L1` to `L5`.
 */
vertebra: string, 
/**
 * Its centre's `y` at the skin's depth (the box shifts cephalad with depth), mm.
 */
y_mm: number, 
/**
 * Half its length along `y`, mm.
 */
half_length_mm: number, 
/**
 * Half its width along `x`, mm.
 */
half_width_mm: number, 
/**
 * Depth of its tip under the skin, mm.
 */
tip_depth_mm: number, 
/**
 * Depth where it joins the laminae, mm.
 */
base_depth_mm: number, };

export type Marker = { 
/**
 * `L3` or `L4`.
 */
vertebra: string, 
/**
 * Where, on the skin over the process, mm.
 */
position_mm: [number, number, number], };

export type Bone = { "spinous_process": number } | "lamina" | "articular_process" | "transverse_process" | "pedicle" | "vertebral_body" | "sacrum";

export type BoneShape = { "kind": "box", 
/**
 * Its centre, mm.
 */
centre_mm: [number, number, number], 
/**
 * Its local `x`, `y` and `z` axes in the patient frame (unit vectors).
 */
axes: [[number, number, number], [number, number, number], [number, number, number]], 
/**
 * Half its extents along them, mm.
 */
half_extents_mm: [number, number, number], } | { "kind": "capsule", 
/**
 * One end, mm.
 */
a_mm: [number, number, number], 
/**
 * The other, mm.
 */
b_mm: [number, number, number], 
/**
 * The ball's radius, mm.
 */
radius_mm: number, };

export type BonePiece = { 
/**
 * What bone.
 */
bone: Bone, 
/**
 * Of which vertebra: `L1` to `L5`, or `S1`.
 */
vertebra: string, 
/**
 * Its shape.
 */
shape: BoneShape, };

export type Anatomy = { 
/**
 * The patient's scale factor (eq. (2)).
 */
scale_factor: number, 
/**
 * The spine's flexion, 0 (straight) to 1 (fully flexed).
 */
flexion: number, 
/**
 * The interspace the procedure aims at.
 */
target_interspace: string, 
/**
 * The channel's cephalad tilt, degrees.
 */
gap_tilt_deg: number, 
/**
 * The gap between two processes along `y`, mm.
 */
gap_mm: number, 
/**
 * The interspaces, cephalad first.
 */
interspaces: Array<Interspace>, 
/**
 * The spinous processes, cephalad first.
 */
spinous_processes: Array<SpinousProcess>, 
/**
 * The tutorial's markers.
 */
markers: Array<Marker>, 
/**
 * The laminae's depth band (the flavum's), mm.
 */
lamina_depth_mm: [number, number], 
/**
 * The interlaminar window's half width along `x`, mm.
 */
interlaminar_half_width_mm: number, 
/**
 * The laminae's half span along `x`, mm.
 */
lamina_half_span_mm: number, 
/**
 * How far the processes raise the skin, mm.
 */
bump_height_mm: number, 
/**
 * The bumps' spread along `y` and `x` (Gaussian sigmas), mm.
 */
bump_sigma_mm: [number, number], 
/**
 * Where Tuffier's line (between the tops of the iliac crests) crosses the midline, `y`, mm:
 * drawn per patient from the session's seed, about L4-L5 (lower in women), between L3-L4
 * and L5-S1.
 */
tuffier_y_mm: number, 
/**
 * The patient's sex (absent in a recording made before it).
 */
sex: Sex | null, 
/**
 * The iliac crests' tops, `x` either side, mm.
 */
crest_x_mm: number, 
/**
 * How far the crests raise the skin, mm (0 for a recording made before them).
 */
crest_height_mm: number, 
/**
 * The spine's bone as the model has it (empty for a recording made before the spine).
 */
bones: Array<BonePiece>, };

export type PatientSpec = { 
/**
 * Weight, kg (30-250).
 */
weight_kg: number, 
/**
 * Height, m (1.2-2.2).
 */
height_m: number, 
/**
 * Age, years (14-100).
 */
age_years: number, };

export type Tip = "beveled" | "coned" | "triangular";

export type SessionOptions = { 
/**
 * A false loss of resistance somewhere before the epidural space.
 */
false_lor: boolean, 
/**
 * The needle's gauge: `16G`, `17G` or `18G`.
 */
gauge: string, 
/**
 * The needle's tip.
 */
tip: Tip, 
/**
 * The seed of the session's pressure draws; the server picks one when absent.
 */
seed: number | null, 
/**
 * The visual aids on (fewer aids, a higher score multiplier).
 */
aids: VisualAids, 
/**
 * The spine's flexion, 0 (straight: narrow interspaces) to 1 (fully flexed).
 */
spine_flexion: number, 
/**
 * The interspace the attempt aims at: `L2-L3`, `L3-L4` (the default, the thesis's) or
 * `L4-L5`.
 */
interspace: TargetInterspace, 
/**
 * The approach: `midline` (the default, the thesis's) or `paramedian`; the challenges that
 * name a ligament the paramedian path does not cross are not applicable on it.
 */
approach: Approach, 
/**
 * The patient's sex, `female` or `male` (Tuffier's line lies lower in women); absent, the
 * session's seed draws it.
 */
sex: Sex | null, 
/**
 * The chance, 0 to 1, that the catheter meets a vein (blood in the catheter).
 */
blood_probability: number, 
/**
 * A practice attempt: the sliders stay free during it, and no board, title or learning
 * curve counts it (its level is stored as `practice`). Absent: a scored attempt, whose
 * settings are fixed from its start to its end.
 */
practice: boolean, };

export type InfluencesMsg = { 
/**
 * The restriction spring.
 */
stiffness: number, 
/**
 * Velocity damping.
 */
damping: number, 
/**
 * Friction on the skin at rest.
 */
static_friction: number, 
/**
 * Friction on the skin, moving.
 */
dynamic_friction: number, 
/**
 * How much of each layer's pop is kept.
 */
pop_through: number, 
/**
 * Shaft friction in the track, slow.
 */
punctured_static_friction: number, 
/**
 * Shaft friction in the track, moving.
 */
punctured_dynamic_friction: number, 
/**
 * The needle's bending term.
 */
bending: number, };

export type ClientMessage = { "type": "hello", 
/**
 * Must be [`VERSION`].
 */
version: number, 
/**
 * Control or watch.
 */
role: Role, 
/**
 * State frames per second, 30 to 240 (default 120).
 */
rate_hz: number | null, } | { "type": "start_session", 
/**
 * The trainee's name or alias.
 */
trainee: string, 
/**
 * The patient.
 */
patient: PatientSpec, 
/**
 * The mode, such as `needle_insertion` (the trainer issue defines them).
 */
mode: string, 
/**
 * Options.
 */
options: SessionOptions, } | { "type": "end_session", } | { "type": "set_tool", 
/**
 * The new one.
 */
tool: Tool, } | { "type": "set_syringe", 
/**
 * Fitted or not.
 */
fitted: boolean, 
/**
 * What the syringe fitted holds; absent: what the last one held (saline at first).
 */
contents?: SyringeContents, } | { "type": "set_plunger", 
/**
 * Pressed or not.
 */
pressed: boolean, 
/**
 * How hard the simulated thumb presses, 0 to 1 (a gamepad trigger's travel); absent: a
 * full press.
 */
press?: number, } | { "type": "set_influences", 
/**
 * The new influences.
 */
influences: InfluencesMsg, } | { "type": "mark", } | { "type": "rotate_bevel", 
/**
 * Signed, degrees (-180 to 180).
 */
deg: number, } | { "type": "advance_catheter", 
/**
 * How far, mm (0 to 50).
 */
mm: number, } | { "type": "withdraw_catheter", 
/**
 * How far, mm (0 to 50).
 */
mm: number, } | { "type": "remove_needle", } | { "type": "fix_catheter", } | { "type": "hand_target", 
/**
 * Tip position, mm, patient frame.
 */
position_mm: [number, number, number], 
/**
 * The needle's vertical angle, degrees.
 */
vertical_deg: number, 
/**
 * The needle's horizontal angle, degrees.
 */
horizontal_deg: number, 
/**
 * Buttons held: bit 0 button 1, bit 1 button 2.
 */
buttons: number, };

export type ForceParts = { 
/**
 * Their sum.
 */
axial_n: number, 
/**
 * Eq. (3), before a layer's puncture.
 */
stiffness_n: number, 
/**
 * Eq. (4), friction and cutting at a punctured front.
 */
cutting_friction_n: number, 
/**
 * The shaft's friction in the track.
 */
shaft_friction_n: number, 
/**
 * Velocity damping.
 */
damping_n: number, 
/**
 * Eq. (5)'s bending term.
 */
bending_n: number, };

export type StageMsg = "pre" | "post";

export type SyringeContents = "saline" | "air";

export type SyringeState = { 
/**
 * What it holds.
 */
contents: SyringeContents, 
/**
 * The barrel's pressure above atmospheric, kPa: the gauge.
 */
pressure_kpa: number, 
/**
 * The plunger's travel into the barrel since the syringe was fitted, mm (negative: drawn
 * back).
 */
plunger_mm: number, 
/**
 * The space in front of the plunger, mL.
 */
barrel_ml: number, 
/**
 * The contents' force on the thumb, N (the barrel's pressure times the plunger's area).
 */
force_n: number, 
/**
 * What has left through the needle since it was fitted, mL.
 */
injected_ml: number, };

export type LiveSample = { 
/**
 * The servo tick (wraps after 49 days).
 */
tick: number, 
/**
 * When.
 */
time: Time, 
/**
 * Whether the tip is under the skin.
 */
in_tissue: boolean, 
/**
 * The needle tip, mm.
 */
tip_mm: [number, number, number], 
/**
 * The needle's direction (unit, hub to tip).
 */
direction: [number, number, number], 
/**
 * Depth along the insertion axis, mm.
 */
depth_mm: number, 
/**
 * The deepest depth on this track, mm.
 */
front_mm: number, 
/**
 * The tissue at the tip (snake_case), or null outside.
 */
layer: string | null, 
/**
 * Its stage.
 */
stage: StageMsg, 
/**
 * The model's axial force and its parts.
 */
force: ForceParts, 
/**
 * The model's force on the needle, N.
 */
model_force_n: [number, number, number], 
/**
 * The force the device renders, N, device frame.
 */
rendered_force_n: [number, number, number], 
/**
 * The needle's vertical angle, degrees (target 10-15).
 */
vertical_deg: number, 
/**
 * The needle's horizontal angle, degrees (target about 0).
 */
horizontal_deg: number, 
/**
 * The saline gauge, kPa, while the plunger is held; null otherwise.
 */
pressure_kpa: number | null, 
/**
 * Buttons held.
 */
buttons: number, 
/**
 * Whether the saline syringe is fitted.
 */
syringe_fitted: boolean, 
/**
 * Whether the plunger is pressed.
 */
plunger_pressed: boolean, 
/**
 * The syringe, while one is fitted (recordings made before the physical syringe have none).
 */
syringe?: SyringeState, 
/**
 * The instrument in hand.
 */
tool: Tool, 
/**
 * The safety layer's gain (0 to 1).
 */
safety_gain: number, };

export type SampleColumns = { 
/**
 * The first sample's time.
 */
t0: Time, 
/**
 * Each sample's time after `t0`, ms.
 */
dt_ms: Array<number>, 
/**
 * Depth, mm.
 */
depth_mm: Array<number>, 
/**
 * Axial model force, N.
 */
force_n: Array<number>, 
/**
 * Saline gauge, kPa (0 when the plunger is not held).
 */
pressure_kpa: Array<number>, };

export type Health = { 
/**
 * Ticks since start.
 */
ticks: number, 
/**
 * Ticks later than 1.5 ms.
 */
late_ticks: number, 
/**
 * Samples the server had no room for.
 */
dropped_samples: number, 
/**
 * The tick period's 99th percentile, us.
 */
period_p99_us: number, 
/**
 * Events this client missed because it was slow (it then gets a fresh snapshot).
 */
events_lagged: number, 
/**
 * Whether the servo loop is running; false once it has stopped (the device failed, or a
 * replay reached the recording's end).
 */
loop_running: boolean, };

export type EventKind = "contact" | "puncture" | "entered_layer" | "loss_of_resistance" | "dural_puncture" | "bone_contact" | "false_loss_of_resistance" | "exit" | "session_started" | "session_ended";

export type Event = { 
/**
 * What.
 */
kind: EventKind, 
/**
 * When.
 */
time: Time, 
/**
 * The depth, mm.
 */
depth_mm: number, 
/**
 * The layer concerned, if any.
 */
layer: string | null, 
/**
 * A sentence for the log and the HUD.
 */
detail: string, };

export type LayerMsg = { 
/**
 * snake_case name.
 */
name: string, 
/**
 * Depth of its top, mm.
 */
top_mm: number, 
/**
 * Thickness, mm.
 */
thickness_mm: number, };

export type PatientView = { 
/**
 * The measures.
 */
patient: PatientSpec, 
/**
 * Eq. (2)'s scale factor.
 */
scale_factor: number, 
/**
 * Body-mass index, kg/m^2.
 */
bmi: number, 
/**
 * The scaled stack.
 */
layers: Array<LayerMsg>, 
/**
 * Skin to epidural space, mm.
 */
dse_mm: number, };

export type TissueRun = { 
/**
 * The tissue (snake_case): a stack layer's name, `thoracolumbar_fascia` or
 * `paraspinal_muscle`.
 */
tissue: string, 
/**
 * Where along the path it begins, mm from the entry.
 */
start_mm: number, 
/**
 * Where it ends, mm from the entry.
 */
end_mm: number, };

export type TissuePath = { 
/**
 * The sample it was cast at.
 */
time: Time, 
/**
 * Where the track met the skin, mm.
 */
entry_mm: [number, number, number], 
/**
 * The axis it was cast along (unit, into the body).
 */
axis: [number, number, number], 
/**
 * The runs, in order from the entry, each ending where the next begins.
 */
runs: Array<TissueRun>, };

export type Outcome = "running" | "ended" | "interrupted";

export type SessionView = { 
/**
 * The session's number on this station.
 */
id: number, 
/**
 * Trainee.
 */
trainee: string, 
/**
 * Mode.
 */
mode: string, 
/**
 * Options.
 */
options: SessionOptions, 
/**
 * The patient.
 */
patient: PatientView, 
/**
 * When it started.
 */
started: Time, 
/**
 * Where it stands.
 */
outcome: Outcome, };

export type DeviceView = { 
/**
 * `sim`, `touch` or `replay`.
 */
backend: string, 
/**
 * Model name.
 */
model: string, 
/**
 * Serial number.
 */
serial: string, 
/**
 * Nominal maximum force, N.
 */
nominal_max_force_n: number, 
/**
 * Continuous maximum force, N.
 */
max_continuous_force_n: number, 
/**
 * Maximum stable stiffness, N/mm.
 */
max_stiffness_n_per_mm: number, };

export type ServerMessage = { "type": "welcome", 
/**
 * The protocol version.
 */
version: number, 
/**
 * The role granted.
 */
role: Role, 
/**
 * The state frame rate granted, Hz.
 */
rate_hz: number, 
/**
 * The device.
 */
device: DeviceView, } | { "type": "snapshot", 
/**
 * The session, if one is running.
 */
session: SessionView | null, 
/**
 * Its events so far (the most recent 500).
 */
events: Array<Event>, 
/**
 * The trainer's state in the running session.
 */
trainer: TrainerState | null, 
/**
 * The patient's spine and markers in the running session.
 */
anatomy: Anatomy | null, } | { "type": "session", 
/**
 * The session.
 */
session: SessionView, 
/**
 * The patient's spine and markers.
 */
anatomy: Anatomy | null, } | { "type": "trainer", 
/**
 * A challenge completed or failed, a new step, guidance or a warning.
 */
event: TrainerEvent, 
/**
 * The trainer's state.
 */
state: TrainerState, } | { "type": "trainer_state", 
/**
 * The trainer's state.
 */
state: TrainerState, } | { "type": "summary", 
/**
 * The session.
 */
session: number, 
/**
 * Score, challenges, metrics, and the aids that were on.
 */
summary: Summary, 
/**
 * The trainee's titles and badges, this attempt included.
 */
status: Status, } | { "type": "state", 
/**
 * The latest sample.
 */
sample: LiveSample, 
/**
 * The samples since the previous frame.
 */
recent: SampleColumns, 
/**
 * The loop's health.
 */
health: Health, } | { "type": "event", 
/**
 * What.
 */
event: Event, } | { "type": "tissue_path", 
/**
 * The path.
 */
path: TissuePath, } | { "type": "error", 
/**
 * A stable code: `bad_message`, `not_controller`, `bad_value`, `rate_limited`.
 */
code: string, 
/**
 * What was wrong, in a sentence.
 */
message: string, };

export const PROTOCOL_VERSION = 1;
