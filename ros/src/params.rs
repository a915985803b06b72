//! Typed node parameters: each node declares its parameters with defaults; params files
//! (`ros2 param dump` layout) and `-p` override them, and a value of the wrong type is an
//! error at start-up instead of a surprise later.

use std::collections::BTreeMap;
use std::path::Path;

pub use ros2_client::ParameterValue;
use serde_yaml::Value;

use crate::RosError;

/// One parameter a node understands.
#[derive(Debug, Clone, PartialEq)]
pub struct ParamDecl {
    /// Name (dots separate nested YAML keys, as in ROS 2).
    pub name: &'static str,
    /// Default value; fixes the type.
    pub default: ParameterValue,
    /// What it does (shown by `ppt node NAME --help-params`).
    pub description: String,
}

impl ParamDecl {
    /// A declaration.
    pub fn new(
        name: &'static str,
        default: ParameterValue,
        description: impl Into<String>,
    ) -> Self {
        Self {
            name,
            default,
            description: description.into(),
        }
    }
}

/// The resolved values of a node's declared parameters.
#[derive(Debug, Clone, PartialEq)]
pub struct ParamSet {
    values: BTreeMap<String, ParameterValue>,
}

fn type_name(v: &ParameterValue) -> &'static str {
    match v {
        ParameterValue::NotSet => "not set",
        ParameterValue::Boolean(_) => "bool",
        ParameterValue::Integer(_) => "integer",
        ParameterValue::Double(_) => "double",
        ParameterValue::String(_) => "string",
        ParameterValue::ByteArray(_) => "byte array",
        ParameterValue::BooleanArray(_) => "bool array",
        ParameterValue::IntegerArray(_) => "integer array",
        ParameterValue::DoubleArray(_) => "double array",
        ParameterValue::StringArray(_) => "string array",
    }
}

fn scalar(v: &Value) -> Option<ParameterValue> {
    match v {
        Value::Bool(b) => Some(ParameterValue::Boolean(*b)),
        Value::Number(n) => n
            .as_i64()
            .map(ParameterValue::Integer)
            .or_else(|| n.as_f64().map(ParameterValue::Double)),
        Value::String(s) => Some(ParameterValue::String(s.clone())),
        _ => None,
    }
}

/// A YAML value as a parameter value; sequences must be homogeneous (integers may mix with
/// doubles, giving a double array). An empty sequence is an empty string array until it is
/// coerced to the declared type.
pub fn value_of_yaml(v: &Value) -> Option<ParameterValue> {
    let Value::Sequence(items) = v else {
        return scalar(v);
    };
    let items: Vec<ParameterValue> = items.iter().map(scalar).collect::<Option<_>>()?;
    if items.is_empty() {
        return Some(ParameterValue::StringArray(vec![]));
    }
    let all = |f: fn(&ParameterValue) -> bool| items.iter().all(f);
    if all(|i| matches!(i, ParameterValue::Boolean(_))) {
        Some(ParameterValue::BooleanArray(
            items
                .iter()
                .filter_map(|i| match i {
                    ParameterValue::Boolean(b) => Some(*b),
                    _ => None,
                })
                .collect(),
        ))
    } else if all(|i| matches!(i, ParameterValue::Integer(_))) {
        Some(ParameterValue::IntegerArray(
            items
                .iter()
                .filter_map(|i| match i {
                    ParameterValue::Integer(n) => Some(*n),
                    _ => None,
                })
                .collect(),
        ))
    } else if all(|i| matches!(i, ParameterValue::Integer(_) | ParameterValue::Double(_))) {
        Some(ParameterValue::DoubleArray(
            items
                .iter()
                .filter_map(|i| match i {
                    ParameterValue::Integer(n) => Some(*n as f64),
                    ParameterValue::Double(x) => Some(*x),
                    _ => None,
                })
                .collect(),
        ))
    } else if all(|i| matches!(i, ParameterValue::String(_))) {
        Some(ParameterValue::StringArray(
            items
                .iter()
                .filter_map(|i| match i {
                    ParameterValue::String(s) => Some(s.clone()),
                    _ => None,
                })
                .collect(),
        ))
    } else {
        None
    }
}

/// `value` converted to the type of `declared`: integers widen to doubles, empty arrays take
/// the declared array type; anything else must match exactly.
fn coerce(
    name: &str,
    declared: &ParameterValue,
    value: ParameterValue,
) -> Result<ParameterValue, RosError> {
    use ParameterValue as P;
    let out = match (declared, value) {
        (P::Double(_), P::Integer(n)) => P::Double(n as f64),
        (P::DoubleArray(_), P::IntegerArray(v)) => {
            P::DoubleArray(v.into_iter().map(|n| n as f64).collect())
        }
        (P::BooleanArray(_), P::StringArray(v)) if v.is_empty() => P::BooleanArray(vec![]),
        (P::IntegerArray(_), P::StringArray(v)) if v.is_empty() => P::IntegerArray(vec![]),
        (P::DoubleArray(_), P::StringArray(v)) if v.is_empty() => P::DoubleArray(vec![]),
        (d, v) if std::mem::discriminant(d) == std::mem::discriminant(&v) => v,
        (d, v) => {
            return Err(RosError::Param {
                name: name.to_string(),
                reason: format!("expected {}, got {} ({v:?})", type_name(d), type_name(&v)),
            })
        }
    };
    Ok(out)
}

