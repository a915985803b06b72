//! File sink that publishes how many bytes it has written, so the bag writer can split files
//! by size while the MCAP writer owns the file.

use std::fs::File;
use std::io::{Seek, SeekFrom, Write};
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::Arc;

/// A `File` whose high-water mark (its length) is readable through a shared counter.
pub(crate) struct SizedFile {
    file: File,
    position: u64,
    size: Arc<AtomicU64>,
}

impl SizedFile {
    /// Wraps a freshly created, empty file.
    pub(crate) fn new(file: File) -> Self {
        Self {
            file,
            position: 0,
            size: Arc::new(AtomicU64::new(0)),
        }
    }

    /// Counter that always holds the current file length.
    pub(crate) fn size_counter(&self) -> Arc<AtomicU64> {
        Arc::clone(&self.size)
    }
}

impl Write for SizedFile {
    fn write(&mut self, buf: &[u8]) -> std::io::Result<usize> {
        let n = self.file.write(buf)?;
        self.position += n as u64;
        self.size.fetch_max(self.position, Ordering::Relaxed);
        Ok(n)
    }

    fn flush(&mut self) -> std::io::Result<()> {
        self.file.flush()
    }
}

impl Seek for SizedFile {
    fn seek(&mut self, pos: SeekFrom) -> std::io::Result<u64> {
        self.position = self.file.seek(pos)?;
        Ok(self.position)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn counter_tracks_length_not_position() {
        let dir = tempfile::tempdir().unwrap();
        let mut f = SizedFile::new(File::create(dir.path().join("x")).unwrap());
        let size = f.size_counter();
        f.write_all(&[1; 10]).unwrap();
        f.seek(SeekFrom::Start(2)).unwrap();
        f.write_all(&[2; 3]).unwrap();
        assert_eq!(size.load(Ordering::Relaxed), 10);
        f.seek(SeekFrom::End(0)).unwrap();
        f.write_all(&[3; 5]).unwrap();
        assert_eq!(size.load(Ordering::Relaxed), 15);
    }
}
