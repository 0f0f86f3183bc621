//! The loss-of-resistance syringe in the servo tick: the simulated thumb pressing the plunger
//! while the simulated hand inserts the needle, the barrel's pressure as the gauge, the plunger
//! standing firm in the ligaments and giving way in the epidural space, air bouncing back, and a
//! syringe refilled each time it is fitted.

#![allow(clippy::unwrap_used)] // a test that cannot unwrap has failed

mod common;

use common::model;

use std::sync::{Arc, Mutex};

use nalgebra::{UnitQuaternion, Vector3};
use tuohy_haptics::clock::FakeClock;
use tuohy_haptics::device::{Device, DeviceCommand, DeviceError, DeviceFacts, DeviceState};
use tuohy_haptics::render::{FaultCause, SafetyState};
use tuohy_haptics::servo::{
    Command, Sample, Servo, ServoChannels, ServoConfig, StopReason, TickOutcome,
};
use tuohy_haptics::sim::{HandParams, Script, SimDevice};
use tuohy_model::NeedleAngles;
use tuohy_model::syringe::Contents;

/// The loop, its rings, its clock, and the tissues' names by index.
fn servo() -> (Servo<FakeClock>, ServoChannels, FakeClock, Vec<String>) {
    let clock = FakeClock::at(1_000_000_000);
    let m = model();
    let names = (0..32)
        .map(|i| m.layer_name(i).to_owned())
        .take_while(|n| !n.is_empty())
        .collect();
    let (s, ch) = Servo::new(
        clock.clone(),
        m,
        &SimDevice::touch_like_facts(),
        ServoConfig::default(),
    )
    .unwrap();
    (s, ch, clock, names)
}

fn tick(
    s: &mut Servo<FakeClock>,
    ch: &mut ServoChannels,
    clock: &FakeClock,
    dev: &mut SimDevice,
) -> Sample {
    clock.advance(1_000_000);
    assert_eq!(s.tick(dev), TickOutcome::Continue);
    let mut last = None;
    while let Ok(sample) = ch.samples.pop() {
        last = Some(sample);
    }
    last.unwrap()
}

fn layer<'a>(s: &Sample, names: &'a [String]) -> &'a str {
    s.model
        .layer
        .filter(|_| s.model.in_tissue)
        .map_or("", |i| names[i].as_str())
}

/// A midline insertion to a few mm past the space at 5 mm/s; the syringe (`contents`) is fitted
/// and the thumb presses once the tip is in the interspinous ligament. Every sample from then on.
fn insertion_pressing(contents: Contents, press: f64) -> (Vec<Sample>, Vec<String>) {
    let (mut s, mut ch, clock, names) = servo();
    let depth = model().stack().dse_mm() + 4.0;
    let angles = NeedleAngles {
        vertical_deg: 10.0,
        horizontal_deg: 0.0,
    };
    let mut dev = SimDevice::scripted(
        HandParams::default(),
        Script::insertion(Vector3::zeros(), angles, depth, 5.0, 1.0),
    );
    let mut out = Vec::new();
    for _ in 0..60_000 {
        let x = tick(&mut s, &mut ch, &clock, &mut dev);
        if out.is_empty() && layer(&x, &names) == "interspinous_ligament" {
            ch.commands.push(Command::SetContents(contents)).unwrap();
            ch.commands.push(Command::SetSyringe(true)).unwrap();
            ch.commands.push(Command::SetPress(press)).unwrap();
            ch.commands.push(Command::SetPlunger(true)).unwrap();
        }
        if x.syringe_fitted {
            out.push(x);
        }
        if out.len() > 1 && layer(&x, &names) == "epidural_space" {
            let entered = out
                .iter()
                .position(|y| layer(y, &names) == "epidural_space")
                .unwrap();
            if out.len() > entered + 600 {
                break;
            }
        }
    }
    (out, names)
}