fn flatten(prefix: &str, v: &Value, out: &mut Vec<(String, Value)>) {
    match v {
        Value::Mapping(m) => {
            for (k, child) in m {
                let key = match k {
                    Value::String(s) => s.clone(),
                    other => serde_yaml::to_string(other)
                        .unwrap_or_default()
                        .trim()
                        .to_string(),
                };
                let name = if prefix.is_empty() {
                    key
                } else {
                    format!("{prefix}.{key}")
                };
                flatten(&name, child, out);
            }
        }
        other => out.push((prefix.to_string(), other.clone())),
    }
}

/// How specifically a params-file key names a node: `None` if it does not apply.
fn key_rank(key: &str, fqn: &str, base: &str) -> Option<u8> {
    let key = key.trim();
    if key == "/**" || key == "**" {
        Some(0)
    } else if key.strip_prefix("/**/") == Some(base) {
        Some(1)
    } else if key.trim_start_matches('/') == fqn.trim_start_matches('/') {
        // `/ns/node`, or a bare `node` for a node in the root namespace.
        Some(2)
    } else {
        None
    }
}

/// The `name -> value` pairs a params file gives the node `fqn` (`/ns/base`), least specific
/// entries first so more specific ones override them.
pub fn params_from_file(path: &Path, fqn: &str) -> Result<Vec<(String, Value)>, RosError> {
    let err = |reason: String| RosError::ParamsFile {
        path: path.to_path_buf(),
        reason,
    };
    let text = std::fs::read_to_string(path).map_err(|e| err(e.to_string()))?;
    let doc: Value = serde_yaml::from_str(&text).map_err(|e| err(e.to_string()))?;
    let Value::Mapping(nodes) = doc else {
        return Err(err(
            "top level must map node names to {ros__parameters: ...}".into(),
        ));
    };
    let base = fqn.rsplit('/').next().unwrap_or(fqn);
    let mut ranked = Vec::new();
    for (key, body) in &nodes {
        let Value::String(key) = key else {
            return Err(err(format!("node key {key:?} is not a string")));
        };
        let Some(rank) = key_rank(key, fqn, base) else {
            continue;
        };
        let params = body
            .get("ros__parameters")
            .ok_or_else(|| err(format!("{key}: missing ros__parameters")))?;
        let mut flat = Vec::new();
        flatten("", params, &mut flat);
        ranked.push((rank, flat));
    }
    ranked.sort_by_key(|(rank, _)| *rank);
    Ok(ranked.into_iter().flat_map(|(_, f)| f).collect())
}

impl ParamSet {
    /// Resolves `decls` for node `fqn`: defaults, then each params file in order, then each
    /// `-p name:=yaml` override. Names that no declaration knows are errors (a typo would
    /// otherwise be ignored silently).
    pub fn resolve(
        decls: &[ParamDecl],
        fqn: &str,
        files: &[impl AsRef<Path>],
        overrides: &[(String, String)],
    ) -> Result<Self, RosError> {
        let mut values: BTreeMap<String, ParameterValue> = decls
            .iter()
            .map(|d| (d.name.to_string(), d.default.clone()))
            .collect();
        let mut set = |name: &str, v: &Value| -> Result<(), RosError> {
            let declared = values.get(name).ok_or_else(|| RosError::Param {
                name: name.to_string(),
                reason: format!(
                    "not declared by this node (known: {})",
                    decls.iter().map(|d| d.name).collect::<Vec<_>>().join(", ")
                ),
            })?;
            let pv = value_of_yaml(v).ok_or_else(|| RosError::Param {
                name: name.to_string(),
                reason: format!("unsupported value {v:?}"),
            })?;
            let pv = coerce(name, declared, pv)?;
            values.insert(name.to_string(), pv);
            Ok(())
        };
        for f in files {
            for (name, v) in params_from_file(f.as_ref(), fqn)? {
                set(&name, &v)?;
            }
        }
        for (name, text) in overrides {
            let v: Value = serde_yaml::from_str(text).map_err(|e| RosError::Param {
                name: name.clone(),
                reason: format!("value {text:?} is not YAML: {e}"),
            })?;
            set(name, &v)?;
        }
        Ok(Self { values })
    }

    /// Every parameter with its value, by name.
    pub fn iter(&self) -> impl Iterator<Item = (&str, &ParameterValue)> {
        self.values.iter().map(|(k, v)| (k.as_str(), v))
    }

    fn get(&self, name: &str) -> Result<&ParameterValue, RosError> {
        self.values.get(name).ok_or_else(|| RosError::Param {
            name: name.to_string(),
            reason: "not declared".into(),
        })
    }

    fn wrong(&self, name: &str, want: &str) -> RosError {
        RosError::Param {
            name: name.to_string(),
            reason: format!("is not a {want}"),
        }
    }

