//! RIHS01 type-description hashes, computed as `rosidl_generator_type_description` does.
//!
//! The hashed text is the JSON `{"type_description": T, "referenced_type_descriptions": [R...]}`
//! where each description is `{"type_name": "pkg/msg/T", "fields": [...]}` and each field is
//! `{"name": n, "type": {"type_id", "capacity", "string_capacity", "nested_type_name"}}`
//! (`default_value` is removed before hashing), referenced types are all transitive
//! dependencies sorted by name, and the JSON is written like Python's
//! `json.dumps(separators=(", ", ": "))`. The hash is `RIHS01_` + hex sha256 of that text.

use std::collections::{BTreeMap, BTreeSet};

use sha2::{Digest, Sha256};

use crate::definition::direct_dependencies;
use crate::parse::{ArrayKind, BaseType, Field, MsgSpec, Prim};

/// Name rosidl gives the placeholder member of a message without fields.
pub const EMPTY_MEMBER: &str = "structure_needs_at_least_one_member";

/// RIHS01 hash of `root` (a `pkg/Type` key of `specs`).
pub fn type_hash(root: &str, specs: &BTreeMap<String, MsgSpec>) -> Result<String, String> {
    let json = hashable_json(root, specs)?;
    let digest = Sha256::digest(json.as_bytes());
    let hex: String = digest.iter().map(|b| format!("{b:02x}")).collect();
    Ok(format!("RIHS01_{hex}"))
}

/// The canonical JSON text that is hashed.
pub fn hashable_json(root: &str, specs: &BTreeMap<String, MsgSpec>) -> Result<String, String> {
    let spec = lookup(root, specs)?;
    let mut referenced = BTreeSet::new();
    collect_transitive(spec, specs, &mut referenced)?;
    // Sort by the `pkg/msg/T` type name, as rosidl does.
    let mut refs: Vec<&MsgSpec> = referenced
        .iter()
        .map(|n| lookup(n, specs))
        .collect::<Result<_, _>>()?;
    refs.sort_by_key(|s| s.full_name());
    let refs_json: Vec<String> = refs.iter().map(|s| description_json(s)).collect();
    Ok(format!(
        "{{\"type_description\": {}, \"referenced_type_descriptions\": [{}]}}",
        description_json(spec),
        refs_json.join(", ")
    ))
}

fn lookup<'a>(name: &str, specs: &'a BTreeMap<String, MsgSpec>) -> Result<&'a MsgSpec, String> {
    specs
        .get(name)
        .ok_or_else(|| format!("unknown message type {name}"))
}

fn collect_transitive(
    spec: &MsgSpec,
    specs: &BTreeMap<String, MsgSpec>,
    out: &mut BTreeSet<String>,
) -> Result<(), String> {
    for dep in direct_dependencies(spec) {
        if out.insert(dep.clone()) {
            collect_transitive(lookup(&dep, specs)?, specs, out)?;
        }
    }
    Ok(())
}

fn description_json(spec: &MsgSpec) -> String {
    let fields: Vec<String> = if spec.fields.is_empty() {
        vec![field_json(EMPTY_MEMBER, 3, 0, 0, "")]
    } else {
        spec.fields.iter().map(field_entry).collect()
    };
    format!(
        "{{\"type_name\": {}, \"fields\": [{}]}}",
        json_str(&spec.full_name()),
        fields.join(", ")
    )
}

fn field_entry(field: &Field) -> String {
    let (base_id, string_capacity, nested) = match &field.ty.base {
        BaseType::Prim(p) => (prim_type_id(*p), 0, String::new()),
        BaseType::String { bound: None } => (17, 0, String::new()),
        BaseType::String { bound: Some(n) } => (21, *n, String::new()),
        BaseType::Nested { package, name } => (1, 0, format!("{package}/msg/{name}")),
    };
    let (offset, capacity) = match field.ty.array {
        ArrayKind::Scalar => (0, 0),
        ArrayKind::Fixed(n) => (48, n),
        ArrayKind::Bounded(n) => (96, n),
        ArrayKind::Unbounded => (144, 0),
    };
    field_json(
        &field.name,
        base_id + offset,
        capacity,
        string_capacity,
        &nested,
    )
}

fn field_json(
    name: &str,
    type_id: u32,
    capacity: usize,
    string_capacity: usize,
    nested: &str,
) -> String {
    format!(
        "{{\"name\": {}, \"type\": {{\"type_id\": {type_id}, \"capacity\": {capacity}, \
         \"string_capacity\": {string_capacity}, \"nested_type_name\": {}}}}}",
        json_str(name),
        json_str(nested)
    )
}

/// `type_description_interfaces/FieldType` ids; `.msg` `char` is IDL `uint8`, `byte` is `octet`.
fn prim_type_id(p: Prim) -> u32 {
    match p {
        Prim::Int8 => 2,
        Prim::UInt8 | Prim::Char => 3,
        Prim::Int16 => 4,
        Prim::UInt16 => 5,
        Prim::Int32 => 6,
        Prim::UInt32 => 7,
        Prim::Int64 => 8,
        Prim::UInt64 => 9,
        Prim::Float32 => 10,
        Prim::Float64 => 11,
        Prim::Bool => 15,
        Prim::Byte => 16,
    }
}

/// JSON string literal with `ensure_ascii` escaping.
fn json_str(s: &str) -> String {
    let mut out = String::with_capacity(s.len() + 2);
    out.push('"');
    for c in s.chars() {
        match c {
            '"' => out.push_str("\\\""),
            '\\' => out.push_str("\\\\"),
            '\n' => out.push_str("\\n"),
            c if (c as u32) < 0x20 || (c as u32) > 0x7e => {
                let mut buf = [0u16; 2];
                for unit in c.encode_utf16(&mut buf) {
                    out.push_str(&format!("\\u{unit:04x}"));
                }
            }
            c => out.push(c),
        }
    }
    out.push('"');
    out
}
