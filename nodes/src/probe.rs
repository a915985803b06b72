//! `ppt node probe`: a measuring subscriber. For every message on its topics it writes one
//! line `topic,stamp_ns,recv_ns,bytes,objects` (header stamp, system-clock receive time,
//! payload size, length of the first sequence after the header: the detections or objects of
//! the pipeline's messages) to a CSV file without decoding the rest of the payload, so
//! latencies between topics can be computed per stamp (`ppt bench pipeline` does). Every process on one machine shares the
//! clock, so receive times of different topics compare directly.

use std::fs::File;
use std::io::{BufWriter, Write};
use std::time::{SystemTime, UNIX_EPOCH};

use anyhow::{Context, Result};
use ppt_ros::{Incoming, ParamDecl, ParameterValue, RosNode, SubId};

use super::{subscribe_topic_list, topic_list_params, IdleStop, StageNode};

/// Header fields of the CSV the probe writes.
pub const PROBE_CSV_HEADER: &str = "topic,stamp_ns,recv_ns,bytes,objects";

/// The probe node.
pub(super) struct ProbeNode {
    out: Option<BufWriter<File>>,
    topics: Vec<(SubId, String)>,
    idle: IdleStop,
    lines: u64,
}

/// The header stamp of a CDR payload whose message starts with `std_msgs/Header` (every
/// stamped message does), and the length of the sequence that follows the header when there
/// is one: the encapsulation header, `sec` (int32), `nanosec` (uint32), `frame_id` (string),
/// then a uint32 length aligned to 4 bytes.
pub fn header_stamp_and_len(payload: &[u8]) -> Option<(i64, Option<u32>)> {
    let little = match payload.get(..2)? {
        [0x00, 0x01] | [0x00, 0x03] => true,
        [0x00, 0x00] | [0x00, 0x02] => false,
        _ => return None,
    };
    let word = |at: usize| -> Option<[u8; 4]> { payload.get(at..at + 4)?.try_into().ok() };
    let (sec, nsec) = (word(4)?, word(8)?);
    let (sec, nsec) = if little {
        (i32::from_le_bytes(sec), u32::from_le_bytes(nsec))
    } else {
        (i32::from_be_bytes(sec), u32::from_be_bytes(nsec))
    };
    if nsec >= 1_000_000_000 {
        return None;
    }
    let stamp = i64::from(sec) * 1_000_000_000 + i64::from(nsec);
    let u32_at = |at: usize| {
        word(at).map(|w| {
            if little {
                u32::from_le_bytes(w)
            } else {
                u32::from_be_bytes(w)
            }
        })
    };
    // CDR alignment is relative to the end of the 4-byte encapsulation header.
    let len = u32_at(12).and_then(|n| {
        let end = 16usize.checked_add(usize::try_from(n).ok()?)?;
        u32_at(4 + (end - 4).div_ceil(4) * 4)
    });
    Some((stamp, len))
}

impl StageNode for ProbeNode {
    const NAME: &'static str = "probe";

    fn params() -> Vec<ParamDecl> {
        let mut params = topic_list_params(
            &[
                "/detections",
                "/detections/valid/primary",
                "/tracks",
                "/predictions",
            ],
            &[
                "vision_msgs/msg/Detection3DArray",
                "vision_msgs/msg/Detection3DArray",
                "autoware_perception_msgs/msg/TrackedObjects",
                "autoware_perception_msgs/msg/PredictedObjects",
            ],
            "stamped topics to time",
        )
        .to_vec();
        params.push(ParamDecl::new(
            "output",
            ParameterValue::String(String::new()),
            "CSV file to write (required)",
        ));
        params.push(IdleStop::param());
        params
    }

    fn setup(node: &mut RosNode) -> Result<Self> {
        let p = node.params().clone();
        let out = p.string("output")?;
        anyhow::ensure!(!out.is_empty(), "probe needs -p output:=FILE.csv");
        let mut file =
            BufWriter::new(File::create(out).with_context(|| format!("creating {out}"))?);
        writeln!(file, "{PROBE_CSV_HEADER}").with_context(|| format!("writing {out}"))?;
        let topics = subscribe_topic_list(node)?
            .into_iter()
            .map(|(sub, _)| (sub, node.sub_topic(sub).to_string()))
            .collect();
        Ok(Self {
            out: Some(file),
            topics,
            idle: IdleStop::from_params(&p)?,
            lines: 0,
        })
    }

    fn on_message(&mut self, node: &mut RosNode, m: &Incoming) -> Result<()> {
        let recv = SystemTime::now()
            .duration_since(UNIX_EPOCH)
            .unwrap_or_default()
            .as_nanos();
        let (Some(out), Some((_, topic))) = (
            self.out.as_mut(),
            self.topics.iter().find(|(s, _)| *s == m.sub),
        ) else {
            return Ok(());
        };
        self.idle.saw_message();
        let Some((stamp, objects)) = header_stamp_and_len(&m.payload.0) else {
            node.diagnostics_mut().dropped("no_header", 1);
            return Ok(());
        };
        let objects = objects.map(|n| n.to_string()).unwrap_or_default();
        writeln!(
            out,
            "{topic},{stamp},{recv},{},{objects}",
            m.payload.0.len()
        )
        .context("writing the probe CSV")?;
        self.lines += 1;
        Ok(())
    }

    fn counters(&self) -> String {
        format!("probe: lines={}", self.lines)
    }

    fn done(&self) -> bool {
        self.idle.done()
    }

    fn finish(mut self, _node: &mut RosNode) -> Result<()> {
        if let Some(mut out) = self.out.take() {
            out.flush().context("flushing the probe CSV")?;
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn header_stamp_and_object_count_of_real_messages() {
        use ppt_msgs::autoware_perception_msgs::TrackedObjects;
        for frame in ["", "map", "base_link"] {
            let mut msg = TrackedObjects::default();
            msg.header.stamp.sec = 5;
            msg.header.stamp.nanosec = 7;
            msg.header.frame_id = frame.into();
            msg.objects = vec![Default::default(); 3];
            let bytes = ppt_msgs::cdr::to_bytes(&msg).unwrap();
            assert_eq!(
                header_stamp_and_len(&bytes),
                Some((5_000_000_007, Some(3))),
                "{frame:?}"
            );
        }
        let mut be = vec![0x00, 0x00, 0, 0];
        be.extend(5i32.to_be_bytes());
        be.extend(7u32.to_be_bytes());
        assert_eq!(header_stamp_and_len(&be), Some((5_000_000_007, None)));
        assert_eq!(header_stamp_and_len(&be[..9]), None);
        assert_eq!(
            header_stamp_and_len(&[0xff, 0xff, 0, 0, 1, 2, 3, 4, 5, 6, 7, 8]),
            None
        );
    }
}
