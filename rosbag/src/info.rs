//! `BagInfo`: the summary `ros2 bag info` prints, rendered in the same layout.

use std::fmt;

use crate::reader::TopicSummary;

/// Bag summary printed by `ppt bag info`.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct BagInfo {
    /// Storage file names.
    pub files: Vec<String>,
    /// Total size of the storage files in bytes.
    pub bag_size: u64,
    /// Storage plugin id (`mcap`).
    pub storage_id: String,
    /// ROS distribution from the metadata (empty when unknown).
    pub ros_distro: String,
    /// Log time of the first message.
    pub start_ns: Option<u64>,
    /// Log time of the last message.
    pub end_ns: Option<u64>,
    /// Messages over all topics.
    pub message_count: u64,
    /// Per-topic information.
    pub topics: Vec<TopicSummary>,
}

const LABEL: usize = 19;

impl fmt::Display for BagInfo {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let start = self.start_ns.unwrap_or(0);
        let end = self.end_ns.unwrap_or(start);
        writeln!(f)?;
        write_list(f, "Files:", &self.files)?;
        writeln!(f, "{:LABEL$}{}", "Bag size:", format_size(self.bag_size))?;
        writeln!(f, "{:LABEL$}{}", "Storage id:", self.storage_id)?;
        writeln!(f, "{:LABEL$}{}", "ROS Distro:", self.ros_distro)?;
        writeln!(f, "{:LABEL$}{}s", "Duration:", format_seconds(end - start))?;
        writeln!(f, "{:LABEL$}{}", "Start:", format_time(start))?;
        writeln!(f, "{:LABEL$}{}", "End:", format_time(end))?;
        writeln!(f, "{:LABEL$}{}", "Messages:", self.message_count)?;
        let topics: Vec<String> = self
            .topics
            .iter()
            .map(|t| {
                format!(
                    "Topic: {} | Type: {} | Count: {} | Serialization Format: {}",
                    t.name, t.ros_type, t.message_count, t.serialization_format
                )
            })
            .collect();
        write_list(f, "Topic information:", &topics)?;
        writeln!(f, "{:LABEL$}0", "Service:")?;
        writeln!(f, "Service information: ")
    }
}

fn write_list(f: &mut fmt::Formatter<'_>, label: &str, items: &[String]) -> fmt::Result {
    if items.is_empty() {
        return writeln!(f, "{label:LABEL$}");
    }
    for (i, item) in items.iter().enumerate() {
        let label = if i == 0 { label } else { "" };
        writeln!(f, "{label:LABEL$}{item}")?;
    }
    Ok(())
}

/// rosbag2's size format: one decimal in the largest binary unit that keeps the value ≥ 1.
fn format_size(bytes: u64) -> String {
    const UNITS: [&str; 5] = ["B", "KiB", "MiB", "GiB", "TiB"];
    let mut value = bytes as f64;
    let mut unit = 0;
    while value >= 1024.0 && unit + 1 < UNITS.len() {
        value /= 1024.0;
        unit += 1;
    }
    format!("{value:.1} {}", UNITS[unit])
}

fn format_seconds(ns: u64) -> String {
    format!("{}.{:09}", ns / 1_000_000_000, ns % 1_000_000_000)
}

/// `Mon dd YYYY HH:MM:SS.nnnnnnnnn (sec.nsec)` in UTC, like `ros2 bag info` (which uses the
/// local zone; UTC keeps output reproducible).
fn format_time(ns: u64) -> String {
    const MONTHS: [&str; 12] = [
        "Jan", "Feb", "Mar", "Apr", "May", "Jun", "Jul", "Aug", "Sep", "Oct", "Nov", "Dec",
    ];
    let secs = ns / 1_000_000_000;
    let nanos = ns % 1_000_000_000;
    let (year, month, day) = civil_from_days((secs / 86_400) as i64);
    let rem = secs % 86_400;
    let month_name = MONTHS
        .get(month.saturating_sub(1) as usize)
        .copied()
        .unwrap_or("???");
    format!(
        "{month_name} {day:>2} {year} {:02}:{:02}:{:02}.{nanos:09} ({secs}.{nanos:09})",
        rem / 3600,
        rem % 3600 / 60,
        rem % 60
    )
}

/// Proleptic Gregorian date of a day count since 1970-01-01 (H. Hinnant's algorithm).
fn civil_from_days(days: i64) -> (i64, u32, u32) {
    let z = days + 719_468;
    let era = z.div_euclid(146_097);
    let doe = z.rem_euclid(146_097);
    let yoe = (doe - doe / 1460 + doe / 36_524 - doe / 146_096) / 365;
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    let mp = (5 * doy + 2) / 153;
    let day = (doy - (153 * mp + 2) / 5 + 1) as u32;
    let month = if mp < 10 { mp + 3 } else { mp - 9 } as u32;
    let year = yoe + era * 400 + i64::from(month <= 2);
    (year, month, day)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn formats_times_sizes_and_durations_like_ros2_bag_info() {
        assert_eq!(
            format_time(1_700_000_000_050_000_000),
            "Nov 14 2023 22:13:20.050000000 (1700000000.050000000)"
        );
        assert_eq!(
            format_time(951_782_400_000_000_000),
            "Feb 29 2000 00:00:00.000000000 (951782400.000000000)"
        );
        assert_eq!(
            format_time(0),
            "Jan  1 1970 00:00:00.000000000 (0.000000000)"
        );
        assert_eq!(format_size(512), "512.0 B");
        assert_eq!(format_size(24_883), "24.3 KiB");
        assert_eq!(format_size(3 * 1024 * 1024), "3.0 MiB");
        assert_eq!(format_seconds(9_000_000_001), "9.000000001");
    }

    #[test]
    fn display_lists_files_and_topics_on_aligned_lines() {
        let topic = |name: &str, n| TopicSummary {
            name: name.into(),
            ros_type: "std_msgs/msg/String".into(),
            definition: "string data".into(),
            schema_encoding: "ros2msg".into(),
            serialization_format: "cdr".into(),
            message_count: n,
            offered_qos_profiles: String::new(),
            type_hash: None,
        };
        let info = BagInfo {
            files: vec!["b_0.mcap".into(), "b_1.mcap".into()],
            bag_size: 2048,
            storage_id: "mcap".into(),
            ros_distro: "jazzy".into(),
            start_ns: Some(1_000_000_000),
            end_ns: Some(3_500_000_000),
            message_count: 3,
            topics: vec![topic("/a", 2), topic("/b", 1)],
        };
        let expected = "
Files:             b_0.mcap
                   b_1.mcap
Bag size:          2.0 KiB
Storage id:        mcap
ROS Distro:        jazzy
Duration:          2.500000000s
Start:             Jan  1 1970 00:00:01.000000000 (1.000000000)
End:               Jan  1 1970 00:00:03.500000000 (3.500000000)
Messages:          3
Topic information: Topic: /a | Type: std_msgs/msg/String | Count: 2 | Serialization Format: cdr
                   Topic: /b | Type: std_msgs/msg/String | Count: 1 | Serialization Format: cdr
Service:           0
Service information: 
";
        assert_eq!(info.to_string(), expected);
    }
}
