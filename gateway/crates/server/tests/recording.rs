//! Recordings read back with the official MCAP reader: channels, schemas, every message, zstd
//! chunks with an index, and what survives a crash.

#![allow(clippy::unwrap_used)] // a test that cannot unwrap has failed

use std::collections::BTreeMap;

use tuohy_protocol as proto;
use tuohy_server::recording::{RecordedSample, Recorder, Setup, TickInput};

fn setup() -> Setup {
    let patient = proto::PatientView {
        patient: proto::PatientSpec {
            weight_kg: 70.0,
            height_m: 1.7,
            age_years: 30.0,
        },
        scale_factor: 1.188,
        bmi: 24.2,
        layers: vec![],
        dse_mm: 49.9,
    };
    Setup {
        session: proto::SessionView {
            id: 1,
            trainee: "resident-07".into(),
            mode: "needle_insertion".into(),
            options: proto::SessionOptions::default(),
            patient,
            started: proto::Time::from_ns(1_000_000_000),
            outcome: proto::Outcome::Running,
        },
        device: proto::DeviceView {
            backend: "sim".into(),
            model: "Simulated Touch".into(),
            serial: "SIM-0001".into(),
            nominal_max_force_n: 3.3,
            max_continuous_force_n: 0.88,
            max_stiffness_n_per_mm: 1.0,
        },
        motion_scale: 1.0,
        software_version: "0.1.0".into(),
        parameter_files: vec![("tissues/holton2001.toml".into(), "source = \"...\"".into())],
        anatomy: None,
        records_syringe: true,
        syringe_device: None,
    }
}

fn sample(i: u64, t_ns: u64) -> RecordedSample {
    let depth = i as f64 * 0.01;
    let live = proto::LiveSample {
        tick: i as u32,
        time: proto::Time::from_ns(t_ns),
        in_tissue: true,
        tip_mm: [0.0, 0.0, -depth],
        direction: [0.0, 0.0, -1.0],
        depth_mm: depth,
        front_mm: depth,
        layer: Some("skin".into()),
        stage: proto::StageMsg::Pre,
        force: proto::ForceParts::default(),
        model_force_n: [0.0, 0.0, 1.0],
        rendered_force_n: [0.0, 0.0, 1.0],
        vertical_deg: 0.0,
        horizontal_deg: 0.0,
        pressure_kpa: None,
        buttons: 0,
        syringe_fitted: false,
        plunger_pressed: false,
        syringe: None,
        tool: proto::Tool::Tuohy,
        safety_gain: 1.0,
    };
    let input = TickInput {
        dt_ns: Some(1_000_000),
        position_mm: [0.0, 0.0, -depth],
        rotation_xyzw: [0.0, 0.0, 0.0, 1.0],
        velocity_mm_s: [0.0, 0.0, -10.0],
        motor_temperature: None,
        influences: None,
        palpating: false,
        syringe_device: None,
        thumb_press: None,
    };
    RecordedSample::of(live, input)
}

/// Records `ms` milliseconds of 1 kHz samples and three events.
fn record(path: &std::path::Path, ms: u64) -> Recorder {
    let t0 = 1_000_000_000;
    let mut r = Recorder::create(path, &setup(), t0).unwrap();
    for i in 0..ms {
        let t = t0 + i * 1_000_000;
        r.recorded_sample(t, &sample(i, t)).unwrap();
        r.pose(t, [0.0, 0.0, -(i as f64) * 0.01], [0.0, 0.0, 0.0, 1.0])
            .unwrap();
        if i % 1000 == 500 {
            let event = proto::Event {
                kind: proto::EventKind::Puncture,
                time: proto::Time::from_ns(t0 + i * 1_000_000),
                depth_mm: 5.0,
                layer: Some("skin".into()),
                detail: "a layer was punctured".into(),
            };
            r.event(&event).unwrap();
        }
    }
    r
}

#[test]
fn a_finished_recording_reads_back_whole() {
    let path = std::env::temp_dir().join(format!("tuohy-rec-{}.mcap", std::process::id()));
    let out = record(&path, 3000).finish().unwrap();
    let bytes = std::fs::read(&out).unwrap();
    let mut count: BTreeMap<String, usize> = BTreeMap::new();
    for m in mcap::MessageStream::new(&bytes).unwrap() {
        let m = m.unwrap();
        assert_eq!(m.channel.message_encoding, "json");
        let schema = m.channel.schema.as_ref().unwrap();
        assert_eq!(schema.encoding, "jsonschema");
        let _: serde_json::Value = serde_json::from_slice(&m.data).unwrap();
        *count.entry(m.channel.topic.clone()).or_default() += 1;
    }
    assert_eq!(count["/tuohy/setup"], 1);
    assert_eq!(count["/tuohy/sample"], 3000);
    assert_eq!(count["/tuohy/needle_pose"], 3000);
    assert_eq!(count["/tuohy/event"], 3);
    // Indexed, zstd-compressed chunks, cut about once a second.
    let summary = mcap::Summary::read(&bytes).unwrap().unwrap();
    assert!(
        summary.chunk_indexes.len() >= 3,
        "{} chunks",
        summary.chunk_indexes.len()
    );
    assert!(
        summary
            .chunk_indexes
            .iter()
            .all(|c| c.compression == "zstd")
    );
    let pose_schema = summary
        .schemas
        .values()
        .find(|s| s.name == "foxglove.PoseInFrame")
        .unwrap();
    assert_eq!(pose_schema.encoding, "jsonschema");
    std::fs::remove_file(&out).unwrap();
}

#[test]
fn a_crash_loses_at_most_the_last_second() {
    let path = std::env::temp_dir().join(format!("tuohy-crash-{}.mcap", std::process::id()));
    let r = record(&path, 3500);
    std::mem::forget(r); // as kill -9 would: no finish, no flush of the buffer
    let bytes = std::fs::read(&path).unwrap();
    let mut samples = 0;
    for m in mcap::MessageStream::new(&bytes).unwrap() {
        match m {
            Ok(m) if m.channel.topic == "/tuohy/sample" => samples += 1,
            Ok(_) => {}
            Err(_) => break, // the torn end
        }
    }
    assert!(samples >= 2500, "{samples} of 3500 samples survived");
    std::fs::remove_file(&path).unwrap();
}
