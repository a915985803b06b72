//! Full `ros2msg` schema text, concatenated the way rosbag2 writes MCAP schemas.
//!
//! rosbag2's `LocalMessageDefinitionSource::get_full_text` starts with the root `.msg` text
//! and, for each dependency in a `std::set<std::string>` (so sorted byte-wise by `pkg/Type`),
//! not seen before anywhere in the walk, appends `"\n"`, a line of 80 `=`, `"MSG: pkg/Type\n"`
//! and then (recursively, depth first) that dependency's own full text.

use std::collections::{BTreeMap, BTreeSet, HashSet};

use crate::parse::{BaseType, MsgSpec};

/// Sorted set of `pkg/Type` names that a message's fields reference directly.
pub fn direct_dependencies(spec: &MsgSpec) -> BTreeSet<String> {
    spec.fields
        .iter()
        .filter_map(|f| match &f.ty.base {
            BaseType::Nested { package, name } => Some(format!("{package}/{name}")),
            _ => None,
        })
        .collect()
}

/// Builds the concatenated definition of `root` (a `pkg/Type` key of `specs`).
pub fn full_definition(root: &str, specs: &BTreeMap<String, MsgSpec>) -> Result<String, String> {
    let mut seen = HashSet::new();
    append(root, specs, &mut seen, 64)
}

fn append(
    name: &str,
    specs: &BTreeMap<String, MsgSpec>,
    seen: &mut HashSet<String>,
    depth: u32,
) -> Result<String, String> {
    if depth == 0 {
        return Err(format!("dependency chain too deep at {name}"));
    }
    let spec = specs
        .get(name)
        .ok_or_else(|| format!("unknown message type {name}"))?;
    let mut out = spec.text.clone();
    for dep in direct_dependencies(spec) {
        if seen.insert(dep.clone()) {
            out.push('\n');
            out.push_str(&"=".repeat(80));
            out.push('\n');
            out.push_str("MSG: ");
            out.push_str(&dep);
            out.push('\n');
            out.push_str(&append(&dep, specs, seen, depth - 1)?);
        }
    }
    Ok(out)
}
