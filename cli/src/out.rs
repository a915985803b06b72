//! Standard output that never panics. `std`'s `println!` panics when stdout is closed (`ppt
//! bag info BAG | head -1`: "failed printing to stdout: Broken pipe", exit 101). Here, once the
//! reader has gone, further output is dropped and the command goes on to the end, so whatever
//! it is writing (bags, shards, reports) is finished and nothing is lost; other write errors are
//! reported once on stderr. `println!` and `print!` are replaced for the whole binary: they are
//! defined before `mod cmd`, and textual macro scope shadows the prelude's.

use std::io::{ErrorKind, Write};
use std::sync::atomic::{AtomicBool, Ordering};

/// Set once a write to stdout failed: nothing more is written.
static CLOSED: AtomicBool = AtomicBool::new(false);

/// Writes `args` (and a newline with `newline`) to stdout, unless stdout has failed before.
pub fn write(args: std::fmt::Arguments<'_>, newline: bool) {
    if CLOSED.load(Ordering::Relaxed) {
        return;
    }
    let mut out = std::io::stdout().lock();
    let written = out.write_fmt(args).and_then(|()| {
        if newline {
            out.write_all(b"\n")
        } else {
            Ok(())
        }
    });
    if let Err(e) = written {
        CLOSED.store(true, Ordering::Relaxed);
        if e.kind() != ErrorKind::BrokenPipe {
            eprintln!("ppt: standard output failed, the rest of it is dropped: {e}");
        }
    }
}

/// `println!` through [`write`].
macro_rules! println {
    () => {
        $crate::out::write(format_args!(""), true)
    };
    ($($arg:tt)*) => {
        $crate::out::write(format_args!($($arg)*), true)
    };
}

/// `print!` through [`write`].
macro_rules! print {
    ($($arg:tt)*) => {
        $crate::out::write(format_args!($($arg)*), false)
    };
}

/// An error and its causes on one line, as `{:#}` prints them but without a cause whose text
/// the line already holds: many errors quote their source in their own message ("I/O error on
/// X: entity not found") and also expose it as their source, which `{:#}` would print twice.
pub fn error_line(e: &anyhow::Error) -> String {
    let mut line = e.to_string();
    for cause in e.chain().skip(1) {
        let text = cause.to_string();
        if !line.contains(&text) {
            line.push_str(": ");
            line.push_str(&text);
        }
    }
    line
}

#[cfg(test)]
mod tests {
    use super::*;

    #[derive(Debug, thiserror::Error)]
    #[error("I/O error on {path}: {source}")]
    struct Quoting {
        path: String,
        source: std::io::Error,
    }

    #[test]
    fn a_cause_already_quoted_is_printed_once() {
        let io = std::io::Error::new(std::io::ErrorKind::NotFound, "entity not found");
        let e = anyhow::Error::new(Quoting {
            path: "/x".into(),
            source: io,
        })
        .context("opening bag /x");
        assert_eq!(format!("{e:#}").matches("entity not found").count(), 2);
        assert_eq!(
            error_line(&e),
            "opening bag /x: I/O error on /x: entity not found"
        );
        let plain = anyhow::anyhow!("disk full").context("writing /tracks");
        assert_eq!(error_line(&plain), "writing /tracks: disk full");
    }
}
