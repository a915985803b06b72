//! The generator on `tests/fixtures/msg`: .msg features the real messages do not use
//! (bounded sequences/strings, array and string defaults, keyword names, constants of every
//! kind, fixed arrays of nested types longer than 32), compiled into this test crate.

#[path = "support/sampler.rs"]
mod sampler;

use ppt_msgs::{cdr, geometry_msgs, FieldInfo, RosMessage, TypeInfo};

include!(concat!(env!("OUT_DIR"), "/fixture.rs"));

use ppt_fixture_msgs::{Everything, Inner};

#[test]
fn constants_have_msg_values_and_types() {
    assert_eq!(Everything::U8_CONST, 200u8);
    assert_eq!(Everything::NEG_CONST, -5i8);
    assert_eq!(Everything::PI_CONST, 3.25f64);
    const { assert!(Everything::FLAG_CONST) };
    // A quoted string constant keeps its `#`; the comment after the closing quote is dropped.
    assert_eq!(Everything::GREETING, "hello # not a comment");
    assert_eq!(Everything::CHAR_CONST, b'A');
    assert_eq!(Everything::BYTE_CONST, 255u8);
}

#[test]
fn defaults_follow_the_msg_file() {
    let d = Everything::default();
    assert!(d.b);
    assert_eq!(
        (d.by, d.ch, d.i8v, d.u16v, d.i64v),
        (0, 66, -3, 65535, -9_000_000_000)
    );
    assert_eq!(d.f32v, 1.5);
    assert_eq!(d.s, "hi there");
    assert_eq!(d.bounded_s, "abc");
    assert_eq!(d.fixed_ints, [1, 2, 3]);
    assert_eq!(d.unbounded_floats, vec![0.5, -1.0]);
    assert_eq!(d.strings, vec!["a".to_string(), "b,c".to_string()]);
    assert!(d.bounded_bytes.is_empty() && d.bounded_strings.is_empty() && d.points.is_empty());
    assert_eq!(d.r#type, Inner::default());
    assert_eq!(d.many_inner.len(), 40);
    assert_eq!(d.flags, [false, false]);
}

#[test]
fn field_table_records_msg_types_and_bounds() {
    let f = |name: &str| -> FieldInfo {
        *Everything::fields()
            .iter()
            .find(|f| f.name == name)
            .unwrap_or_else(|| panic!("no field {name}"))
    };
    assert_eq!(f("bounded_strings").msg_type, "string<=5[<=3]");
    assert_eq!(
        f("bounded_strings").rust_type,
        "::std::vec::Vec<::std::string::String>"
    );
    assert_eq!(
        f("many_inner").rust_type,
        "[crate::ppt_fixture_msgs::Inner; 40]"
    );
    assert_eq!(f("type").msg_type, "Inner");
    assert_eq!(f("strings").default_value, Some("[\"a\", \"b,c\"]"));
    assert_eq!(Everything::fields().len(), 18);
}

#[test]
fn fixture_registry_and_definition() {
    let names: Vec<&str> = ALL_TYPES.iter().map(|t: &TypeInfo| t.ros_type).collect();
    assert_eq!(
        names,
        [
            "ppt_fixture_msgs/msg/Everything",
            "ppt_fixture_msgs/msg/Inner"
        ]
    );
    // Cross-package dependency sorts before the same-package one ("g" < "p").
    let def = Everything::definition();
    let point = def
        .find("MSG: geometry_msgs/Point\n")
        .expect("Point section");
    let inner = def
        .find("MSG: ppt_fixture_msgs/Inner\n")
        .expect("Inner section");
    assert!(point < inner);
    assert!(def.ends_with("MSG: ppt_fixture_msgs/Inner\nint8 tag\nfloat64 value\n"));
}

#[test]
fn fixture_roundtrips_and_aligns() {
    let mut visited = 0;
    macro_rules! check {
        ($t:ty) => {{
            let value: $t = sampler::sample();
            let bytes = cdr::to_bytes(&value).expect("encode");
            assert_eq!(cdr::from_bytes::<$t>(&bytes).expect("decode"), value);
            visited += 1;
        }};
    }
    for_each_message!(check);
    assert_eq!(visited, 2);

    // int8 then float64: 7 padding bytes before the f64.
    let bytes = cdr::to_bytes(&Inner {
        tag: -1,
        value: 2.0,
    })
    .expect("encode");
    assert_eq!(
        bytes,
        [0, 1, 0, 0, 0xFF, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0x40]
    );
}
