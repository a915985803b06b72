//! The canonical JSON hashed into RIHS01, written out by hand for `std_msgs/Header`, checked
//! against the build script's own hash module (compiled into this test).

#[path = "../build/definition.rs"]
#[allow(dead_code)] // only the parts the hash needs are exercised here
mod definition;
#[path = "../build/hash.rs"]
mod hash;
#[path = "../build/parse.rs"]
#[allow(dead_code)]
mod parse;

use std::collections::BTreeMap;

fn spec(package: &str, name: &str) -> parse::MsgSpec {
    let path = format!("{}/msg/{package}/{name}.msg", env!("CARGO_MANIFEST_DIR"));
    let text = std::fs::read_to_string(path).expect("read");
    parse::parse_msg(package, name, &text).expect("parse")
}

#[test]
fn header_type_description_json_is_canonical() {
    let mut specs = BTreeMap::new();
    for (p, n) in [("std_msgs", "Header"), ("builtin_interfaces", "Time")] {
        specs.insert(format!("{p}/{n}"), spec(p, n));
    }
    let json = hash::hashable_json("std_msgs/Header", &specs).expect("json");
    let expected = concat!(
        r#"{"type_description": {"type_name": "std_msgs/msg/Header", "fields": ["#,
        r#"{"name": "stamp", "type": {"type_id": 1, "capacity": 0, "string_capacity": 0, "#,
        r#""nested_type_name": "builtin_interfaces/msg/Time"}}, "#,
        r#"{"name": "frame_id", "type": {"type_id": 17, "capacity": 0, "string_capacity": 0, "#,
        r#""nested_type_name": ""}}]}, "#,
        r#""referenced_type_descriptions": [{"type_name": "builtin_interfaces/msg/Time", "fields": ["#,
        r#"{"name": "sec", "type": {"type_id": 6, "capacity": 0, "string_capacity": 0, "#,
        r#""nested_type_name": ""}}, "#,
        r#"{"name": "nanosec", "type": {"type_id": 7, "capacity": 0, "string_capacity": 0, "#,
        r#""nested_type_name": ""}}]}]}"#,
    );
    assert_eq!(json, expected);
    assert_eq!(
        hash::type_hash("std_msgs/Header", &specs).expect("hash"),
        "RIHS01_f49fb3ae2cf070f793645ff749683ac6b06203e41c891e17701b1cb597ce6a01"
    );
}

#[test]
fn array_kinds_map_to_field_type_ids() {
    let text = "uint8[16] a\nstring<=5[<=3] b\nfloat64[] c\nchar d\nbyte e\nbool f\n";
    let mut specs = BTreeMap::new();
    specs.insert(
        "p/T".to_string(),
        parse::parse_msg("p", "T", text).expect("parse"),
    );
    let json = hash::hashable_json("p/T", &specs).expect("json");
    for needle in [
        r#""name": "a", "type": {"type_id": 51, "capacity": 16, "string_capacity": 0"#,
        r#""name": "b", "type": {"type_id": 117, "capacity": 3, "string_capacity": 5"#,
        r#""name": "c", "type": {"type_id": 155, "capacity": 0"#,
        r#""name": "d", "type": {"type_id": 3,"#,
        r#""name": "e", "type": {"type_id": 16,"#,
        r#""name": "f", "type": {"type_id": 15,"#,
    ] {
        assert!(json.contains(needle), "{needle} not in {json}");
    }
}
