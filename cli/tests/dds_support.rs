//! Helpers of the DDS tests: every DDS process runs inside `scripts/netns` (a private network
//! namespace with only loopback), started as one `sh -c` script per test. When namespaces
//! cannot be created the tests print SKIP, and fail under `CI`.

#![allow(dead_code)]

use std::path::{Path, PathBuf};
use std::process::{Command, Output};
use std::sync::Mutex;

use ppt_msgs::autoware_perception_msgs::TrackedObjects;
use ppt_msgs::cdr;
use ppt_rosbag::BagReader;

/// DDS tests run one at a time: each starts several processes on a 2-core machine.
pub static SERIAL: Mutex<()> = Mutex::new(());

/// The workspace root.
pub fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .map(Path::to_path_buf)
        .unwrap_or_default()
}

/// The `ppt` binary under test.
pub fn ppt() -> PathBuf {
    PathBuf::from(env!("CARGO_BIN_EXE_ppt"))
}

/// Runs `ppt ARGS` outside any namespace (bag-only commands).
pub fn ppt_ok(args: &[&str]) -> String {
    let out = Command::new(ppt())
        .args(args)
        .output()
        .expect("running ppt");
    assert!(
        out.status.success(),
        "ppt {args:?} failed:\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
    String::from_utf8_lossy(&out.stdout).into_owned()
}

/// Whether `scripts/netns` works here; prints SKIP (or panics under CI) when it does not.
pub fn netns_or_skip(test: &str) -> bool {
    let ok = Command::new(root().join("scripts/netns"))
        .arg("true")
        .output()
        .is_ok_and(|o| o.status.success());
    if !ok {
        assert!(
            std::env::var_os("CI").is_none(),
            "{test}: cannot create a network namespace (scripts/netns) under CI"
        );
        println!("SKIP {test}: cannot create a network namespace with scripts/netns");
    }
    ok
}

/// Runs `script` with `sh -c` inside a loopback-only namespace, with `$PPT` the binary and
/// `$T` the test folder, killed after `limit_s` seconds.
pub fn in_netns(script: &str, dir: &Path, limit_s: u32) -> Output {
    let full = format!("set -u\n{script}");
    Command::new(root().join("scripts/netns"))
        .args(["timeout", &limit_s.to_string(), "sh", "-c", &full])
        .env("PPT", ppt())
        .env("T", dir)
        .env("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
        .env("ROS_DOMAIN_ID", "7")
        .env("PPT_LOG", "info,rustdds=warn,ros2_client=warn")
        .output()
        .expect("running scripts/netns")
}

/// The file's text, or a note that it is missing.
pub fn log(dir: &Path, name: &str) -> String {
    std::fs::read_to_string(dir.join(name)).unwrap_or_else(|e| format!("<{name}: {e}>"))
}

/// Every decoded `/tracks` message of a bag, in log-time order.
pub fn tracks(bag: &Path) -> Vec<TrackedObjects> {
    let reader = BagReader::open(bag).expect("opening tracks bag");
    reader
        .messages(&["/tracks"])
        .map(|m| {
            let m = m.expect("reading /tracks");
            cdr::from_bytes::<TrackedObjects>(&m.data).expect("decoding /tracks")
        })
        .collect()
}

/// Nanoseconds of a header stamp.
pub fn stamp(t: &TrackedObjects) -> i64 {
    i64::from(t.header.stamp.sec) * 1_000_000_000 + i64::from(t.header.stamp.nanosec)
}