#[test]
fn the_thumbs_plunger_stands_firm_in_the_flavum_and_gives_way_in_the_space() {
    let (samples, names) = insertion_pressing(Contents::Saline, 1.0);
    let entered = samples
        .iter()
        .position(|y| layer(y, &names) == "epidural_space")
        .expect("the needle reaches the epidural space");
    let flavum: Vec<&Sample> = samples[..entered]
        .iter()
        .filter(|y| layer(y, &names) == "ligamentum_flavum")
        .collect();
    assert!(flavum.len() > 300, "{} ticks in the flavum", flavum.len());
    let last = &flavum[flavum.len() - 100..];
    let before_n = last.iter().map(|y| y.syringe.force_n).sum::<f64>() / 100.0;
    let after: Vec<f64> = samples[entered + 300..entered + 500]
        .iter()
        .map(|y| y.syringe.force_n)
        .collect();
    let after_n = after.iter().sum::<f64>() / after.len() as f64;
    let drop = 1.0 - after_n / before_n;
    // The thumb's full press (12 N) on saline in a ligament: the plunger meets nearly all of it.
    assert!(
        before_n > 9.0,
        "the flavum pushes back with only {before_n} N"
    );
    assert!(
        drop >= 0.70,
        "the force falls by {:.0} % ({before_n} -> {after_n} N)",
        drop * 100.0
    );
    // The gauge is the barrel: pressure times the plunger's area is the force.
    let y = last[50];
    assert!(
        (y.syringe.force_n - y.syringe.pressure_kpa * 0.1651).abs() < 0.01,
        "{y:?}"
    );
    // Firm: a fraction of a millimetre over the flavum; then it runs in.
    let firm = last[99].syringe.plunger_mm - flavum[0].syringe.plunger_mm;
    let runs = samples[entered + 500].syringe.plunger_mm - samples[entered].syringe.plunger_mm;
    assert!(firm < 0.5, "the plunger went {firm} mm in the flavum");
    assert!(
        runs > 2.0,
        "the plunger went only {runs} mm in the space's first 500 ms"
    );
    assert!(samples[entered + 500].syringe.injected_ml > 0.3);
    assert!(
        samples
            .iter()
            .all(|y| y.syringe_contents == Contents::Saline)
    );
}

#[test]
fn air_bounces_back_when_the_thumb_lets_go_and_saline_does_not() {
    let rebound = |contents| {
        let (mut s, mut ch, clock, names) = servo();
        // The hand holds the needle in the interspinous ligament.
        let depth = model().stack().dse_mm() - 12.0;
        let angles = NeedleAngles {
            vertical_deg: 10.0,
            horizontal_deg: 0.0,
        };
        let mut dev = SimDevice::scripted(
            HandParams::default(),
            Script::insertion(Vector3::zeros(), angles, depth, 5.0, 30.0),
        );
        let mut x = tick(&mut s, &mut ch, &clock, &mut dev);
        while layer(&x, &names) != "interspinous_ligament"
            || x.model.axial_velocity_mm_s.abs() > 0.01
        {
            x = tick(&mut s, &mut ch, &clock, &mut dev);
        }
        ch.commands.push(Command::SetContents(contents)).unwrap();
        ch.commands.push(Command::SetSyringe(true)).unwrap();
        ch.commands.push(Command::SetPlunger(true)).unwrap();
        let pressed: Vec<Sample> = (0..500)
            .map(|_| tick(&mut s, &mut ch, &clock, &mut dev))
            .collect();
        ch.commands.push(Command::SetPlunger(false)).unwrap();
        let released: Vec<Sample> = (0..500)
            .map(|_| tick(&mut s, &mut ch, &clock, &mut dev))
            .collect();
        assert!(
            pressed
                .iter()
                .chain(&released)
                .all(|y| layer(y, &names) == "interspinous_ligament")
        );
        let deepest = pressed.last().unwrap().syringe.plunger_mm;
        let back = deepest - released.last().unwrap().syringe.plunger_mm;
        (deepest, back)
    };
    let (air_in, air_back) = rebound(Contents::Air);
    let (saline_in, saline_back) = rebound(Contents::Saline);
    // Air compresses under the thumb and gives most of it back; saline hardly moves at all.
    assert!(air_in > 3.0, "the air compressed by only {air_in} mm");
    assert!(
        air_back > 0.5 * air_in,
        "air gave back {air_back} of {air_in} mm"
    );
    assert!(saline_in < 0.2, "saline went {saline_in} mm in a ligament");
    assert!(saline_back < 0.05, "saline came back {saline_back} mm");
}

#[test]
fn each_syringe_fitted_is_full_and_without_one_nothing_is_pressed() {
    let (mut s, mut ch, clock, _) = servo();
    let mut dev = SimDevice::new(HandParams::default());
    // Outside the body, a pressed plunger empties the syringe into the air.
    ch.commands.push(Command::SetSyringe(true)).unwrap();
    ch.commands.push(Command::SetPlunger(true)).unwrap();
    let mut x = tick(&mut s, &mut ch, &clock, &mut dev);
    for _ in 0..1000 {
        x = tick(&mut s, &mut ch, &clock, &mut dev);
    }
    assert!(x.syringe.injected_ml > 1.0, "{:?}", x.syringe);
    ch.commands.push(Command::SetSyringe(false)).unwrap();
    let off = tick(&mut s, &mut ch, &clock, &mut dev);
    assert!(!off.syringe_fitted);
    assert_eq!(off.syringe.force_n, 0.0);
    assert_eq!(off.syringe.plunger_mm, 0.0);
    ch.commands.push(Command::SetPlunger(false)).unwrap();
    ch.commands.push(Command::SetSyringe(true)).unwrap();
    let refit = tick(&mut s, &mut ch, &clock, &mut dev);
    assert!(refit.syringe_fitted);
    assert_eq!(refit.syringe.injected_ml, 0.0);
    assert!(
        (refit.syringe.barrel_ml - 4.0).abs() < 1e-6,
        "{:?}",
        refit.syringe
    );
}

