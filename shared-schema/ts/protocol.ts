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

export type Tool = "tuohy" | "anaesthetic_syringe";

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
seed: number | null, };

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
fitted: boolean, } | { "type": "set_plunger", 
/**
 * Pressed or not.
 */
pressed: boolean, } | { "type": "set_influences", 
/**
 * The new influences.
 */
influences: InfluencesMsg, } | { "type": "hand_target", 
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
events: Array<Event>, } | { "type": "state", 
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
event: Event, } | { "type": "error", 
/**
 * A stable code: `bad_message`, `not_controller`, `bad_value`, `rate_limited`.
 */
code: string, 
/**
 * What was wrong, in a sentence.
 */
message: string, };

export const PROTOCOL_VERSION = 1;
