//! Build script: generates Rust message types from `msgs/msg/<package>/<Type>.msg`.
//!
//! The `.msg` files are the single source of truth. For each one this emits a struct with
//! serde derives (field order = CDR order), its constants, a `Default` honouring `.msg`
//! default values, and a `RosMessage` impl carrying the rosbag2 schema text, the DDS type name
//! and the RIHS01 type hash.

mod definition;
mod emit;
mod hash;
mod parse;

use std::collections::BTreeMap;
use std::error::Error;
use std::fs;
use std::path::{Path, PathBuf};

use parse::{BaseType, MsgSpec};

fn main() -> Result<(), Box<dyn Error>> {
    let manifest_dir = PathBuf::from(std::env::var("CARGO_MANIFEST_DIR")?);
    let msg_dir = manifest_dir.join("msg");
    println!("cargo:rerun-if-changed=msg");
    println!("cargo:rerun-if-changed=build");

    let specs = load_all(&msg_dir)?;
    check_references(&specs)?;

    let mut metas = BTreeMap::new();
    for key in specs.keys() {
        let definition = definition::full_definition(key, &specs)?;
        let hash = hash::type_hash(key, &specs)?;
        metas.insert(key.clone(), emit::TypeMeta { definition, hash });
    }
    let code = emit::emit_all(&specs, &metas)?;
    let out_dir = PathBuf::from(std::env::var("OUT_DIR")?);
    fs::write(out_dir.join("generated.rs"), code)?;
    Ok(())
}

/// Reads and parses every `msg/<package>/<Type>.msg`, keyed by `pkg/Type`.
fn load_all(msg_dir: &Path) -> Result<BTreeMap<String, MsgSpec>, Box<dyn Error>> {
    let mut specs = BTreeMap::new();
    for package_entry in sorted_entries(msg_dir)? {
        if !package_entry.is_dir() {
            continue;
        }
        let package = file_name(&package_entry)?;
        for file in sorted_entries(&package_entry)? {
            if file.extension().and_then(|e| e.to_str()) != Some("msg") {
                continue;
            }
            let name = file
                .file_stem()
                .and_then(|s| s.to_str())
                .ok_or_else(|| format!("bad file name {}", file.display()))?
                .to_string();
            let text = fs::read_to_string(&file)
                .map_err(|e| format!("reading {}: {e}", file.display()))?;
            let spec = parse::parse_msg(&package, &name, &text)?;
            specs.insert(spec.short_name(), spec);
        }
    }
    if specs.is_empty() {
        return Err(format!("no .msg files under {}", msg_dir.display()).into());
    }
    Ok(specs)
}

fn sorted_entries(dir: &Path) -> Result<Vec<PathBuf>, Box<dyn Error>> {
    let mut entries = fs::read_dir(dir)
        .map_err(|e| format!("listing {}: {e}", dir.display()))?
        .map(|e| e.map(|e| e.path()))
        .collect::<Result<Vec<_>, _>>()?;
    entries.sort();
    Ok(entries)
}

fn file_name(path: &Path) -> Result<String, Box<dyn Error>> {
    Ok(path
        .file_name()
        .and_then(|s| s.to_str())
        .ok_or_else(|| format!("bad path {}", path.display()))?
        .to_string())
}

/// Every nested type a field names must be one of the parsed messages.
fn check_references(specs: &BTreeMap<String, MsgSpec>) -> Result<(), Box<dyn Error>> {
    for spec in specs.values() {
        for field in &spec.fields {
            if let BaseType::Nested { package, name } = &field.ty.base {
                let key = format!("{package}/{name}");
                if !specs.contains_key(&key) {
                    return Err(format!(
                        "msg/{}/{}.msg field {}: unknown type {key}",
                        spec.package, spec.name, field.name
                    )
                    .into());
                }
            }
        }
    }
    Ok(())
}
