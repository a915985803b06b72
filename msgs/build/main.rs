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
    let out_dir = PathBuf::from(std::env::var("OUT_DIR")?);
    println!("cargo:rerun-if-changed=msg");
    println!("cargo:rerun-if-changed=build");
    println!("cargo:rerun-if-changed={FIXTURE_DIR}");

    let specs = load_all(&manifest_dir.join("msg"))?;
    check_references(&specs, &specs)?;
    fs::write(
        out_dir.join("generated.rs"),
        generate(&specs, &specs, "msgs/msg")?,
    )?;

    // Test-only fixture package exercising .msg features the real messages do not use
    // (bounded sequences and strings, array and string defaults, keyword field names, ...).
    // It may reference the real packages; only the fixture types are emitted.
    let fixture = load_all(&manifest_dir.join(FIXTURE_DIR))?;
    let mut combined = specs.clone();
    combined.extend(fixture.clone());
    check_references(&fixture, &combined)?;
    fs::write(
        out_dir.join("fixture.rs"),
        generate(&fixture, &combined, &format!("msgs/{FIXTURE_DIR}"))?,
    )?;
    Ok(())
}

/// `.msg` files of the generator's own test fixture, relative to the manifest.
const FIXTURE_DIR: &str = "tests/fixtures/msg";

/// Emits code for `emit` (read from `source`), resolving dependencies of definitions and hashes in `all`.
fn generate(
    emit: &BTreeMap<String, MsgSpec>,
    all: &BTreeMap<String, MsgSpec>,
    source: &str,
) -> Result<String, Box<dyn Error>> {
    let mut metas = BTreeMap::new();
    for key in emit.keys() {
        let definition = definition::full_definition(key, all)?;
        let hash = hash::type_hash(key, all)?;
        metas.insert(key.clone(), emit::TypeMeta { definition, hash });
    }
    Ok(emit::emit_all(emit, &metas, source)?)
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

/// Every nested type a field of `specs` names must be one of `known`.
fn check_references(
    specs: &BTreeMap<String, MsgSpec>,
    known: &BTreeMap<String, MsgSpec>,
) -> Result<(), Box<dyn Error>> {
    for spec in specs.values() {
        for field in &spec.fields {
            if let BaseType::Nested { package, name } = &field.ty.base {
                let key = format!("{package}/{name}");
                if !known.contains_key(&key) {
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
