//! The study export (`docs/exports.md`) against a real SQLite store of sessions with known
//! values: the table's rows and cells, the dates' bounds, and `GET /api/exports`' refusals and
//! downloads over real HTTP. `round_trip_files` writes the files scripts/test reads back with
//! pyarrow.

#![allow(clippy::unwrap_used)] // a test that cannot unwrap has failed

mod common;
mod export_fixture;

use std::collections::HashMap;

use export_fixture::MONDAY;
use tuohy_server::export::{Date, Format, METRIC_COLUMNS, Query, Table, Value, iso8601};
use tuohy_server::store::SqliteStore;

fn temp_dir(name: &str) -> std::path::PathBuf {
    std::env::temp_dir().join(format!("tuohy-export-{name}-{}", std::process::id()))
}

/// The table's rows as maps from column name to cell.
fn by_name(t: &Table) -> Vec<HashMap<&'static str, Value>> {
    t.rows
        .iter()
        .map(|r| {
            t.columns
                .iter()
                .map(|c| c.name)
                .zip(r.iter().cloned())
                .collect()
        })
        .collect()
}

fn query(cohort: &str, from: Option<&str>, to: Option<&str>) -> Query {
    let d = |s: Option<&str>| s.map(|s| Date::parse(s).unwrap());
    Query::new(cohort.into(), d(from), d(to)).unwrap()
}

fn text(s: &str) -> Value {
    Value::Text(s.into())
}

/// The JSON pointers of a value's leaves: objects are walked, arrays of numbers are flattened,
/// any other array is one leaf.
fn leaves(v: &serde_json::Value, at: String, out: &mut Vec<String>) {
    match v {
        serde_json::Value::Object(m) => {
            for (k, v) in m {
                leaves(v, format!("{at}/{k}"), out);
            }
        }
        serde_json::Value::Array(a) if a.iter().all(serde_json::Value::is_number) => {
            for (i, v) in a.iter().enumerate() {
                leaves(v, format!("{at}/{i}"), out);
            }
        }
        _ => out.push(at),
    }
}

/// `tuohy_trainer::Metrics` gains a field: the fixture's struct literal stops compiling, and
/// once it names the field, this fails until `METRIC_COLUMNS` has a column for it.
#[test]
fn every_metric_is_a_column() {
    // Metrics A has every optional field present, so its serde form names every field.
    let json = serde_json::to_value(export_fixture::metrics_a()).unwrap();
    let mut fields = Vec::new();
    leaves(&json, String::new(), &mut fields);
    fields.sort();
    let mut listed: Vec<String> = METRIC_COLUMNS.iter().map(|c| c.2.to_owned()).collect();
    listed.sort();
    assert_eq!(
        fields, listed,
        "tuohy_trainer::Metrics' fields and METRIC_COLUMNS differ: give each new metric a column \
         (and a row in docs/exports.md)"
    );
}

