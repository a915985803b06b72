//! Reading damaged bags: the bag reader yields every message of the intact chunks and an error
//! for each damaged part; the offline commands skip those parts (with a warning, and a summary
//! of what was lost and when) unless `--strict` makes the first one fatal.

use ppt_rosbag::{BagError, RawMessage};

/// A damaged part of a bag that was skipped.
#[derive(Debug, Clone, PartialEq)]
pub struct Skipped {
    /// The reader's error.
    pub error: String,
    /// The log times of the lost messages, when the bag's index knows them.
    pub lost_ns: Option<(u64, u64)>,
    /// Log time of the last message read before it, if any.
    pub after_ns: Option<u64>,
    /// Log time of the first message read after it (`None`: none came after).
    pub before_ns: Option<u64>,
}

/// The messages of a bag reader, with damaged parts skipped unless `strict`.
pub struct Recovering<I> {
    inner: I,
    strict: bool,
    first_ok: Option<u64>,
    last_ok: Option<u64>,
    /// The damaged parts skipped so far.
    pub skipped: Vec<Skipped>,
}

impl<I> Recovering<I> {
    /// Wraps `messages` (from `BagReader::messages`).
    pub fn new(messages: I, strict: bool) -> Self {
        Self {
            inner: messages,
            strict,
            first_ok: None,
            last_ok: None,
            skipped: Vec::new(),
        }
    }

    /// One line on what was lost, with times in seconds after the first message read, or
    /// `None` when nothing was.
    pub fn summary(&self) -> Option<String> {
        if self.skipped.is_empty() {
            return None;
        }
        let start_ns = self.first_ok.unwrap_or(0);
        let at = |t: u64| format!("{:.2} s", t.saturating_sub(start_ns) as f64 * 1e-9);
        let ranges: Vec<String> = self
            .skipped
            .iter()
            .map(|s| match (s.lost_ns, s.after_ns, s.before_ns) {
                (Some((a, b)), _, _) => format!("from {} to {}", at(a), at(b)),
                (None, Some(a), Some(b)) => format!("between {} and {}", at(a), at(b)),
                (None, Some(a), None) => format!("after {}", at(a)),
                (None, None, Some(b)) => format!("before {}", at(b)),
                (None, None, None) => "everything".to_string(),
            })
            .collect();
        Some(format!(
            "{} damaged part(s) of the input skipped (--strict refuses them): messages lost {}",
            self.skipped.len(),
            ranges.join(", ")
        ))
    }
}

impl<I: Iterator<Item = Result<RawMessage, BagError>>> Iterator for Recovering<I> {
    type Item = Result<RawMessage, BagError>;

    fn next(&mut self) -> Option<Self::Item> {
        loop {
            match self.inner.next()? {
                Ok(m) => {
                    for s in self.skipped.iter_mut().rev() {
                        if s.before_ns.is_some() {
                            break;
                        }
                        s.before_ns = Some(m.log_time_ns);
                    }
                    self.first_ok.get_or_insert(m.log_time_ns);
                    self.last_ok = Some(m.log_time_ns);
                    return Some(Ok(m));
                }
                Err(e) if self.strict => return Some(Err(e)),
                Err(e) => {
                    tracing::warn!("skipping a damaged part of the bag: {e}");
                    self.skipped.push(Skipped {
                        lost_ns: e.lost_range(),
                        error: e.to_string(),
                        after_ns: self.last_ok,
                        before_ns: None,
                    });
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn msg(t: u64) -> Result<RawMessage, BagError> {
        Ok(RawMessage {
            topic: "/a".into(),
            ros_type: "std_msgs/msg/Empty".into(),
            log_time_ns: t,
            publish_time_ns: t,
            data: vec![],
        })
    }

    fn damage() -> Result<RawMessage, BagError> {
        Err(BagError::NoStorageFiles { path: "x".into() })
    }

    #[test]
    fn damage_is_skipped_and_placed_between_the_messages_around_it() {
        let items = vec![msg(1_000_000_000), damage(), msg(3_000_000_000), damage()];
        let chunk = Err(BagError::DamagedChunk {
            start_ns: 1_500_000_000,
            end_ns: 2_500_000_000,
            source: Box::new(BagError::NoStorageFiles { path: "x".into() }),
        });
        let items = std::iter::once(msg(500_000_000))
            .chain(std::iter::once(chunk))
            .chain(items);
        let mut r = Recovering::new(items, false);
        let times: Vec<u64> = (&mut r).map(|m| m.unwrap().log_time_ns).collect();
        assert_eq!(times, [500_000_000, 1_000_000_000, 3_000_000_000]);
        assert_eq!(r.skipped.len(), 3);
        assert_eq!(r.skipped[1].before_ns, Some(3_000_000_000));
        assert_eq!(r.skipped[2].after_ns, Some(3_000_000_000));
        // Times from the first message read (0.5 s); the chunk's own range where it is known.
        let s = r.summary().unwrap();
        assert!(s.contains("from 1.00 s to 2.00 s"), "{s}");
        assert!(s.contains("between 0.50 s and 2.50 s"), "{s}");
        assert!(s.contains("after 2.50 s"), "{s}");
    }

    #[test]
    fn strict_stops_at_the_first_damage() {
        let items = vec![msg(1), damage(), msg(3)];
        let mut r = Recovering::new(items.into_iter(), true);
        assert!(r.next().unwrap().is_ok());
        assert!(r.next().unwrap().is_err());
        assert!(Recovering::new(vec![msg(1)].into_iter(), true)
            .summary()
            .is_none());
    }
}
