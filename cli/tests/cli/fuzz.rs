//! `ppt bench fuzz` on a short budget (CI): every target runs, tries inputs and finds no failure.
//! The long runs are `scripts/fuzz [INPUTS]`; docs/reliability.md gives their counts.

use std::process::Command;

/// Each target for one second, with a fixed seed: exit 0, a row per target with inputs tried
/// and no failure.
#[test]
fn every_fuzz_target_runs_a_second_without_a_failure() {
    let crashes = tempfile::tempdir().unwrap();
    let out = Command::new(env!("CARGO_BIN_EXE_ppt"))
        .args([
            "bench",
            "fuzz",
            "--seconds",
            "1",
            "--seed",
            "7",
            "--crashes",
        ])
        .arg(crashes.path())
        .output()
        .expect("run ppt");
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "ppt bench fuzz failed:\n{stdout}\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
    for target in ["cdr", "mcap", "metadata", "kitti", "table", "toml", "model"] {
        let row = stdout
            .lines()
            .find(|l| l.starts_with(&format!("| {target} |")))
            .unwrap_or_else(|| panic!("no row for {target}:\n{stdout}"));
        let cells: Vec<&str> = row.split('|').map(str::trim).collect();
        // | target | variants | inputs | accepted | rejected | failures | inputs/s |
        let inputs: u64 = cells[3].parse().unwrap();
        let accepted: u64 = cells[4].parse().unwrap();
        let rejected: u64 = cells[5].parse().unwrap();
        let failures: u64 = cells[6].parse().unwrap();
        assert!(inputs > 0, "{row}");
        assert!(accepted > 0 && rejected > 0, "{row}");
        assert_eq!(failures, 0, "{row}");
        assert_eq!(inputs, accepted + rejected, "{row}");
    }
    assert_eq!(std::fs::read_dir(crashes.path()).unwrap().count(), 0);
}

/// An unknown target is an error naming the known ones.
#[test]
fn an_unknown_fuzz_target_is_refused() {
    let out = Command::new(env!("CARGO_BIN_EXE_ppt"))
        .args(["bench", "fuzz", "--targets", "cdr,nope", "--seconds", "1"])
        .output()
        .expect("run ppt");
    assert!(!out.status.success());
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(
        stderr.contains("nope") && stderr.contains("metadata"),
        "{stderr}"
    );
}
