//! The checked-in `shared-schema/` matches the Rust types, and every example message is valid
//! against its schema and decodes into the Rust type.

#![allow(clippy::unwrap_used)] // a test that cannot unwrap has failed

use std::path::{Path, PathBuf};

use tuohy_protocol::{ClientMessage, ServerMessage};

fn shared() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../../../shared-schema")
}

#[test]
fn the_checked_in_files_are_freshly_generated() {
    for (name, content) in tuohy_protocol::generate() {
        let on_disk = std::fs::read_to_string(shared().join(name)).unwrap_or_default();
        assert!(
            on_disk == content,
            "shared-schema/{name} is out of date: run scripts/gen-schema and commit the result"
        );
    }
}

const CLIENT: [&str; 14] = [
    "hello",
    "start_session",
    "end_session",
    "set_tool",
    "set_syringe",
    "set_plunger",
    "set_influences",
    "hand_target",
    "mark",
    "rotate_bevel",
    "advance_catheter",
    "withdraw_catheter",
    "remove_needle",
    "fix_catheter",
];
const SERVER: [&str; 10] = [
    "welcome",
    "snapshot",
    "state",
    "event",
    "error",
    "session",
    "trainer",
    "trainer_state",
    "summary",
    "tissue_path",
];

fn validator(schema_file: &str) -> jsonschema::Validator {
    let schema: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(shared().join(schema_file)).unwrap())
            .unwrap();
    jsonschema::validator_for(&schema).unwrap()
}

fn example(name: &str) -> serde_json::Value {
    let path = shared().join("examples").join(format!("{name}.json"));
    serde_json::from_str(
        &std::fs::read_to_string(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display())),
    )
    .unwrap()
}

#[test]
fn every_client_message_has_a_valid_example_that_decodes() {
    let v = validator("client-message.schema.json");
    for tag in CLIENT {
        let json = example(&format!("client-{tag}"));
        assert_eq!(json["type"], tag);
        let errors: Vec<String> = v.iter_errors(&json).map(|e| e.to_string()).collect();
        assert!(errors.is_empty(), "client-{tag}: {errors:?}");
        let msg: ClientMessage = serde_json::from_value(json.clone()).unwrap();
        let back = serde_json::to_value(&msg).unwrap();
        assert_eq!(serde_json::from_value::<ClientMessage>(back).unwrap(), msg);
    }
}

#[test]
fn every_server_message_has_a_valid_example_that_decodes() {
    let v = validator("server-message.schema.json");
    for tag in SERVER {
        let json = example(&format!("server-{tag}"));
        assert_eq!(json["type"], tag);
        let errors: Vec<String> = v.iter_errors(&json).map(|e| e.to_string()).collect();
        assert!(errors.is_empty(), "server-{tag}: {errors:?}");
        let msg: ServerMessage = serde_json::from_value(json).unwrap();
        assert_eq!(
            serde_json::from_value::<ServerMessage>(serde_json::to_value(&msg).unwrap()).unwrap(),
            msg
        );
    }
}

#[test]
fn the_examples_folder_has_nothing_else() {
    let mut names: Vec<String> = std::fs::read_dir(shared().join("examples"))
        .unwrap()
        .map(|e| e.unwrap().file_name().into_string().unwrap())
        .collect();
    names.sort();
    let mut expected: Vec<String> = CLIENT
        .iter()
        .map(|t| format!("client-{t}.json"))
        .chain(SERVER.iter().map(|t| format!("server-{t}.json")))
        .collect();
    expected.sort();
    assert_eq!(names, expected);
}

#[test]
fn the_schema_refuses_what_the_decoder_refuses() {
    let v = validator("client-message.schema.json");
    for bad in [
        serde_json::json!({ "type": "hello", "version": 1, "role": "admin" }),
        serde_json::json!({ "type": "set_plunger", "pressed": "yes" }),
        serde_json::json!({ "type": "launch_missiles" }),
        serde_json::json!({ "type": "set_syringe", "fitted": true, "extra": 1 }),
    ] {
        assert!(!v.is_valid(&bad), "schema accepted {bad}");
        assert!(
            serde_json::from_value::<ClientMessage>(bad.clone()).is_err(),
            "decoder accepted {bad}"
        );
    }
}

#[test]
fn what_the_api_imports_the_protocol_declares() {
    let files = tuohy_protocol::generate();
    let file = |name: &str| &files.iter().find(|(n, _)| *n == name).unwrap().1;
    let api = file("ts/api.ts");
    let imports = api
        .lines()
        .find_map(|l| l.strip_prefix("import type { "))
        .and_then(|l| l.strip_suffix(" } from \"./protocol\";"))
        .unwrap();
    for name in imports.split(", ") {
        assert!(
            file("ts/protocol.ts").contains(&format!("export type {name} ")),
            "ts/api.ts imports {name}, which ts/protocol.ts does not declare"
        );
    }
}