    /// A declared bool.
    pub fn bool(&self, name: &str) -> Result<bool, RosError> {
        match self.get(name)? {
            ParameterValue::Boolean(b) => Ok(*b),
            _ => Err(self.wrong(name, "bool")),
        }
    }

    /// A declared integer.
    pub fn int(&self, name: &str) -> Result<i64, RosError> {
        match self.get(name)? {
            ParameterValue::Integer(n) => Ok(*n),
            _ => Err(self.wrong(name, "integer")),
        }
    }

    /// A declared double.
    pub fn double(&self, name: &str) -> Result<f64, RosError> {
        match self.get(name)? {
            ParameterValue::Double(x) => Ok(*x),
            _ => Err(self.wrong(name, "double")),
        }
    }

    /// A declared string.
    pub fn string(&self, name: &str) -> Result<&str, RosError> {
        match self.get(name)? {
            ParameterValue::String(s) => Ok(s),
            _ => Err(self.wrong(name, "string")),
        }
    }

    /// A declared string array.
    pub fn strings(&self, name: &str) -> Result<&[String], RosError> {
        match self.get(name)? {
            ParameterValue::StringArray(s) => Ok(s),
            _ => Err(self.wrong(name, "string array")),
        }
    }

    /// A declared non-negative integer as a `usize` (depths, counts).
    pub fn count(&self, name: &str) -> Result<usize, RosError> {
        let n = self.int(name)?;
        usize::try_from(n).map_err(|_| RosError::Param {
            name: name.to_string(),
            reason: format!("must not be negative, got {n}"),
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::io::Write;

    fn decls() -> Vec<ParamDecl> {
        vec![
            ParamDecl::new("qos_depth", ParameterValue::Integer(100), ""),
            ParamDecl::new("max_age_s", ParameterValue::Double(1.0), ""),
            ParamDecl::new("use_sim_time", ParameterValue::Boolean(false), ""),
            ParamDecl::new("frame", ParameterValue::String("map".into()), ""),
            ParamDecl::new(
                "inputs",
                ParameterValue::StringArray(vec!["/detections".into()]),
                "",
            ),
            ParamDecl::new("gate.iou", ParameterValue::Double(0.1), ""),
        ]
    }

    fn file(text: &str) -> tempfile::NamedTempFile {
        let mut f = tempfile::NamedTempFile::new().unwrap();
        f.write_all(text.as_bytes()).unwrap();
        f
    }

    #[test]
    fn defaults_then_files_then_overrides() {
        let f = file(
            "/**:\n  ros__parameters:\n    use_sim_time: true\n    qos_depth: 7\n\
             /robot/tracker:\n  ros__parameters:\n    qos_depth: 9\n    gate:\n      iou: 2\n\
             other:\n  ros__parameters:\n    qos_depth: 1000\n",
        );
        let p = ParamSet::resolve(
            &decls(),
            "/robot/tracker",
            &[f.path()],
            &[("inputs".into(), "[/a, /b]".into())],
        )
        .unwrap();
        assert!(p.bool("use_sim_time").unwrap());
        // The node-specific entry beats the wildcard even though the wildcard came first.
        assert_eq!(p.int("qos_depth").unwrap(), 9);
        // Integers widen to doubles; nested keys flatten with dots.
        assert_eq!(p.double("gate.iou").unwrap(), 2.0);
        assert_eq!(p.double("max_age_s").unwrap(), 1.0);
        assert_eq!(p.strings("inputs").unwrap(), ["/a", "/b"]);
        assert_eq!(p.string("frame").unwrap(), "map");
    }

    #[test]
    fn wildcard_with_base_name_and_bare_names() {
        let f = file("/**/tracker:\n  ros__parameters:\n    qos_depth: 3\n");
        let p = ParamSet::resolve(
            &decls(),
            "/x/tracker",
            &[f.path()],
            &[] as &[(String, String)],
        )
        .unwrap();
        assert_eq!(p.int("qos_depth").unwrap(), 3);
        let f = file("tracker:\n  ros__parameters:\n    qos_depth: 4\n");
        let p = ParamSet::resolve(
            &decls(),
            "/tracker",
            &[f.path()],
            &[] as &[(String, String)],
        )
        .unwrap();
        assert_eq!(p.int("qos_depth").unwrap(), 4);
    }

    #[test]
    fn type_errors_and_unknown_names_fail() {
        let none: [&Path; 0] = [];
        for (k, v) in [
            ("qos_depth", "1.5"),
            ("frame", "3"),
            ("use_sim_time", "yes please"),
            ("nope", "1"),
            ("inputs", "[1, a]"),
        ] {
            let r = ParamSet::resolve(&decls(), "/n", &none, &[(k.into(), v.into())]);
            assert!(r.is_err(), "{k}:={v}");
        }
        let f = file("- just a list\n");
        assert!(
            ParamSet::resolve(&decls(), "/n", &[f.path()], &[] as &[(String, String)]).is_err()
        );
        let p =
            ParamSet::resolve(&decls(), "/n", &none, &[("qos_depth".into(), "-1".into())]).unwrap();
        assert!(p.count("qos_depth").is_err());
    }
}
