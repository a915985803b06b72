//! Interoperability with the independent Python `rosbags` library: for every generated type,
//! rosbags decodes our CDR of a non-default sample and re-encodes it to identical bytes, and
//! computes the same RIHS01 hash from the same `.msg` files.
//!
//! Needs a Python with `rosbags` at `$PPT_PYTHON` or `<workspace>/.venv/bin/python`
//! (`scripts/test` sets it up); skips with a message when absent, fails when `CI` is set.

#[path = "support/sampler.rs"]
mod sampler;

use std::collections::BTreeMap;
use std::path::Path;
use std::process::Command;

use ppt_msgs::{cdr, registry, RosMessage};

/// Known divergence: rosbags hashes `.msg` `char` as FieldType CHAR (13), while rosidl
/// converts `.msg` `char` to IDL `uint8` (3) before hashing, which is what ROS 2 publishes.
const RIHS01_EXCEPTIONS: &[&str] = &["std_msgs/msg/Char"];

fn manifest_dir() -> &'static Path {
    Path::new(env!("CARGO_MANIFEST_DIR"))
}

#[test]
fn rosbags_reencodes_our_cdr_identically_and_agrees_on_hashes() {
    let Some(python) = ppt_testkit::interop_python(&["rosbags"]) else {
        return;
    };
    let dir = std::env::temp_dir().join(format!("ppt-msgs-interop-{}", std::process::id()));
    std::fs::create_dir_all(&dir).expect("temp dir");

    macro_rules! write_sample {
        ($t:ty) => {{
            let value: $t = sampler::sample();
            let (pkg, name) = <$t>::ROS_TYPE.split_once("/msg/").expect("pkg/msg/Type");
            let bytes = cdr::to_bytes(&value).expect("encode");
            std::fs::write(dir.join(format!("{pkg}__{name}.cdr")), bytes).expect("write");
        }};
    }
    ppt_msgs::for_each_message!(write_sample);

    let out = Command::new(&python)
        .arg(manifest_dir().join("tests/interop/rosbags_msgs.py"))
        .arg(manifest_dir().join("msg"))
        .arg(&dir)
        .output()
        .expect("run python");
    let _ = std::fs::remove_dir_all(&dir);
    assert!(
        out.status.success(),
        "rosbags_msgs.py failed:\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let report: BTreeMap<String, serde_json::Value> =
        serde_json::from_slice(&out.stdout).expect("json report");

    assert_eq!(report.len(), registry::all().len());
    for info in registry::all() {
        let entry = &report[info.ros_type];
        assert_eq!(
            entry["same_bytes"], true,
            "{}: rosbags re-encoding differs",
            info.ros_type
        );
        if !RIHS01_EXCEPTIONS.contains(&info.ros_type) {
            assert_eq!(entry["rihs01"], info.type_hash, "{}", info.ros_type);
        }
    }
}