#[test]
fn the_table_has_a_row_per_attempt_with_the_stored_values() {
    let dir = temp_dir("table");
    let f = export_fixture::write(&dir);
    let store = SqliteStore::open(&dir.join("tuohy.db")).unwrap();
    let t = query("Year 1", None, None).table(&store).unwrap();
    let rows = by_name(&t);
    let ids: Vec<Value> = rows.iter().map(|r| r["session_id"].clone()).collect();
    assert_eq!(
        ids,
        [f.imported_monday, f.imported_tuesday, f.a, f.b, f.c, f.d].map(Value::Int),
        "oldest first; neither the running session nor another cohort's"
    );
    for r in &rows {
        assert_eq!(r.len(), t.columns.len());
        assert_eq!(r["cohort"], text("Year 1"));
        // A cell is null or of its column's kind.
        for c in &t.columns {
            let k = r[c.name].kind();
            assert!(
                k.is_none() || k == Some(c.kind),
                "{}: {:?}",
                c.name,
                r[c.name]
            );
        }
    }

    // The ratings: a's two, in the order saved; the other attempts none.
    let a = &rows[2];
    for (name, v) in [
        ("ratings", Value::Int(2)),
        ("rating_global_mean", Value::Float(3.5)),
        ("rating_1_instructor", text("ida")),
        ("rating_1_global", Value::Int(4)),
        ("rating_1_steps_done", Value::Int(3)),
        ("rating_1_comment", text("Steady, \"slow\" in the flavum.")),
        ("rating_2_instructor", text("una")),
        ("rating_2_global", Value::Int(3)),
        ("rating_2_steps_done", Value::Int(0)),
        ("rating_2_comment", Value::Null),
    ] {
        assert_eq!(a[name], v, "{name}");
    }
    let Value::Text(json) = &a["ratings_json"] else {
        panic!("ratings_json: {:?}", a["ratings_json"])
    };
    let all: serde_json::Value = serde_json::from_str(json).unwrap();
    assert_eq!(all[1]["instructor"], "una");
    assert_eq!(all[0]["checklist"].as_array().unwrap().len(), 10);
    for r in rows.iter().filter(|r| r["session_id"] != Value::Int(f.a)) {
        assert_eq!(
            (&r["ratings"], &r["rating_global_mean"], &r["ratings_json"]),
            (&Value::Int(0), &Value::Null, &Value::Null)
        );
    }

    // An attempt with every value: resident-01's first.
    let expect_a = [
        ("trainee_name", text("resident-01")),
        ("trainee_alias", text("R1")),
        ("mode", text("needle_insertion")),
        ("level", text("reduced")),
        ("session_outcome", text("ended")),
        ("outcome", text("success")),
        ("reference", Value::Bool(false)),
        ("patient_preset", text("thin")),
        ("weight_kg", Value::Float(58.2)),
        ("height_m", Value::Float(1.72)),
        ("age_years", Value::Float(19.0)),
        ("bmi", Value::Float(19.67)),
        ("skin_to_epidural_mm", Value::Float(46.3)),
        ("sex", text("female")),
        ("seed", Value::Int(42)),
        ("gauge", text("17G")),
        ("tip", text("coned")),
        ("interspace", text("L2-L3")),
        ("approach", text("paramedian")),
        ("false_lor", Value::Bool(true)),
        ("blood_probability", Value::Float(0.25)),
        ("spine_flexion", Value::Float(0.75)),
        ("aid_depth", Value::Bool(false)),
        ("aid_layers_visible", Value::Bool(true)),
        ("aid_angles", Value::Bool(false)),
        ("aid_force_readout", Value::Bool(true)),
        ("points", Value::Int(140)),
        ("multiplier", Value::Float(1.5)),
        ("score", Value::Int(210)),
        ("challenges_completed", Value::Int(2)),
        ("challenges_failed", Value::Int(1)),
        ("challenges_missed", Value::Int(0)),
        ("blood_in_catheter", Value::Bool(true)),
        ("dropped_samples", Value::Int(3)),
        ("recording", text("session-a.mcap")),
        ("time_to_epidural_s", Value::Float(41.125)),
        ("pressure_checks", Value::Int(7)),
        ("probing", text("intermittent")),
        ("overshoot_mm", Value::Float(1.3)),
        ("bone_contacts", Value::Int(1)),
        ("redirections", Value::Int(2)),
        ("reinsertions", Value::Int(3)),
        ("dural_puncture", Value::Bool(false)),
        ("entry_mm_x", Value::Float(0.7)),
        ("entry_mm_y", Value::Float(-12.25)),
        ("entry_mm_z", Value::Float(0.1)),
        ("entry_from_midline_mm", Value::Float(0.7)),
        ("entry_from_interspace_mm", Value::Float(2.35)),
        ("vertical_deg", Value::Float(16.5)),
        ("horizontal_deg", Value::Float(-3.25)),
        ("vertical_deviation_deg", Value::Float(1.5)),
        ("horizontal_deviation_deg", Value::Float(3.25)),
        ("peak_force_n", Value::Float(6.875)),
        ("duration_s", Value::Float(83.5)),
    ];
    for (name, v) in expect_a {
        assert_eq!(a[name], v, "{name}");
    }
    let Value::Text(checks) = &a["checks_json"] else {
        panic!("{:?}", a["checks_json"])
    };
    let checks: Vec<tuohy_trainer::PressureCheck> = serde_json::from_str(checks).unwrap();
    assert_eq!(checks, export_fixture::metrics_a().checks);
    let (Value::Time(start), Value::Time(end), Value::Float(d)) =
        (&a["started_at"], &a["ended_at"], &a["session_duration_s"])
    else {
        panic!("{a:?}")
    };
    assert!(end >= start && (*d - (end - start) as f64 * 1e-6).abs() < 1e-5);

    // The metrics an attempt did not have are null, never 0 or "".
    let b = &rows[3];
    assert_eq!(b["outcome"], text("dural_puncture"));
    assert_eq!(b["patient_preset"], text("custom"));
    assert_eq!(b["dural_puncture"], Value::Bool(true));
    assert_eq!(b["score"], Value::Int(0));
    assert_eq!(b["points"], Value::Int(-15));
    assert_eq!(b["level"], text("guided"));
    assert_eq!(b["checks_json"], text("[]"));
    for name in [
        "time_to_epidural_s",
        "overshoot_mm",
        "entry_mm_x",
        "entry_mm_y",
        "entry_mm_z",
        "vertical_deg",
        "horizontal_deviation_deg",
    ] {
        assert_eq!(b[name], Value::Null, "{name}");
    }
    // A session without an attempt, and an interrupted one: no outcome, score or metrics.
    for (r, outcome) in [(&rows[4], "ended"), (&rows[5], "interrupted")] {
        assert_eq!(r["session_outcome"], text(outcome));
        assert_eq!(r["trainee_alias"], Value::Null);
        for name in [
            "outcome",
            "points",
            "score",
            "multiplier",
            "pressure_checks",
            "checks_json",
        ] {
            assert_eq!(r[name], Value::Null, "{outcome}: {name}");
        }
        assert_eq!(r["weight_kg"], Value::Float(58.2), "the patient is kept");
    }
    assert_eq!(rows[4]["mode"], text("tutorial"));
    // Imported sessions: their row's values, and null for what an import does not carry.
    let m = &rows[0];
    assert_eq!(m["started_at"], Value::Time((MONDAY + 86_399) * 1_000_000));
    assert_eq!(m["session_duration_s"], Value::Float(60.5));
    assert_eq!(m["score"], Value::Int(120));
    assert_eq!(m["outcome"], text("success"));
    assert_eq!(
        m["recording"],
        text(&format!("resident-02-{}.mcap", MONDAY + 86_399))
    );
    for name in [
        "weight_kg",
        "sex",
        "false_lor",
        "aid_depth",
        "points",
        "peak_force_n",
    ] {
        assert_eq!(m[name], Value::Null, "{name}");
    }
    assert_eq!(rows[1]["session_outcome"], text("interrupted"));

    // CSV: the header, and row a's cells as the table has them.
    let csv = t.csv();
    let lines: Vec<&str> = csv.split("\r\n").collect();
    let header: Vec<&str> = lines[0].split(',').collect();
    assert_eq!(header, t.columns.iter().map(|c| c.name).collect::<Vec<_>>());
    assert_eq!(
        lines.len(),
        1 + 6 + 1,
        "a header, six rows, the last line's end"
    );
    let a_line = lines[3];
    assert!(
        a_line.starts_with(&format!("{},", f.a)) && a_line.contains(",resident-01,R1,Year 1,"),
        "{a_line}"
    );
    assert!(a_line.contains(&format!(",{},", iso8601(*start))));
    let m_line = lines[1];
    assert!(
        m_line.contains(",2026-12-07T23:59:59.000000Z,2026-12-08T00:00:59.500000Z,60.5,"),
        "{m_line}"
    );
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn dates_bound_the_start_inclusively_in_utc() {
    let dir = temp_dir("dates");
    let f = export_fixture::write(&dir);
    let store = SqliteStore::open(&dir.join("tuohy.db")).unwrap();
    let ids = |q: Query| -> Vec<Value> {
        by_name(&q.table(&store).unwrap())
            .iter()
            .map(|r| r["session_id"].clone())
            .collect()
    };
    assert_eq!(
        ids(query("Year 1", Some("2026-12-07"), Some("2026-12-07"))),
        [Value::Int(f.imported_monday)],
        "23:59:59 on the 7th is in; midnight of the 8th is not"
    );
    assert_eq!(
        ids(query("Year 1", Some("2026-12-08"), Some("2026-12-08"))),
        [Value::Int(f.imported_tuesday)]
    );
    assert_eq!(ids(query("Year 1", None, Some("2026-12-08"))).len(), 2);
    assert_eq!(ids(query("Year 1", Some("2026-12-09"), None)).len(), 4);
    let empty = query("Nobody's", None, None).table(&store).unwrap();
    assert!(empty.rows.is_empty());
    assert_eq!(
        empty.csv().split("\r\n").next().unwrap().split(',').count(),
        empty.columns.len(),
        "an unknown cohort's table still has its header"
    );
    assert!(!empty.parquet().unwrap().is_empty());
    std::fs::remove_dir_all(&dir).unwrap();
}

#[tokio::test(flavor = "multi_thread")]
async fn the_route_serves_an_instructors_cohort_and_refuses_the_rest() {
    let dir = temp_dir("route");
    export_fixture::write(&dir);
    let data = dir.clone();
    let server = common::Server::review_only_with(move |c| c.station.data_dir = data).await;
    let token = server.instructor_token("dr-ames", &["Year 1"]).await;
    let bearer = format!("Bearer {token}");
    let addr = server.addr;
    let get = |path: String, auth: Vec<(&'static str, String)>| async move {
        let h: Vec<(&str, &str)> = auth.iter().map(|(k, v)| (*k, v.as_str())).collect();
        common::http(addr, "GET", &path, &h, None).await
    };
    let me = || vec![("Authorization", bearer.clone())];

    let r = get("/api/exports?cohort=Year%201".into(), me()).await;
    assert_eq!(r.status, 200, "{}", String::from_utf8_lossy(&r.body));
    assert_eq!(r.header("content-type"), Some("text/csv; charset=utf-8"));
    assert_eq!(
        r.header("content-disposition"),
        Some("attachment; filename=\"tuohy-Year_1.csv\"")
    );
    let expected = query("Year 1", None, None)
        .table(server.app.store())
        .unwrap();
    assert_eq!(r.body, expected.csv().into_bytes());

    let r = get(
        "/api/exports?cohort=Year%201&from=2026-12-07&to=2026-12-08&format=parquet".into(),
        me(),
    )
    .await;
    assert_eq!(r.status, 200, "{}", String::from_utf8_lossy(&r.body));
    assert_eq!(
        r.header("content-type"),
        Some("application/vnd.apache.parquet")
    );
    assert_eq!(
        r.header("content-disposition"),
        Some("attachment; filename=\"tuohy-Year_1-2026-12-07-2026-12-08.parquet\"")
    );
    assert_eq!(&r.body[..4], b"PAR1");
    let expected = query("Year 1", Some("2026-12-07"), Some("2026-12-08"))
        .table(server.app.store())
        .unwrap();
    assert_eq!(expected.rows.len(), 2);
    assert_eq!(r.body, expected.encode(Format::Parquet).unwrap());

    for (path, status, says) in [
        (
            "/api/exports?cohort=Year%202",
            403,
            "cohort `Year 2` is not one of yours",
        ),
        (
            "/api/exports?cohort=Year%201&from=2026-12-32",
            400,
            "`2026-12-32` is not a day of the calendar",
        ),
        (
            "/api/exports?cohort=Year%201&to=yesterday",
            400,
            "`yesterday` is not a date YYYY-MM-DD",
        ),
        (
            "/api/exports?cohort=Year%201&from=2026-12-08&to=2026-12-07",
            400,
            "from 2026-12-08 is after to 2026-12-07",
        ),
        (
            "/api/exports?cohort=Year%201&format=xlsx",
            400,
            "format `xlsx` is not csv or parquet",
        ),
        ("/api/exports", 422, "cohort"),
    ] {
        let r = get(path.into(), me()).await;
        assert_eq!(
            r.status,
            status,
            "{path}: {}",
            String::from_utf8_lossy(&r.body)
        );
        assert!(
            r.json()["error"].as_str().unwrap().contains(says),
            "{path}: {:?}",
            r.json()
        );
    }
    let r = get("/api/exports?cohort=Year%201".into(), vec![]).await;
    assert_eq!(r.status, 401);
    // A trainee (signed in at the station) may not export, not even their own cohort.
    let trainee = server
        .app
        .store()
        .sign_in_trainee("resident-01", None, None)
        .unwrap();
    assert_eq!(trainee.cohort, "Year 1");
    server.stop().await;
    let data = dir.clone();
    let station = common::Server::start_with(move |c| c.station.data_dir = data).await;
    let cookie = station.station_cookie("resident-01", None).await;
    let r = get_with_cookie(station.addr, &cookie).await;
    assert_eq!(r.status, 403, "{}", String::from_utf8_lossy(&r.body));
    assert!(
        r.json()["error"]
            .as_str()
            .unwrap()
            .contains("only instructors")
    );
    station.stop().await;
    std::fs::remove_dir_all(&dir).unwrap();
}

async fn get_with_cookie(addr: std::net::SocketAddr, cookie: &str) -> common::Resp {
    common::http(
        addr,
        "GET",
        "/api/exports?cohort=Year%201",
        &[("Cookie", cookie)],
        None,
    )
    .await
}

/// For scripts/test's pyarrow round trip: with `TUOHY_EXPORT_DIR` set, writes the fixture's
/// store to `$TUOHY_EXPORT_DIR/data` and the table the store holds for `Year 1`, cell by cell,
/// to `$TUOHY_EXPORT_DIR/expected.json` (`{"columns": [{"name", "kind"}], "rows": [[...]]}`,
/// moments as ISO 8601, nulls as null), which `scripts/check-export.py` compares with the
/// Parquet and CSV files `tuohy export --cohort "Year 1"` writes.
#[test]
#[ignore = "scripts/test runs it with TUOHY_EXPORT_DIR for the pyarrow round trip"]
fn round_trip_files() {
    let out = std::path::PathBuf::from(std::env::var("TUOHY_EXPORT_DIR").unwrap());
    let data = out.join("data");
    export_fixture::write(&data);
    let store = SqliteStore::open(&data.join("tuohy.db")).unwrap();
    let t = query("Year 1", None, None).table(&store).unwrap();
    let cell = |v: &Value| match v {
        Value::Null => serde_json::Value::Null,
        Value::Int(n) => (*n).into(),
        Value::Float(x) => (*x).into(),
        Value::Bool(b) => (*b).into(),
        Value::Text(s) => s.clone().into(),
        Value::Time(us) => iso8601(*us).into(),
    };
    let json = serde_json::json!({
        "columns": t.columns.iter().map(|c| serde_json::json!({"name": c.name, "kind": c.kind.name()})).collect::<Vec<_>>(),
        "rows": t.rows.iter().map(|r| r.iter().map(cell).collect::<Vec<_>>()).collect::<Vec<_>>(),
    });
    std::fs::write(
        out.join("expected.json"),
        serde_json::to_vec_pretty(&json).unwrap(),
    )
    .unwrap();
}