/// What the two devices were asked, in order, shared by both wrappers.
type Log = Arc<Mutex<Vec<(&'static str, &'static str)>>>;

/// A simulated device that logs its calls, keeps what it was sent, and fails where told.
struct Logged {
    name: &'static str,
    inner: SimDevice,
    log: Log,
    written: Vec<Vector3<f64>>,
    reads: usize,
    fatal_at: Option<usize>,
    force_error_at: Option<usize>,
}

impl Logged {
    fn new(name: &'static str, inner: SimDevice, log: &Log) -> Self {
        Self {
            name,
            inner,
            log: Arc::clone(log),
            written: Vec::new(),
            reads: 0,
            fatal_at: None,
            force_error_at: None,
        }
    }
}

impl Device for Logged {
    fn facts(&self) -> &DeviceFacts {
        self.inner.facts()
    }

    fn read(&mut self, t_ns: u64) -> Result<DeviceState, DeviceError> {
        self.log.lock().unwrap().push((self.name, "read"));
        self.reads += 1;
        if self.fatal_at == Some(self.reads) {
            return Err(DeviceError::Fatal(
                "injected: the syringe's Touch went away".into(),
            ));
        }
        self.inner.read(t_ns)
    }

    fn write(&mut self, force_n: Vector3<f64>) -> Result<(), DeviceError> {
        self.log.lock().unwrap().push((self.name, "write"));
        self.written.push(force_n);
        self.inner.write(force_n)?;
        if self.force_error_at == Some(self.reads) {
            return Err(DeviceError::Force("injected: exceeded max force"));
        }
        Ok(())
    }
}

fn two_devices() -> (
    Servo<FakeClock>,
    ServoChannels,
    FakeClock,
    Vec<String>,
    Logged,
    Logged,
    Log,
) {
    let (mut s, ch, clock, names) = servo();
    s.hold_syringe_with(&SimDevice::touch_like_facts());
    let depth = model().stack().dse_mm() + 4.0;
    let angles = NeedleAngles {
        vertical_deg: 10.0,
        horizontal_deg: 0.0,
    };
    let log = Log::default();
    let needle = Logged::new(
        "needle",
        SimDevice::scripted(
            HandParams::default(),
            Script::insertion(Vector3::zeros(), angles, depth, 5.0, 1.0),
        ),
        &log,
    );
    // The syringe's stylus at rest, pointing into the barrel (-z).
    let syringe = Logged::new("syringe", SimDevice::new(HandParams::default()), &log);
    (s, ch, clock, names, needle, syringe, log)
}

fn tick_pair(
    s: &mut Servo<FakeClock>,
    ch: &mut ServoChannels,
    clock: &FakeClock,
    needle: &mut Logged,
    syringe: &mut Logged,
) -> (TickOutcome, Option<Sample>) {
    clock.advance(1_000_000);
    let outcome = s.tick_pair(needle, syringe);
    let mut last = None;
    while let Ok(sample) = ch.samples.pop() {
        last = Some(sample);
    }
    (outcome, last)
}

