//! ROS name resolution and remapping: a node declares topics by their default names, and the
//! namespace and `-r` rules decide what it really uses.

use crate::args::Remap;
use crate::RosError;

/// Resolves topic names for one node.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Names {
    namespace: String,
    node: String,
    remaps: Vec<Remap>,
}

fn check_name(name: &str, what: &str) -> Result<(), RosError> {
    let bad = |reason: &str| RosError::Name {
        name: name.to_string(),
        reason: format!("{what}: {reason}"),
    };
    if name.is_empty() {
        return Err(bad("empty"));
    }
    if name.contains("//") {
        return Err(bad("repeated '/'"));
    }
    if name.len() > 1 && name.ends_with('/') {
        return Err(bad("ends with '/'"));
    }
    let ok = name
        .chars()
        .all(|c| c.is_ascii_alphanumeric() || c == '_' || c == '/' || c == '~');
    if !ok {
        return Err(bad("only letters, digits, '_' and '/' are allowed"));
    }
    if name
        .split('/')
        .any(|tok| tok.starts_with(|c: char| c.is_ascii_digit()))
    {
        return Err(bad("a token starts with a digit"));
    }
    Ok(())
}

impl Names {
    /// Names for node `node` in `namespace` (absolute, `/` for the root).
    pub fn new(namespace: &str, node: &str, remaps: Vec<Remap>) -> Result<Self, RosError> {
        let namespace = if namespace.starts_with('/') {
            namespace.to_string()
        } else {
            format!("/{namespace}")
        };
        check_name(&namespace, "namespace")?;
        check_name(node, "node name")?;
        if node.contains('/') || node.contains('~') {
            return Err(RosError::Name {
                name: node.to_string(),
                reason: "node name must be a single token".into(),
            });
        }
        Ok(Self {
            namespace,
            node: node.to_string(),
            remaps,
        })
    }

    /// The node's base name.
    pub fn node(&self) -> &str {
        &self.node
    }

    /// The node's namespace (absolute).
    pub fn namespace(&self) -> &str {
        &self.namespace
    }

    /// `/ns/node`.
    pub fn fully_qualified(&self) -> String {
        self.join(&self.namespace, &self.node)
    }

    fn join(&self, ns: &str, name: &str) -> String {
        if ns == "/" {
            format!("/{name}")
        } else {
            format!("{ns}/{name}")
        }
    }

    /// Expands `name` to an absolute name without remapping: `/x` stays, `~/x` is under the
    /// node, `x` is under the namespace.
    pub fn expand(&self, name: &str) -> Result<String, RosError> {
        check_name(name, "topic")?;
        if name.starts_with('/') {
            Ok(name.to_string())
        } else if let Some(rest) = name.strip_prefix("~/") {
            Ok(self.join(&self.fully_qualified(), rest))
        } else if name == "~" {
            Ok(self.fully_qualified())
        } else {
            Ok(self.join(&self.namespace, name))
        }
    }

    /// The topic this node really uses for `name`: expanded, then the first matching remap
    /// rule (both sides expanded) applied, as rcl does.
    pub fn resolve(&self, name: &str) -> Result<String, RosError> {
        let expanded = self.expand(name)?;
        for rule in &self.remaps {
            if rule.node.as_deref().is_some_and(|n| n != self.node) {
                continue;
            }
            if self.expand(&rule.from)? == expanded {
                return self.expand(&rule.to);
            }
        }
        Ok(expanded)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn remap(node: Option<&str>, from: &str, to: &str) -> Remap {
        Remap {
            node: node.map(str::to_string),
            from: from.into(),
            to: to.into(),
        }
    }

    #[test]
    fn expands_relative_private_and_absolute_names() {
        let n = Names::new("/robot", "tracker", vec![]).unwrap();
        assert_eq!(n.fully_qualified(), "/robot/tracker");
        assert_eq!(n.expand("/tf").unwrap(), "/tf");
        assert_eq!(n.expand("tracks").unwrap(), "/robot/tracks");
        assert_eq!(n.expand("~/diag").unwrap(), "/robot/tracker/diag");
        let root = Names::new("/", "tracker", vec![]).unwrap();
        assert_eq!(root.expand("tracks").unwrap(), "/tracks");
    }

    #[test]
    fn remaps_match_expanded_names_and_respect_the_node_prefix() {
        let n = Names::new(
            "/robot",
            "tracker",
            vec![
                remap(None, "detections", "/perception/objects"),
                remap(Some("other"), "/tf", "/never"),
                remap(Some("tracker"), "/tracks", "out"),
            ],
        )
        .unwrap();
        // `detections` expands to /robot/detections, which the rule names.
        assert_eq!(n.resolve("detections").unwrap(), "/perception/objects");
        assert_eq!(n.resolve("/detections").unwrap(), "/detections");
        assert_eq!(n.resolve("/tf").unwrap(), "/tf");
        assert_eq!(n.resolve("/tracks").unwrap(), "/robot/out");
    }

    #[test]
    fn invalid_names_are_rejected() {
        let n = Names::new("/", "node", vec![]).unwrap();
        for bad in ["", "a//b", "a/", "9lives", "a-b", "a/1b"] {
            assert!(n.expand(bad).is_err(), "{bad}");
        }
        assert!(Names::new("/", "a/b", vec![]).is_err());
    }
}
