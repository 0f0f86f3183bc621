//! `tuohy export` on a session written by the server's own store and recorder.

#![allow(clippy::unwrap_used)] // a test that cannot unwrap has failed

use std::process::Command;

use tuohy_protocol as proto;
use tuohy_server::recording::{RecordedSample, Recorder, Setup, TickInput};
use tuohy_server::store::{SessionStore, SqliteStore};

fn sample(i: u64) -> proto::LiveSample {
    let depth = i as f64 * 0.01; // 10 mm/s
    proto::LiveSample {
        tick: i as u32,
        time: proto::Time::from_ns(1_000_000_000 + i * 1_000_000),
        in_tissue: true,
        tip_mm: [0.0, 0.0, -depth],
        direction: [0.0, 0.0, -1.0],
        depth_mm: depth,
        front_mm: depth,
        layer: Some(if depth < 3.0 { "skin" } else { "fat" }.into()),
        stage: proto::StageMsg::Pre,
        force: proto::ForceParts {
            axial_n: 1.0 + depth,
            ..proto::ForceParts::default()
        },
        model_force_n: [0.0, 0.0, 1.0 + depth],
        rendered_force_n: [0.0, 0.0, 0.5],
        vertical_deg: 0.0,
        horizontal_deg: 0.0,
        pressure_kpa: Some(6.0),
        buttons: 2,
        syringe_fitted: true,
        plunger_pressed: true,
        syringe: None,
        tool: proto::Tool::Tuohy,
        safety_gain: 1.0,
    }
}

#[test]
fn export_writes_the_thesis_logs_and_the_summary() {
    let data = std::env::temp_dir().join(format!("tuohy-export-{}", std::process::id()));
    std::fs::create_dir_all(data.join("recordings")).unwrap();
    let store = SqliteStore::open(&data.join("tuohy.db")).unwrap();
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
    let id = store
        .begin_session(
            "resident-07",
            "needle_insertion",
            &patient,
            &proto::SessionOptions::default(),
            "s.mcap",
        )
        .unwrap();
    let setup = Setup {
        session: proto::SessionView {
            id: id as u32,
            trainee: "resident-07".into(),
            mode: "needle_insertion".into(),
            options: proto::SessionOptions::default(),
            patient,
            started: proto::Time::from_ns(1_000_000_000),
            outcome: proto::Outcome::Running,
        },
        device: proto::DeviceView {
            backend: "sim".into(),
            model: "m".into(),
            serial: "s".into(),
            nominal_max_force_n: 3.3,
            max_continuous_force_n: 0.88,
            max_stiffness_n_per_mm: 1.0,
        },
        motion_scale: 1.0,
        software_version: "0.1.0".into(),
        parameter_files: tuohy_model::Params::builtin().files,
        anatomy: None,
        records_syringe: true,
        syringe_device: None,
    };
    let mut rec = Recorder::create(&data.join("recordings/s.mcap"), &setup, 1_000_000_000).unwrap();
    for i in 0..2500 {
        let s = sample(i);
        let t = s.time.as_ns();
        let input = TickInput {
            dt_ns: Some(1_000_000),
            position_mm: s.tip_mm,
            rotation_xyzw: [0.0, 0.0, 0.0, 1.0],
            velocity_mm_s: [0.0, 0.0, -10.0],
            motor_temperature: None,
            influences: None,
            palpating: false,
            syringe_device: None,
            thumb_press: None,
        };
        rec.recorded_sample(t, &RecordedSample::of(s, input))
            .unwrap();
    }
    rec.finish().unwrap();
    store
        .end_session(id, proto::Outcome::Ended, &[], None, 0)
        .unwrap();
    drop(store);

    let csv = data.join("csv");
    let o = Command::new(env!("CARGO_BIN_EXE_tuohy"))
        .args([
            "export",
            &id.to_string(),
            "--csv",
            csv.to_str().unwrap(),
            "--data",
            data.to_str().unwrap(),
        ])
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let per_second =
        std::fs::read_to_string(csv.join(format!("session-{id}-per-second.csv"))).unwrap();
    let per_mm = std::fs::read_to_string(csv.join(format!("session-{id}-per-mm.csv"))).unwrap();
    let header = per_second.lines().next().unwrap();
    assert!(header.starts_with("time_s;depth_mm;force_x_n;force_y_n;force_z_n;position_x_mm"));
    assert!(
        header.contains(";stiffness;damping;") && header.ends_with(";vertical_deg;horizontal_deg")
    );
    // 2.5 s of samples: rows at 0, 1 and 2 s; 25 mm of depth: rows at 0, 1, ..., 24 mm.
    assert_eq!(per_second.lines().count(), 1 + 3);
    assert_eq!(per_mm.lines().count(), 1 + 25);
    let second: Vec<&str> = per_second.lines().nth(2).unwrap().split(';').collect();
    assert_eq!(second[0], "1.000");
    assert_eq!(second[1], "10.000");
    assert_eq!(second[14], "fat");
    assert_eq!(second[15], "0.2", "fat's stiffness from table 18");
    assert_eq!(second.len(), header.split(';').count());

    let o = Command::new(env!("CARGO_BIN_EXE_tuohy"))
        .args([
            "export",
            &id.to_string(),
            "--json",
            "--data",
            data.to_str().unwrap(),
        ])
        .output()
        .unwrap();
    assert!(o.status.success());
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(v["session"]["outcome"], "ended");

    let o = Command::new(env!("CARGO_BIN_EXE_tuohy"))
        .args(["export", "999", "--json", "--data", data.to_str().unwrap()])
        .output()
        .unwrap();
    assert_eq!(o.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&o.stderr).contains("no session 999"));

    // A truncated recording (a crash's) exports as far as it goes, and says so.
    let file = data.join("recordings/s.mcap");
    let whole = std::fs::read(&file).unwrap();
    std::fs::write(&file, &whole[..whole.len() * 2 / 3]).unwrap();
    let o = Command::new(env!("CARGO_BIN_EXE_tuohy"))
        .args([
            "export",
            &id.to_string(),
            "--csv",
            csv.to_str().unwrap(),
            "--data",
            data.to_str().unwrap(),
        ])
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert!(String::from_utf8_lossy(&o.stdout).contains("was not finished"));
    // A corrupt one is refused with a sentence and exit code 2.
    std::fs::write(&file, b"\x89MCAP0\r\nthis is not a recording").unwrap();
    let o = Command::new(env!("CARGO_BIN_EXE_tuohy"))
        .args([
            "export",
            &id.to_string(),
            "--csv",
            csv.to_str().unwrap(),
            "--data",
            data.to_str().unwrap(),
        ])
        .output()
        .unwrap();
    assert_eq!(o.status.code(), Some(2));
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(err.contains("s.mcap") && err.lines().count() == 1, "{err}");
    std::fs::remove_dir_all(&data).unwrap();
}

