//! Test-only helpers shared by every crate's integration tests, so that finding the interop
//! Python (and deciding whether a missing one skips or fails) has one definition; and a PNG
//! reader for the tests that look at pictures (a browser's screenshot of the study report).

#![deny(missing_docs)]

use std::path::PathBuf;
use std::process::Command;

/// The workspace root (this crate lives in `<root>/testkit`).
pub fn workspace_root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .map(PathBuf::from)
        .unwrap_or_default()
}

/// Whether a missing prerequisite must fail the test: under CI (`CI` set) nothing may skip.
pub fn required() -> bool {
    std::env::var_os("CI").is_some()
}

/// A Python script of the interop tests (`testkit/python/NAME`), shared by every crate's tests.
pub fn interop_script(name: &str) -> PathBuf {
    workspace_root().join("testkit/python").join(name)
}

/// Skips (prints why and returns `None`) or, under CI, fails.
fn skip<T>(why: String) -> Option<T> {
    assert!(!required(), "{why} (CI is set, so this is a failure)");
    eprintln!("SKIP: {why}");
    None
}

/// The Python interpreter of the interop tests, `$PPT_PYTHON` or `<root>/.venv/bin/python`
/// (`scripts/test` creates it from `testkit/python/requirements*.txt`), provided it can import
/// every module of `modules`. Otherwise the test is skipped with a message, or fails under CI.
pub fn interop_python(modules: &[&str]) -> Option<PathBuf> {
    let candidate = std::env::var_os("PPT_PYTHON")
        .map(PathBuf::from)
        .unwrap_or_else(|| workspace_root().join(".venv/bin/python"));
    if !candidate.exists() {
        return skip(format!(
            "no interop Python at {} (set PPT_PYTHON or run scripts/test, which creates .venv)",
            candidate.display()
        ));
    }
    if !modules.is_empty() {
        let imports = format!("import {}", modules.join(", "));
        let ok = Command::new(&candidate)
            .args(["-c", &imports])
            .status()
            .is_ok_and(|s| s.success());
        if !ok {
            return skip(format!(
                "{} cannot `{imports}` (see testkit/python/requirements*.txt)",
                candidate.display()
            ));
        }
    }
    Some(candidate)
}

/// A decoded image: `width` x `height` pixels, four bytes (R, G, B, A) each, row-major from the
/// top-left.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Rgba {
    /// Width, pixels.
    pub width: u32,
    /// Height, pixels.
    pub height: u32,
    /// `width * height * 4` bytes.
    pub pixels: Vec<u8>,
}

impl Rgba {
    /// The pixels as `[r, g, b, a]`.
    pub fn iter(&self) -> impl Iterator<Item = [u8; 4]> + '_ {
        self.pixels
            .chunks_exact(4)
            .map(|p| [p[0], p[1], p[2], p[3]])
    }
}

/// Decodes an 8-bit (or expanded to 8-bit) PNG file of any colour type into RGBA, e.g. a
/// browser's screenshot.
pub fn read_png(path: &std::path::Path) -> Result<Rgba, String> {
    let file = std::fs::File::open(path).map_err(|e| format!("{}: {e}", path.display()))?;
    let mut decoder = png::Decoder::new(std::io::BufReader::new(file));
    decoder.set_transformations(png::Transformations::normalize_to_color8());
    let mut reader = decoder
        .read_info()
        .map_err(|e| format!("{}: {e}", path.display()))?;
    let mut buf = vec![0; reader.output_buffer_size()];
    let info = reader
        .next_frame(&mut buf)
        .map_err(|e| format!("{}: {e}", path.display()))?;
    let data = buf.get(..info.buffer_size()).unwrap_or_default();
    let pixels: Vec<u8> = match info.color_type {
        png::ColorType::Rgba => data.to_vec(),
        png::ColorType::Rgb => data
            .chunks_exact(3)
            .flat_map(|p| [p[0], p[1], p[2], 255])
            .collect(),
        png::ColorType::GrayscaleAlpha => data
            .chunks_exact(2)
            .flat_map(|p| [p[0], p[0], p[0], p[1]])
            .collect(),
        png::ColorType::Grayscale => data.iter().flat_map(|&g| [g, g, g, 255]).collect(),
        other => return Err(format!("{}: colour type {other:?}", path.display())),
    };
    Ok(Rgba {
        width: info.width,
        height: info.height,
        pixels,
    })
}
