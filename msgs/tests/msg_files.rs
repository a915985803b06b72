//! The generated types mirror the `.msg` files exactly, and the `.msg` files are verbatim
//! copies of the upstream definitions in `shared/ros_msgs` where it has them.
//!
//! The `.msg` reading here is deliberately independent of the build-script parser.

#[path = "support/field_names.rs"]
mod field_names;

use std::fs;
use std::path::{Path, PathBuf};

use ppt_msgs::{registry, RosMessage};

fn msg_root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("msg")
}

/// `<workspace root>/../shared/ros_msgs`, if present.
fn shared_root() -> Option<PathBuf> {
    let workspace = Path::new(env!("CARGO_MANIFEST_DIR")).parent()?;
    let shared = workspace.join("../shared/ros_msgs");
    shared.is_dir().then_some(shared)
}

/// Every `(package, type, path)` under `msgs/msg`, sorted.
fn msg_files() -> Vec<(String, String, PathBuf)> {
    let mut out = Vec::new();
    for pkg in fs::read_dir(msg_root()).expect("msg dir") {
        let pkg = pkg.expect("entry").path();
        let pkg_name = pkg.file_name().unwrap().to_string_lossy().to_string();
        for file in fs::read_dir(&pkg).expect("package dir") {
            let file = file.expect("entry").path();
            if file.extension().is_some_and(|e| e == "msg") {
                let ty = file.file_stem().unwrap().to_string_lossy().to_string();
                out.push((pkg_name.clone(), ty, file));
            }
        }
    }
    out.sort();
    out
}

/// `(name, type, default)` of each field line; constants (`NAME=VALUE`) are skipped.
fn declared_fields(text: &str) -> Vec<(String, String, Option<String>)> {
    text.lines()
        .map(|l| l.split('#').next().unwrap_or("").trim())
        .filter(|l| !l.is_empty())
        .filter_map(|l| {
            let mut words = l.split_whitespace();
            let ty = words.next()?.to_string();
            let name = words.next()?.to_string();
            if name.contains('=') || words.clone().next().is_some_and(|w| w.starts_with('=')) {
                return None;
            }
            let default: Vec<&str> = words.collect();
            Some((name, ty, (!default.is_empty()).then(|| default.join(" "))))
        })
        .collect()
}

/// The Rust type the generator must use for a `.msg` type in package `pkg`.
fn expected_rust_type(pkg: &str, msg_type: &str) -> String {
    let (base, array) = match msg_type.split_once('[') {
        Some((b, rest)) => (b, Some(rest.trim_end_matches(']'))),
        None => (msg_type, None),
    };
    let elem = match base {
        "bool" => "bool".to_string(),
        "byte" | "char" | "uint8" => "u8".to_string(),
        "int8" => "i8".to_string(),
        "int16" => "i16".to_string(),
        "uint16" => "u16".to_string(),
        "int32" => "i32".to_string(),
        "uint32" => "u32".to_string(),
        "int64" => "i64".to_string(),
        "uint64" => "u64".to_string(),
        "float32" => "f32".to_string(),
        "float64" => "f64".to_string(),
        s if s == "string" || s.starts_with("string<=") => "::std::string::String".to_string(),
        nested => match nested.split_once('/') {
            Some((p, t)) => format!("crate::{p}::{t}"),
            None => format!("crate::{pkg}::{nested}"),
        },
    };
    match array {
        None => elem,
        Some(a) if a.is_empty() || a.starts_with("<=") => format!("::std::vec::Vec<{elem}>"),
        Some(n) => format!("[{elem}; {n}]"),
    }
}

#[test]
fn every_msg_file_is_registered_with_matching_fields() {
    let files = msg_files();
    assert_eq!(files.len(), registry::all().len());
    for (pkg, ty, path) in &files {
        let ros_type = format!("{pkg}/msg/{ty}");
        let info = registry::lookup(&ros_type).unwrap_or_else(|| panic!("{ros_type} missing"));
        let text = fs::read_to_string(path).expect("read");
        let mut expected = declared_fields(&text);
        if expected.is_empty() {
            // rosidl's placeholder member for field-less messages.
            expected.push((
                "structure_needs_at_least_one_member".into(),
                "uint8".into(),
                None,
            ));
        }
        let actual: Vec<(String, String, Option<String>)> = info
            .fields
            .iter()
            .map(|f| {
                (
                    f.name.to_string(),
                    f.msg_type.to_string(),
                    f.default_value.map(str::to_string),
                )
            })
            .collect();
        assert_eq!(actual, expected, "{ros_type}");
        for f in info.fields {
            assert_eq!(
                f.rust_type,
                expected_rust_type(pkg, f.msg_type),
                "{ros_type}.{}",
                f.name
            );
        }
        assert!(
            info.definition.starts_with(&text),
            "{ros_type}: definition must start with the .msg text"
        );
    }
}

#[test]
fn struct_fields_are_the_declared_fields_in_order() {
    fn check<T: RosMessage>() {
        let declared: Vec<&str> = T::fields().iter().map(|f| f.name).collect();
        assert_eq!(
            field_names::serde_field_names::<T>(),
            declared,
            "{}",
            T::ROS_TYPE
        );
    }
    macro_rules! each {
        ($t:ty) => {
            check::<$t>();
        };
    }
    ppt_msgs::for_each_message!(each);
}

#[test]
fn msg_files_are_verbatim_upstream_copies() {
    let Some(shared) = shared_root() else {
        println!(
            "SKIP: shared/ros_msgs not found next to the workspace; upstream comparison skipped"
        );
        return;
    };
    let mut compared = 0;
    for (pkg, ty, path) in msg_files() {
        let upstream = shared.join(&pkg).join("msg").join(format!("{ty}.msg"));
        if upstream.is_file() {
            assert_eq!(
                fs::read(&path).expect("ours"),
                fs::read(&upstream).expect("upstream"),
                "{pkg}/{ty}.msg differs from {}",
                upstream.display()
            );
            compared += 1;
        } else {
            println!("note: {pkg}/{ty}.msg has no upstream copy in shared/ros_msgs");
        }
    }
    assert!(compared > 100, "compared only {compared} files");
    for licence in
        fs::read_dir(Path::new(env!("CARGO_MANIFEST_DIR")).join("licenses")).expect("licenses")
    {
        let licence = licence.expect("entry").path();
        let upstream = shared.join(licence.file_name().expect("name"));
        assert_eq!(
            fs::read(&licence).ok(),
            fs::read(&upstream).ok(),
            "{}",
            licence.display()
        );
    }
}