/// The server's store of sessions with known values (`docs/exports.md`'s tests share it).
#[path = "../../server/tests/export_fixture/mod.rs"]
mod export_fixture;

fn tuohy(args: &[&str]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_tuohy"))
        .args(args)
        .output()
        .unwrap()
}

#[test]
fn export_cohort_writes_a_row_per_attempt_as_csv_and_parquet() {
    let dir = std::env::temp_dir().join(format!("tuohy-export-cohort-{}", std::process::id()));
    let data = dir.join("data");
    let f = export_fixture::write(&data);
    let d = data.to_str().unwrap();

    // CSV to stdout: the header, then the cohort's six attempts, oldest first.
    let o = tuohy(&["export", "--cohort", "Year 1", "--data", d]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert!(
        o.stderr.is_empty(),
        "{}",
        String::from_utf8_lossy(&o.stderr)
    );
    let csv = String::from_utf8(o.stdout).unwrap();
    let lines: Vec<&str> = csv.lines().collect();
    assert_eq!(lines.len(), 1 + 6);
    let header: Vec<&str> = lines[0].split(',').collect();
    let col = |name: &str| header.iter().position(|h| *h == name).unwrap();
    let cells = |line: &str| line.split(',').map(str::to_owned).collect::<Vec<_>>();
    let ids: Vec<String> = lines[1..].iter().map(|l| cells(l)[0].clone()).collect();
    let want: Vec<String> = [f.imported_monday, f.imported_tuesday, f.a, f.b, f.c, f.d]
        .iter()
        .map(i64::to_string)
        .collect();
    assert_eq!(ids, want);
    // Attempt a's cells (its checks_json, last, holds commas: it is quoted, so it is left out).
    let a = cells(lines[3]);
    for (name, value) in [
        ("trainee_name", "resident-01"),
        ("trainee_alias", "R1"),
        ("cohort", "Year 1"),
        ("level", "reduced"),
        ("outcome", "success"),
        ("session_outcome", "ended"),
        ("patient_preset", "thin"),
        ("weight_kg", "58.2"),
        ("sex", "female"),
        ("interspace", "L2-L3"),
        ("approach", "paramedian"),
        ("false_lor", "true"),
        ("aid_depth", "false"),
        ("points", "140"),
        ("multiplier", "1.5"),
        ("score", "210"),
        ("time_to_epidural_s", "41.125"),
        ("entry_mm_y", "-12.25"),
        ("probing", "intermittent"),
        ("peak_force_n", "6.875"),
        ("recording", "session-a.mcap"),
    ] {
        assert_eq!(a[col(name)], value, "{name}");
    }
    assert!(a[col("started_at")].ends_with('Z') && a[col("started_at")].contains('T'));
    // Nulls are empty fields: attempt b never reached the space.
    let b = cells(lines[4]);
    assert_eq!(b[col("time_to_epidural_s")], "");
    assert_eq!(b[col("outcome")], "dural_puncture");
    assert_eq!(
        cells(lines[1])[col("started_at")],
        "2026-12-07T23:59:59.000000Z"
    );

    // Dates, inclusive, in UTC; --out; Parquet.
    let out = dir.join("monday.csv");
    let o = tuohy(&[
        "export",
        "--cohort",
        "Year 1",
        "--from",
        "2026-12-07",
        "--to",
        "2026-12-07",
        "--out",
        out.to_str().unwrap(),
        "--data",
        d,
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert!(String::from_utf8_lossy(&o.stdout).contains("(1 rows)"));
    let monday = std::fs::read_to_string(&out).unwrap();
    assert_eq!(monday.lines().count(), 2);
    assert!(
        monday
            .lines()
            .nth(1)
            .unwrap()
            .starts_with(&format!("{},", f.imported_monday))
    );
    let pq = dir.join("year1.parquet");
    let o = tuohy(&[
        "export",
        "--cohort",
        "Year 1",
        "--format",
        "parquet",
        "--out",
        pq.to_str().unwrap(),
        "--data",
        d,
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let bytes = std::fs::read(&pq).unwrap();
    assert!(bytes.starts_with(b"PAR1") && bytes.ends_with(b"PAR1"));

    // An unknown cohort: the header only, exit 0, and a note on stderr.
    let o = tuohy(&["export", "--cohort", "Year 9", "--data", d]);
    assert!(o.status.success());
    assert_eq!(String::from_utf8_lossy(&o.stdout).lines().count(), 1);
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        err.contains("cohort `Year 9` has no ended or interrupted attempts"),
        "{err}"
    );

    // Bad input: exit 2 with one sentence.
    for (args, says) in [
        (
            vec!["--from", "2026-12-08", "--to", "2026-12-07"],
            "--from 2026-12-08 is after --to 2026-12-07",
        ),
        (
            vec!["--from", "7/12/2026"],
            "`7/12/2026` is not a date YYYY-MM-DD",
        ),
        (
            vec!["--to", "2026-02-30"],
            "`2026-02-30` is not a day of the calendar",
        ),
        (
            vec!["--format", "xlsx"],
            "format `xlsx` is not csv or parquet",
        ),
        (vec!["--json"], "cannot be used with"),
    ] {
        let mut all = vec!["export", "--cohort", "Year 1", "--data", d];
        all.extend(args.iter().copied());
        let o = tuohy(&all);
        assert_eq!(o.status.code(), Some(2), "{args:?}");
        let err = String::from_utf8_lossy(&o.stderr);
        assert!(err.contains(says), "{args:?}: {err}");
        assert!(o.stdout.is_empty(), "{args:?}");
    }
    // Parquet to a terminal: refused (util-linux's `script` gives the command a terminal; it is
    // in Debian's essential bsdutils).
    let o = Command::new("script")
        .args([
            "-qec",
            &format!(
                "{} export --cohort 'Year 1' --format parquet --data {d}",
                env!("CARGO_BIN_EXE_tuohy")
            ),
            "/dev/null",
        ])
        .output()
        .unwrap();
    assert_eq!(
        o.status.code(),
        Some(2),
        "{}",
        String::from_utf8_lossy(&o.stdout)
    );
    let said = String::from_utf8_lossy(&o.stdout);
    assert!(
        said.contains("a Parquet file is binary: pass --out FILE"),
        "{said}"
    );
    let o = tuohy(&["export", "3", "--cohort", "Year 1", "--data", d]);
    assert_eq!(o.status.code(), Some(2));
    let o = tuohy(&["export", "--from", "2026-12-07", "--data", d]);
    assert_eq!(o.status.code(), Some(2), "--from without --cohort");
    let o = tuohy(&[
        "export",
        "--cohort",
        "Year 1",
        "--data",
        dir.join("none").to_str().unwrap(),
    ]);
    assert_eq!(o.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&o.stderr).contains("no session store at"));
    std::fs::remove_dir_all(&dir).unwrap();
}
