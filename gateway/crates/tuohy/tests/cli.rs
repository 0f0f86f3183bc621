//! The `tuohy` program as a user runs it: output formats, exit codes, one-line errors.

#![allow(clippy::unwrap_used)] // a test that cannot unwrap has failed

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

fn tuohy(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_tuohy"))
        .args(args)
        .env_remove("TUOHY_ASSETS")
        .output()
        .unwrap()
}

fn stdout(o: &Output) -> String {
    String::from_utf8(o.stdout.clone()).unwrap()
}

fn stderr(o: &Output) -> String {
    String::from_utf8(o.stderr.clone()).unwrap()
}

/// Asserts a failure with exit code `code` and exactly one line on stderr containing `text`.
fn fails(o: &Output, code: i32, text: &str) {
    let err = stderr(o);
    assert_eq!(o.status.code(), Some(code), "stderr: {err}");
    assert_eq!(err.lines().count(), 1, "one line, got: {err}");
    assert!(err.starts_with("tuohy: ") && err.contains(text), "{err}");
    assert!(o.stdout.is_empty());
}

fn repo_assets() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../../../assets")
}

#[test]
fn patient_prints_the_thesis_thin_patient() {
    let o = tuohy(&[
        "patient",
        "--weight-kg",
        "58.2",
        "--height-m",
        "1.72",
        "--age-years",
        "19",
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let v: serde_json::Value = serde_json::from_str(&stdout(&o)).unwrap();
    assert!((v["scale_factor"].as_f64().unwrap() - 1.095).abs() < 0.0005);
    assert!((v["bmi"].as_f64().unwrap() - 19.67).abs() < 0.005);
    assert!((v["dse_mm"].as_f64().unwrap() - 46.0).abs() < 0.05);
    let names: Vec<&str> = v["layers"]
        .as_array()
        .unwrap()
        .iter()
        .map(|l| l["name"].as_str().unwrap())
        .collect();
    assert_eq!(
        names[..7],
        [
            "skin",
            "fat",
            "supraspinous_ligament",
            "interspinous_ligament",
            "ligamentum_flavum",
            "epidural_space",
            "dura_mater"
        ]
    );
    let isl = &v["layers"][3];
    assert!((isl["thickness_mm"].as_f64().unwrap() - 26.0 * 1.095).abs() < 0.02);
    assert!((isl["top_mm"].as_f64().unwrap() - 13.0 * 1.095).abs() < 0.01);
}

#[test]
fn patient_out_of_range_says_which_field_and_range() {
    let o = tuohy(&[
        "patient",
        "--weight-kg",
        "300",
        "--height-m",
        "1.72",
        "--age-years",
        "19",
    ]);
    fails(
        &o,
        2,
        "weight_kg 300 is outside the plausible adult range 30-250 kg",
    );
    let o = tuohy(&[
        "patient",
        "--weight-kg",
        "70",
        "--height-m",
        "1.72",
        "--age-years",
        "9",
    ]);
    fails(
        &o,
        2,
        "age_years 9 is outside the plausible adult range 14-100 years",
    );
    let o = tuohy(&["patient", "--weight-kg", "70", "--height-m", "1.72"]);
    fails(&o, 2, "--age-years");
}

#[test]
fn reference_curve_is_figure_34() {
    let o = tuohy(&["force-curve", "--reference", "--step-mm", "0.01"]);
    assert!(o.status.success(), "{}", stderr(&o));
    let text = stdout(&o);
    let mut lines = text.lines();
    assert_eq!(lines.next(), Some("depth_mm,force_n,layer,stage"));
    let rows: Vec<(f64, f64, String, String)> = lines
        .map(|l| {
            let f: Vec<&str> = l.split(',').collect();
            (
                f[0].parse().unwrap(),
                f[1].parse().unwrap(),
                f[2].to_owned(),
                f[3].to_owned(),
            )
        })
        .collect();
    let layers: Vec<&str> = rows
        .iter()
        .map(|r| r.2.as_str())
        .fold(Vec::new(), |mut v, l| {
            if v.last() != Some(&l) {
                v.push(l);
            }
            v
        });
    assert_eq!(
        layers,
        [
            "skin",
            "muscle",
            "interspinous_ligament",
            "ligamentum_flavum",
            "epidural_space",
            "bone"
        ]
    );
    let skin_pop = rows
        .iter()
        .find(|r| r.2 == "skin" && r.3 == "post")
        .unwrap();
    assert!((13.85..=13.97).contains(&skin_pop.0), "{skin_pop:?}");
    let peak = rows.iter().map(|r| r.1).fold(0.0, f64::max);
    assert_eq!(peak, 50.0);
    assert_eq!(rows.last().unwrap().0, 70.0);
}

#[test]
fn patient_curve_names_the_anatomy_and_loses_resistance_at_the_dse() {
    let o = tuohy(&[
        "force-curve",
        "--weight-kg",
        "119.5",
        "--height-m",
        "1.56",
        "--age-years",
        "34",
        "--step-mm",
        "0.05",
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let text = stdout(&o);
    let es = text
        .lines()
        .find(|l| l.contains(",epidural_space,"))
        .unwrap();
    let depth: f64 = es.split(',').next().unwrap().parse().unwrap();
    // 42 mm x 1.830 = 76.9 mm.
    assert!((depth - 76.9).abs() < 0.1, "{es}");
    for name in [
        "fat",
        "supraspinous_ligament",
        "dura_mater",
        "cerebrospinal_fluid",
        "spinal_cord",
        "bone",
    ] {
        assert!(text.contains(&format!(",{name},")), "{name} missing");
    }
}

#[test]
fn a_curve_with_the_spine_meets_a_lamina_off_the_midline_and_none_down_the_channel() {
    let rows = |args: &[&str]| {
        let o = tuohy(args);
        assert!(o.status.success(), "{}", stderr(&o));
        stdout(&o)
            .lines()
            .skip(1)
            .map(|l| {
                let f: Vec<&str> = l.split(',').collect();
                (
                    f[0].parse::<f64>().unwrap(),
                    f[1].parse::<f64>().unwrap(),
                    f[2].to_owned(),
                )
            })
            .collect::<Vec<_>>()
    };
    let common = [
        "force-curve",
        "--spine",
        "--vertical-deg",
        "12.5",
        "--step-mm",
        "0.1",
    ];
    // 8 mm off the midline over L3: the lamina stops the needle and pushes back harder and harder.
    let lamina = rows(
        &[
            &common[..],
            &[
                "--entry-x-mm",
                "8",
                "--entry-y-mm",
                "17.6",
                "--max-depth-mm",
                "60",
            ],
        ]
        .concat(),
    );
    let first = lamina
        .iter()
        .position(|r| r.2 == "lamina")
        .expect("a lamina is met");
    let (d0, f0, _) = lamina[first];
    assert!((40.0..55.0).contains(&d0), "{d0}");
    let (d1, f1, _) = lamina[first + 30];
    // 3 mm further the device's stiffness (1 N/mm here) has added about 3 N.
    assert!(
        (f1 - f0 - (d1 - d0)).abs() < 0.6,
        "{f0} N at {d0} mm, {f1} N at {d1} mm"
    );
    // Down the midline channel no bone until the stack's: the epidural space is reached.
    let channel = rows(&common);
    assert!(channel.iter().any(|r| r.2 == "epidural_space"));
    assert!(
        !channel
            .iter()
            .any(|r| r.2 == "lamina" || r.2 == "spinous_process")
    );
    fails(&tuohy(&["force-curve", "--entry-x-mm", "8"]), 2, "--spine");
    fails(
        &tuohy(&["force-curve", "--spine", "--vertical-deg", "80"]),
        2,
        "--vertical-deg 80 must be within -45 and 45",
    );
}

#[test]
fn bad_flags_exit_2_with_one_line() {
    fails(
        &tuohy(&["force-curve", "--speed-mm-s", "0"]),
        2,
        "--speed-mm-s 0 must be above 0",
    );
    fails(
        &tuohy(&["force-curve", "--step-mm", "nan"]),
        2,
        "--step-mm NaN must be above 0",
    );
    fails(
        &tuohy(&["force-curve", "--max-depth-mm", "1000"]),
        2,
        "--max-depth-mm 1000",
    );
    fails(
        &tuohy(&["force-curve", "--reference", "--weight-kg", "70"]),
        2,
        "cannot be used with",
    );
    fails(
        &tuohy(&["force-curve", "--params", "pig"]),
        2,
        "invalid value 'pig'",
    );
    fails(
        &tuohy(&["force-curve", "--gauge", "22G"]),
        2,
        "unknown gauge `22G`",
    );
    fails(
        &tuohy(&["force-curve", "--wat"]),
        2,
        "unexpected argument '--wat'",
    );
    fails(
        &tuohy(&[
            "patient",
            "--weight-kg",
            "heavy",
            "--height-m",
            "1.7",
            "--age-years",
            "30",
        ]),
        2,
        "invalid value 'heavy'",
    );
}

fn copy_dir(from: &Path, to: &Path) {
    std::fs::create_dir_all(to).unwrap();
    for entry in std::fs::read_dir(from).unwrap() {
        let entry = entry.unwrap();
        let target = to.join(entry.file_name());
        if entry.file_type().unwrap().is_dir() {
            copy_dir(&entry.path(), &target);
        } else {
            std::fs::copy(entry.path(), target).unwrap();
        }
    }
}

#[test]
fn a_malformed_parameter_file_is_named_with_its_field() {
    let dir = std::env::temp_dir().join(format!("tuohy-cli-assets-{}", std::process::id()));
    copy_dir(&repo_assets(), &dir);
    let file = dir.join("tissues/holton2001.toml");
    let text =
        std::fs::read_to_string(&file)
            .unwrap()
            .replacen("cp0_n = 7.467", "cp0_n = \"7.467\"", 1);
    std::fs::write(&file, text).unwrap();
    let o = tuohy(&[
        "--assets",
        dir.to_str().unwrap(),
        "force-curve",
        "--reference",
    ]);
    fails(
        &o,
        2,
        "tissues/holton2001.toml: layers[2].cp0_n: invalid type: string \"7.467\", expected f64",
    );
    std::fs::remove_file(&file).unwrap();
    let o = tuohy(&[
        "--assets",
        dir.to_str().unwrap(),
        "force-curve",
        "--reference",
    ]);
    fails(&o, 1, "cannot read");
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn doctor_without_openhaptics_says_what_to_install() {
    let o = Command::new(env!("CARGO_BIN_EXE_tuohy"))
        .args(["doctor", "--libhd", "/nonexistent/libHD.so"])
        .env_remove("TUOHY_LIBHD")
        .output()
        .unwrap();
    assert_eq!(o.status.code(), Some(1));
    let out = stdout(&o);
    assert!(
        out.lines().next().unwrap().starts_with("[FAIL] libHD: "),
        "{out}"
    );
    assert!(out.contains("/nonexistent/libHD.so"), "{out}");
    assert!(out.contains("calibration"));
    let err = stderr(&o);
    assert_eq!(err.lines().count(), 1);
    assert!(err.contains("checks failed"), "{err}");
}

#[test]
fn doctor_checks_the_syringes_touch_when_asked() {
    let o = Command::new(env!("CARGO_BIN_EXE_tuohy"))
        .args([
            "doctor",
            "--libhd",
            "/nonexistent/libHD.so",
            "--syringe",
            "touch:Syringe",
        ])
        .output()
        .unwrap();
    assert_eq!(o.status.code(), Some(1));
    let out = stdout(&o);
    assert!(out.contains("[FAIL] syringe device initialises: "), "{out}");
    assert!(out.contains("[FAIL] syringe calibration: "), "{out}");
    let o = tuohy(&["doctor", "--syringe", "foo"]);
    fails(&o, 2, "--syringe: `foo` is not touch:NAME");
}

fn tuohy_with_stdin(args: &[&str], stdin: &str) -> Output {
    use std::io::Write as _;
    let mut child = Command::new(env!("CARGO_BIN_EXE_tuohy"))
        .args(args)
        .env_remove("TUOHY_ASSETS")
        .stdin(std::process::Stdio::piped())
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    // A command that refuses its arguments exits without reading its input: the pipe is
    // closed then, and its exit code and sentence are what the test reads.
    match child.stdin.take().unwrap().write_all(stdin.as_bytes()) {
        Err(e) if e.kind() == std::io::ErrorKind::BrokenPipe => {}
        written => written.unwrap(),
    }
    child.wait_with_output().unwrap()
}

#[test]
fn instructor_add_reads_the_password_from_stdin_and_lists() {
    let dir = std::env::temp_dir().join(format!("tuohy-cli-instructor-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let data = dir.to_str().unwrap();
    let add = |name: &str, stdin: &str| {
        tuohy_with_stdin(
            &[
                "instructor",
                "add",
                name,
                "--cohort",
                "Year 1",
                "--cohort",
                "Year 2",
                "--data",
                data,
            ],
            stdin,
        )
    };
    let o = add("ada", "correct horse battery\n");
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(stdout(&o).starts_with("added instructor ada (id 1) for Year 1, Year 2"));
    fails(&add("bo", "too short\n"), 2, "at least 10 characters");
    fails(
        &add("ada", "another long password\n"),
        2,
        "instructor `ada` exists already",
    );
    fails(
        &tuohy_with_stdin(
            &["instructor", "add", "cy", "--data", data],
            "long enough pw\n",
        ),
        2,
        "--cohort",
    );
    let o = tuohy(&["instructor", "list", "--data", data]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert_eq!(stdout(&o), "ada\tYear 1, Year 2\n");
    // The hash in the store is argon2id's, never the password.
    let db = std::fs::read(dir.join("tuohy.db")).unwrap();
    let text = String::from_utf8_lossy(&db);
    assert!(text.contains("$argon2id$") && !text.contains("correct horse battery"));
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn cohort_keeps_the_roster_and_logs_each_placement() {
    let dir = std::env::temp_dir().join(format!("tuohy-cli-cohort-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let data = dir.to_str().unwrap();
    let run = |args: &[&str]| {
        let mut all = args.to_vec();
        all.extend(["--data", data]);
        tuohy(&all)
    };
    let o = tuohy_with_stdin(
        &[
            "instructor",
            "add",
            "ida",
            "--cohort",
            "Year 1",
            "--data",
            data,
        ],
        "correct horse battery\n",
    );
    assert!(o.status.success(), "{}", stderr(&o));
    let o = run(&["cohort", "create", "Year 1 nights", "--by", "ida"]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert_eq!(
        stdout(&o),
        "added the cohort Year 1 nights (reviewed by ida)\n"
    );
    fails(
        &run(&["cohort", "create", "Year 1 nights", "--by", "ida"]),
        2,
        "the cohort Year 1 nights exists already",
    );
    fails(
        &run(&["cohort", "create", "Year 3", "--by", "nobody"]),
        2,
        "no instructor nobody",
    );
    fails(
        &run(&["cohort", "place", "amy", "Year 1", "--by", "ida"]),
        2,
        "no trainee amy",
    );
    // A trainee who signed in at the station, unassigned.
    {
        let store = tuohy_server::store::SqliteStore::open(&dir.join("tuohy.db")).unwrap();
        tuohy_server::store::SessionStore::sign_in_trainee(&store, "amy", None, None).unwrap();
    }
    let o = run(&["cohort", "place", "amy", "Year 1 nights", "--by", "ida"]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert_eq!(
        stdout(&o),
        "placed amy in Year 1 nights (was unassigned), by ida\n"
    );
    fails(
        &run(&["cohort", "place", "amy", "Year 9", "--by", "ida"]),
        2,
        "no cohort Year 9 in the roster",
    );
    let o = run(&["cohort", "list"]);
    assert_eq!(stdout(&o), "Year 1\t0\nYear 1 nights\t1\nunassigned\t0\n");
    let o = run(&["cohort", "history", "amy"]);
    let line = stdout(&o);
    let cols: Vec<&str> = line.trim_end().split('\t').collect();
    assert_eq!(cols[1..], ["unassigned", "Year 1 nights", "ida"]);
    assert!(
        cols[0].starts_with("20") && cols[0].ends_with('Z'),
        "{line}"
    );
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn serve_remote_without_a_certificate_is_refused_with_a_sentence() {
    let o = tuohy(&[
        "serve",
        "--remote",
        "127.0.0.1:9443",
        "--data",
        "/nonexistent/tuohy",
    ]);
    fails(&o, 2, "TLS needs remote.tls_cert and remote.tls_key");
    let o = tuohy(&[
        "serve",
        "--listen",
        "127.0.0.1:0",
        "--remote",
        "127.0.0.1:0",
        "--tls-cert",
        "/nonexistent/cert.pem",
        "--tls-key",
        "/nonexistent/key.pem",
        "--data",
        "/nonexistent/tuohy",
    ]);
    fails(&o, 2, "/nonexistent/cert.pem");
}

#[test]
fn serve_with_a_bad_syringe_device_is_refused_with_a_sentence() {
    let o = tuohy(&["serve", "--syringe", "foo", "--data", "/nonexistent/tuohy"]);
    fails(&o, 2, "station.syringe: `foo` is not touch:NAME");
    let o = tuohy(&[
        "serve",
        "--syringe",
        "touch:Syringe",
        "--data",
        "/nonexistent/tuohy",
    ]);
    fails(&o, 2, "needs the needle's device to be a Touch too");
}