#[test]
fn a_second_device_on_the_plunger_feels_the_flavum_as_a_wall_and_the_space_give_way() {
    let (mut s, mut ch, clock, names, mut needle, mut syringe, log) = two_devices();
    let mut samples = Vec::new();
    for _ in 0..60_000 {
        let (outcome, x) = tick_pair(&mut s, &mut ch, &clock, &mut needle, &mut syringe);
        assert_eq!(outcome, TickOutcome::Continue);
        let x = x.unwrap();
        if samples.is_empty() && layer(&x, &names) == "interspinous_ligament" {
            ch.commands.push(Command::SetSyringe(true)).unwrap();
            // The thumb pushes the stylus 8 mm into the barrel and keeps pushing.
            syringe.inner.command(&DeviceCommand::HandTarget {
                position_mm: Vector3::new(0.0, 0.0, -8.0),
                rotation: UnitQuaternion::identity(),
                buttons: 0,
            });
        }
        if x.syringe_fitted {
            samples.push((x, *syringe.written.last().unwrap()));
        }
        if samples
            .iter()
            .filter(|(y, _)| layer(y, &names) == "epidural_space")
            .count()
            > 1000
        {
            break;
        }
    }
    // Each tick: both read, then both written, needle first.
    let l = log.lock().unwrap();
    assert_eq!(
        l[l.len() - 4..],
        [
            ("needle", "read"),
            ("syringe", "read"),
            ("needle", "write"),
            ("syringe", "write")
        ]
    );
    drop(l);
    let entered = samples
        .iter()
        .position(|(y, _)| layer(y, &names) == "epidural_space")
        .expect("the needle reaches the space");
    let flavum: Vec<f64> = samples[..entered]
        .iter()
        .filter(|(y, _)| layer(y, &names) == "ligamentum_flavum")
        .map(|(_, f)| f.z)
        .collect();
    let before = flavum[flavum.len() - 50..].iter().sum::<f64>() / 50.0;
    let after = samples[entered + 500..entered + 1000]
        .iter()
        .map(|(_, f)| f.z)
        .sum::<f64>()
        / 500.0;
    // The flavum holds the plunger: the device pushes against its own stiffest wall, up to its
    // peak force (3.3 N), outwards (+z, back towards the thumb).
    assert!(
        before > 3.0 && before <= 3.3 + 1e-9,
        "{before} N in the flavum"
    );
    // The space takes the saline: the plunger runs in ahead of the stylus and the force falls
    // towards the space's own 8.5 kPa on the plunger (1.4 N), as fast as the needle lets the
    // saline out through the hand's spring and the coupling's in series (a hand that stops
    // pushing feels the rest).
    assert!(
        after < 0.7 * before,
        "{after} N in the space against {before} N in the flavum"
    );
    let last = samples.last().unwrap().1.z;
    assert!(last < after && last > 1.4, "{last} N at the end");
    let (y, _) = &samples[entered + 999];
    assert!(y.plunger_pressed && y.syringe_device.is_some());
    assert!(
        y.syringe.plunger_mm > samples[entered].0.syringe.plunger_mm + 1.0,
        "{:?}",
        y.syringe
    );
}

#[test]
fn a_fault_on_the_syringes_device_zeroes_both_and_a_failure_stops_the_loop() {
    let (mut s, mut ch, clock, _, mut needle, mut syringe, _) = two_devices();
    // Into the tissue, the syringe fitted and pressed, then the syringe's device refuses a force.
    for _ in 0..4000 {
        tick_pair(&mut s, &mut ch, &clock, &mut needle, &mut syringe);
    }
    ch.commands.push(Command::SetSyringe(true)).unwrap();
    syringe.inner.command(&DeviceCommand::HandTarget {
        position_mm: Vector3::new(0.0, 0.0, -8.0),
        rotation: UnitQuaternion::identity(),
        buttons: 0,
    });
    for _ in 0..500 {
        tick_pair(&mut s, &mut ch, &clock, &mut needle, &mut syringe);
    }
    assert!(needle.written.last().unwrap().norm() > 0.5);
    assert!(syringe.written.last().unwrap().norm() > 0.5);
    syringe.force_error_at = Some(syringe.reads + 1);
    tick_pair(&mut s, &mut ch, &clock, &mut needle, &mut syringe);
    assert!(matches!(
        s.safety_state(),
        SafetyState::Faulted {
            cause: FaultCause::DeviceForce,
            ..
        }
    ));
    let (_, x) = tick_pair(&mut s, &mut ch, &clock, &mut needle, &mut syringe);
    assert!(x.unwrap().force_cut);
    assert_eq!(*needle.written.last().unwrap(), Vector3::zeros());
    assert_eq!(*syringe.written.last().unwrap(), Vector3::zeros());
    // The syringe's Touch goes away: the loop stops, and both frames end with zero force.
    syringe.fatal_at = Some(syringe.reads + 1);
    let (outcome, _) = tick_pair(&mut s, &mut ch, &clock, &mut needle, &mut syringe);
    assert_eq!(
        outcome,
        TickOutcome::Stop(StopReason::DeviceFailed(
            "injected: the syringe's Touch went away".into()
        ))
    );
    assert_eq!(*needle.written.last().unwrap(), Vector3::zeros());
    assert_eq!(*syringe.written.last().unwrap(), Vector3::zeros());
    assert_eq!(
        needle.written.len(),
        needle.reads,
        "one write for every read"
    );
    assert_eq!(syringe.written.len(), syringe.reads);
}

#[test]
fn a_trigger_half_pulled_presses_with_half_the_thumb() {
    // The flavum holds a saline plunger against whatever presses it: half a press (a gamepad
    // trigger half pulled) meets half the force of a full one.
    let flavum_n = |press| {
        let (samples, names) = insertion_pressing(Contents::Saline, press);
        let f: Vec<f64> = samples
            .iter()
            .filter(|y| layer(y, &names) == "ligamentum_flavum")
            .map(|y| y.syringe.force_n)
            .collect();
        assert!(samples.iter().all(|y| y.thumb_press == press));
        f[f.len() - 100..].iter().sum::<f64>() / 100.0
    };
    let (full, half) = (flavum_n(1.0), flavum_n(0.5));
    assert!(
        (half / full - 0.5).abs() < 0.05,
        "{half} N against {full} N"
    );
}
