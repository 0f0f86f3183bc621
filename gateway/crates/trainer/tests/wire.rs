//! What the trainer's messages look like on the wire, from a real attempt: every event and the
//! state, summary, status and anatomy serialise to JSON and decode back unchanged. With
//! $TUOHY_WRITE_EXAMPLES set, they are written there (scripts/gen-schema's examples come from here).

#![allow(clippy::unwrap_used)] // a test that cannot unwrap has failed

mod common;

use common::Rig;
use tuohy_trainer::{Mode, Summary, TrainerEvent, TrainerState, status};

fn round_trip<T: serde::Serialize + serde::de::DeserializeOwned + PartialEq + std::fmt::Debug>(
    v: &T,
) -> serde_json::Value {
    let json = serde_json::to_value(v).unwrap();
    let back: T = serde_json::from_value(json.clone()).unwrap();
    assert_eq!(&back, v);
    json
}

#[test]
fn an_attempts_messages_round_trip_as_json() {
    let mut rig = Rig::new(Mode::NeedleInsertion);
    rig.clean_insertion();
    let state: TrainerState = rig.trainer.state();
    let summary: Summary = rig.summary();
    let status = status(std::slice::from_ref(&summary));
    assert!(!rig.events.is_empty());
    let events: Vec<serde_json::Value> =
        rig.events.iter().map(round_trip::<TrainerEvent>).collect();
    let completed = events
        .iter()
        .find(|e| e["type"] == "challenge_completed")
        .unwrap()
        .clone();
    let out = serde_json::json!({
        "event": completed,
        "state": round_trip(&state),
        "summary": round_trip(&summary),
        "status": round_trip(&status),
        "anatomy": serde_json::to_value(rig.trainer.anatomy()).unwrap(),
    });
    if let Some(dir) = std::env::var_os("TUOHY_WRITE_EXAMPLES") {
        std::fs::write(
            std::path::Path::new(&dir).join("trainer-wire.json"),
            serde_json::to_string_pretty(&out).unwrap(),
        )
        .unwrap();
    }
}
