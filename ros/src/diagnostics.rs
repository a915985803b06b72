//! Per-node counters of what came in, what went out and what was dropped and why, printed as
//! one periodic line so an operator sees a misbehaving input without a debugger.

use std::collections::BTreeMap;

/// Counters by topic and by drop reason.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct Diagnostics {
    received: BTreeMap<String, u64>,
    published: BTreeMap<String, u64>,
    dropped: BTreeMap<String, u64>,
}

impl Diagnostics {
    /// One message received on `topic`.
    pub fn received(&mut self, topic: &str) {
        *self.received.entry(topic.to_string()).or_default() += 1;
    }

    /// One message published on `topic`.
    pub fn published(&mut self, topic: &str) {
        *self.published.entry(topic.to_string()).or_default() += 1;
    }

    /// `n` items dropped for `reason` (a short snake_case word).
    pub fn dropped(&mut self, reason: &str, n: u64) {
        if n > 0 {
            *self.dropped.entry(reason.to_string()).or_default() += n;
        }
    }

    /// Messages received on `topic` so far.
    pub fn received_on(&self, topic: &str) -> u64 {
        self.received.get(topic).copied().unwrap_or(0)
    }

    /// Items dropped for `reason` so far.
    pub fn dropped_for(&self, reason: &str) -> u64 {
        self.dropped.get(reason).copied().unwrap_or(0)
    }

    /// `diagnostics: received /a=3 /b=1; published /c=2; dropped malformed_cdr=1`.
    pub fn line(&self) -> String {
        fn list(m: &BTreeMap<String, u64>) -> String {
            if m.is_empty() {
                return " none".into();
            }
            m.iter().map(|(k, v)| format!(" {k}={v}")).collect()
        }
        format!(
            "diagnostics: received{}; published{}; dropped{}",
            list(&self.received),
            list(&self.published),
            list(&self.dropped)
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn line_lists_counts_by_topic_and_reason() {
        let mut d = Diagnostics::default();
        assert_eq!(
            d.line(),
            "diagnostics: received none; published none; dropped none"
        );
        d.received("/a");
        d.received("/a");
        d.published("/t");
        d.dropped("malformed_cdr", 2);
        d.dropped("nan", 0);
        assert_eq!(
            d.line(),
            "diagnostics: received /a=2; published /t=1; dropped malformed_cdr=2"
        );
        assert_eq!(d.received_on("/a"), 2);
        assert_eq!(d.dropped_for("malformed_cdr"), 2);
        assert_eq!(d.dropped_for("nan"), 0);
    }
}
