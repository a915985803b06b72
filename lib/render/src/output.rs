//! Writers of rendered frames: a PNG per frame, an animated GIF, or an MP4 through `ffmpeg`,
//! chosen by [`OutputKind::from_path`] from the file's extension. Every writer takes frames of
//! the size it was created with, in order, through [`FrameSink`]; [`FrameSink::push_batch`]
//! encodes a batch on rayon's pool (PNG and GIF compression is most of a frame's cost).

use std::fs::File;
use std::io::{BufWriter, Read, Write};
use std::path::{Path, PathBuf};
use std::process::{Child, ChildStdin, Command, Stdio};

use rayon::prelude::*;

use crate::palette::{self, Quantiser, TRANSPARENT};
use crate::{Frame, RenderError};

/// The formats frames can be written as.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum OutputKind {
    /// `FILE.png`: one PNG per frame, `STEM_NNNNNN.png` beside `FILE` (numbered from 0 in the
    /// order written), or `FILE` itself when exactly one frame is written.
    PngSequence,
    /// `FILE.gif`: an animated GIF that loops, in a fixed 255-colour palette.
    Gif,
    /// `FILE.mp4`: H.264 (or MPEG-4 part 2 where ffmpeg has no libx264), through `ffmpeg`
    /// on the PATH.
    Mp4,
}

impl OutputKind {
    /// The format named by `path`'s extension (`.png`, `.gif`, `.mp4`, any case); any other is
    /// an error that lists the three.
    pub fn from_path(path: &Path) -> Result<Self, RenderError> {
        let ext = path
            .extension()
            .and_then(|e| e.to_str())
            .map(str::to_ascii_lowercase);
        match ext.as_deref() {
            Some("png") => Ok(Self::PngSequence),
            Some("gif") => Ok(Self::Gif),
            Some("mp4") => Ok(Self::Mp4),
            _ => Err(RenderError::UnknownFormat(path.to_path_buf())),
        }
    }

    /// Lower-case name (`png`, `gif`, `mp4`).
    pub fn name(self) -> &'static str {
        match self {
            Self::PngSequence => "png",
            Self::Gif => "gif",
            Self::Mp4 => "mp4",
        }
    }
}

/// What a writer wrote.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct OutputSummary {
    /// The format.
    pub kind: OutputKind,
    /// Frames written.
    pub frames: usize,
    /// Files written, in order (one for GIF and MP4).
    pub files: Vec<PathBuf>,
}

/// A destination of frames, all of one size, in order.
pub trait FrameSink: Send {
    /// Adds one frame.
    fn push(&mut self, frame: &Frame) -> Result<(), RenderError>;

    /// Adds frames in order; writers whose encoding is costly encode the batch in parallel.
    fn push_batch(&mut self, frames: &[Frame]) -> Result<(), RenderError> {
        frames.iter().try_for_each(|f| self.push(f))
    }

    /// Completes the output (closes files, waits for ffmpeg) and says what was written.
    fn finish(self: Box<Self>) -> Result<OutputSummary, RenderError>;
}

/// The writer for `path`'s format ([`OutputKind::from_path`]) taking `width` x `height` frames
/// shown at `fps` frames per second (GIF delays are whole hundredths of a second).
pub fn create_sink(
    path: &Path,
    width: u32,
    height: u32,
    fps: f64,
) -> Result<Box<dyn FrameSink>, RenderError> {
    Ok(match OutputKind::from_path(path)? {
        OutputKind::PngSequence => Box::new(PngSequence::create(path, width, height, fps)?),
        OutputKind::Gif => Box::new(GifWriter::create(path, width, height, fps)?),
        OutputKind::Mp4 => Box::new(Mp4Writer::create(path, width, height, fps)?),
    })
}

fn check_fps(fps: f64) -> Result<(), RenderError> {
    if fps.is_finite() && fps > 0.0 {
        Ok(())
    } else {
        Err(RenderError::Fps(fps))
    }
}

fn check_frame(frame: &Frame, width: u32, height: u32) -> Result<(), RenderError> {
    frame.check_size()?;
    if (frame.width, frame.height) != (width, height) {
        return Err(RenderError::FrameSize {
            expected: (width, height),
            got: (frame.width, frame.height),
            bytes: frame.rgba.len(),
        });
    }
    Ok(())
}

fn check_size(width: u32, height: u32) -> Result<(), RenderError> {
    if width == 0 || height == 0 {
        return Err(RenderError::FrameSize {
            expected: (width, height),
            got: (width, height),
            bytes: 0,
        });
    }
    Ok(())
}

fn io_error<'a>(
    what: &'static str,
    path: &'a Path,
) -> impl FnOnce(std::io::Error) -> RenderError + 'a {
    move |source| RenderError::Io {
        what,
        path: path.to_path_buf(),
        source,
    }
}

/// `STEM_NNNNNN.png` beside `path` for frame `index` of a PNG sequence.
pub fn png_frame_path(path: &Path, index: usize) -> PathBuf {
    let stem = path
        .file_stem()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_default();
    path.with_file_name(format!("{stem}_{index:06}.png"))
}

/// One PNG per frame ([`OutputKind::PngSequence`]).
pub struct PngSequence {
    path: PathBuf,
    width: u32,
    height: u32,
    /// The first frame, held back until it is known whether it is the only one.
    first: Option<Vec<u8>>,
    frames: usize,
    files: Vec<PathBuf>,
}

impl PngSequence {
    /// A sequence named after `path` (nothing is written before the first frames).
    pub fn create(path: &Path, width: u32, height: u32, fps: f64) -> Result<Self, RenderError> {
        check_fps(fps)?;
        check_size(width, height)?;
        Ok(Self {
            path: path.to_path_buf(),
            width,
            height,
            first: None,
            frames: 0,
            files: Vec::new(),
        })
    }

    fn write(&mut self, path: PathBuf, png: &[u8]) -> Result<(), RenderError> {
        std::fs::write(&path, png).map_err(io_error("writing", &path))?;
        self.files.push(path);
        Ok(())
    }

    fn add_encoded(&mut self, png: Vec<u8>) -> Result<(), RenderError> {
        self.frames += 1;
        if self.frames == 1 {
            self.first = Some(png);
            return Ok(());
        }
        if let Some(first) = self.first.take() {
            self.write(png_frame_path(&self.path, 0), &first)?;
        }
        let name = png_frame_path(&self.path, self.frames - 1);
        self.write(name, &png)
    }
}

impl FrameSink for PngSequence {
    fn push(&mut self, frame: &Frame) -> Result<(), RenderError> {
        check_frame(frame, self.width, self.height)?;
        let png = frame.to_png()?;
        self.add_encoded(png)
    }

    fn push_batch(&mut self, frames: &[Frame]) -> Result<(), RenderError> {
        for f in frames {
            check_frame(f, self.width, self.height)?;
        }
        let encoded: Vec<Vec<u8>> = frames
            .par_iter()
            .map(Frame::to_png)
            .collect::<Result<_, _>>()?;
        encoded.into_iter().try_for_each(|p| self.add_encoded(p))
    }

    fn finish(mut self: Box<Self>) -> Result<OutputSummary, RenderError> {
        if let Some(first) = self.first.take() {
            let path = self.path.clone();
            self.write(path, &first)?;
        }
        Ok(OutputSummary {
            kind: OutputKind::PngSequence,
            frames: self.frames,
            files: self.files,
        })
    }
}

/// An animated GIF ([`OutputKind::Gif`]) in the fixed palette of 216 cube colours and 39
/// greys; after the first frame, each frame holds only the rectangle that changed, with
/// unchanged pixels transparent.
pub struct GifWriter {
    path: PathBuf,
    width: u32,
    height: u32,
    delay_cs: u16,
    encoder: gif::Encoder<BufWriter<File>>,
    quantiser: Quantiser,
    previous: Option<Vec<u8>>,
    frames: usize,
}

impl GifWriter {
    /// Creates `path` and writes the GIF header (screen size, palette, infinite loop).
    pub fn create(path: &Path, width: u32, height: u32, fps: f64) -> Result<Self, RenderError> {
        check_fps(fps)?;
        check_size(width, height)?;
        let max = u32::from(u16::MAX);
        if width > max || height > max {
            return Err(RenderError::TooLarge {
                format: "GIF",
                max,
                width,
                height,
            });
        }
        let file = File::create(path).map_err(io_error("creating", path))?;
        let mut encoder = gif::Encoder::new(
            BufWriter::new(file),
            width as u16,
            height as u16,
            &palette::palette(),
        )
        .map_err(RenderError::Gif)?;
        encoder
            .set_repeat(gif::Repeat::Infinite)
            .map_err(RenderError::Gif)?;
        Ok(Self {
            path: path.to_path_buf(),
            width,
            height,
            delay_cs: (100.0 / fps).round().clamp(2.0, 65_535.0) as u16,
            encoder,
            quantiser: Quantiser::new(),
            previous: None,
            frames: 0,
        })
    }

    fn write(&mut self, frame: &gif::Frame<'_>) -> Result<(), RenderError> {
        self.encoder
            .write_lzw_pre_encoded_frame(frame)
            .map_err(|e| match e {
                gif::EncodingError::Io(source) => RenderError::Io {
                    what: "writing",
                    path: self.path.clone(),
                    source,
                },
                e => RenderError::Gif(e),
            })?;
        self.frames += 1;
        Ok(())
    }
}

/// The GIF frame of `current` (palette indices, `width` wide) after `previous`: the whole
/// frame when there is none, else the bounding rectangle of the changed pixels with the
/// unchanged ones transparent; LZW-compressed.
fn delta_frame(
    previous: Option<&[u8]>,
    current: &[u8],
    width: usize,
    delay_cs: u16,
) -> gif::Frame<'static> {
    let height = current.len() / width.max(1);
    let mut frame = match previous {
        None => {
            gif::Frame::from_indexed_pixels(width as u16, height as u16, current.to_vec(), None)
        }
        Some(prev) => {
            let changed_rows: Vec<usize> = (0..height)
                .filter(|&y| {
                    current[y * width..(y + 1) * width] != prev[y * width..(y + 1) * width]
                })
                .collect();
            match (changed_rows.first(), changed_rows.last()) {
                (Some(&top), Some(&bottom)) => {
                    let (mut left, mut right) = (width, 0);
                    for &y in &changed_rows {
                        let (c, p) = (
                            &current[y * width..(y + 1) * width],
                            &prev[y * width..(y + 1) * width],
                        );
                        if let Some(l) = c.iter().zip(p).position(|(a, b)| a != b) {
                            left = left.min(l);
                        }
                        if let Some(r) = c.iter().zip(p).rposition(|(a, b)| a != b) {
                            right = right.max(r);
                        }
                    }
                    let (w, h) = (right + 1 - left, bottom + 1 - top);
                    let mut buf = Vec::with_capacity(w * h);
                    for y in top..=bottom {
                        let span = y * width + left..=y * width + right;
                        let (c, p) = (&current[span.clone()], &prev[span]);
                        buf.extend(
                            c.iter()
                                .zip(p)
                                .map(|(&v, &q)| if v == q { TRANSPARENT } else { v }),
                        );
                    }
                    let mut f =
                        gif::Frame::from_indexed_pixels(w as u16, h as u16, buf, Some(TRANSPARENT));
                    f.left = left as u16;
                    f.top = top as u16;
                    f
                }
                // Nothing changed: one transparent pixel that holds the delay.
                _ => gif::Frame::from_indexed_pixels(1, 1, vec![TRANSPARENT], Some(TRANSPARENT)),
            }
        }
    };
    frame.delay = delay_cs;
    frame.dispose = gif::DisposalMethod::Keep;
    frame.make_lzw_pre_encoded();
    frame
}

impl FrameSink for GifWriter {
    fn push(&mut self, frame: &Frame) -> Result<(), RenderError> {
        self.push_batch(std::slice::from_ref(frame))
    }

    fn push_batch(&mut self, frames: &[Frame]) -> Result<(), RenderError> {
        for f in frames {
            check_frame(f, self.width, self.height)?;
        }
        let q = &self.quantiser;
        let indexed: Vec<Vec<u8>> = frames.par_iter().map(|f| q.indices(&f.rgba)).collect();
        let width = self.width as usize;
        let delay = self.delay_cs;
        let previous = self.previous.take();
        let encoded: Vec<gif::Frame<'static>> = (0..indexed.len())
            .into_par_iter()
            .map(|i| {
                let prev = if i == 0 {
                    previous.as_deref()
                } else {
                    Some(indexed[i - 1].as_slice())
                };
                delta_frame(prev, &indexed[i], width, delay)
            })
            .collect();
        for f in &encoded {
            self.write(f)?;
        }
        self.previous = indexed.into_iter().last().or(previous);
        Ok(())
    }

    fn finish(self: Box<Self>) -> Result<OutputSummary, RenderError> {
        let this = *self;
        let path = this.path;
        let mut w = this.encoder.into_inner().map_err(RenderError::Gif)?;
        w.flush().map_err(io_error("writing", &path))?;
        Ok(OutputSummary {
            kind: OutputKind::Gif,
            frames: this.frames,
            files: vec![path],
        })
    }
}

/// An MP4 video ([`OutputKind::Mp4`]) encoded by `ffmpeg`, which reads raw RGBA frames on its
/// standard input.
pub struct Mp4Writer {
    path: PathBuf,
    width: u32,
    height: u32,
    child: Option<Child>,
    stdin: Option<ChildStdin>,
    stderr: Option<std::thread::JoinHandle<String>>,
    frames: usize,
}

/// Whether this `ffmpeg` has the libx264 encoder; an error when ffmpeg cannot be started.
fn has_libx264(path: &Path) -> Result<bool, RenderError> {
    let out = Command::new("ffmpeg")
        .args(["-hide_banner", "-encoders"])
        .stdin(Stdio::null())
        .stderr(Stdio::null())
        .output()
        .map_err(|source| RenderError::FfmpegMissing {
            path: path.to_path_buf(),
            source,
        })?;
    Ok(String::from_utf8_lossy(&out.stdout)
        .lines()
        .any(|l| l.split_whitespace().nth(1) == Some("libx264")))
}

impl Mp4Writer {
    /// Starts `ffmpeg` writing `path` (H.264 in yuv420p where it has libx264, MPEG-4 part 2
    /// otherwise; odd sizes padded to even); an error naming ffmpeg when it is not on the PATH.
    pub fn create(path: &Path, width: u32, height: u32, fps: f64) -> Result<Self, RenderError> {
        check_fps(fps)?;
        check_size(width, height)?;
        let codec: &[&str] = if has_libx264(path)? {
            &["-c:v", "libx264", "-preset", "veryfast", "-crf", "20"]
        } else {
            &["-c:v", "mpeg4", "-q:v", "3"]
        };
        let mut target = std::ffi::OsString::from("file:");
        target.push(path.as_os_str());
        let mut child = Command::new("ffmpeg")
            .args(["-hide_banner", "-loglevel", "error", "-y"])
            .args(["-f", "rawvideo", "-pix_fmt", "rgba"])
            .args(["-s", &format!("{width}x{height}"), "-r", &format!("{fps}")])
            .args(["-i", "-", "-vf", "pad=ceil(iw/2)*2:ceil(ih/2)*2"])
            .args(["-pix_fmt", "yuv420p"])
            .args(codec)
            .args(["-movflags", "+faststart", "-f", "mp4"])
            .arg(target)
            .stdin(Stdio::piped())
            .stdout(Stdio::null())
            .stderr(Stdio::piped())
            .spawn()
            .map_err(|source| RenderError::FfmpegMissing {
                path: path.to_path_buf(),
                source,
            })?;
        let stdin = child.stdin.take();
        let stderr = child.stderr.take().map(|mut e| {
            std::thread::spawn(move || {
                let mut s = String::new();
                let _ = e.read_to_string(&mut s);
                s
            })
        });
        Ok(Self {
            path: path.to_path_buf(),
            width,
            height,
            child: Some(child),
            stdin,
            stderr,
            frames: 0,
        })
    }

    /// Closes ffmpeg's input and waits for it; its exit status and the end of what it printed
    /// on failure.
    fn wait(&mut self) -> Result<(), String> {
        drop(self.stdin.take());
        let status = match self.child.take() {
            Some(mut c) => c.wait().map_err(|e| format!("waiting for ffmpeg: {e}"))?,
            None => return Ok(()),
        };
        let printed = self
            .stderr
            .take()
            .and_then(|h| h.join().ok())
            .unwrap_or_default();
        if status.success() {
            return Ok(());
        }
        let tail: Vec<&str> = printed.lines().rev().take(8).collect();
        let tail: Vec<&str> = tail.into_iter().rev().collect();
        Err(format!("{status}: {}", tail.join(" / ")))
    }
}

impl FrameSink for Mp4Writer {
    fn push(&mut self, frame: &Frame) -> Result<(), RenderError> {
        check_frame(frame, self.width, self.height)?;
        let Some(stdin) = self.stdin.as_mut() else {
            return Err(RenderError::Ffmpeg {
                path: self.path.clone(),
                message: "ffmpeg is no longer running".into(),
            });
        };
        if let Err(e) = stdin.write_all(&frame.rgba) {
            let message = match self.wait() {
                Err(m) => m,
                Ok(()) => format!("it stopped reading frames ({e})"),
            };
            return Err(RenderError::Ffmpeg {
                path: self.path.clone(),
                message,
            });
        }
        self.frames += 1;
        Ok(())
    }

    fn finish(mut self: Box<Self>) -> Result<OutputSummary, RenderError> {
        self.wait().map_err(|message| RenderError::Ffmpeg {
            path: self.path.clone(),
            message,
        })?;
        Ok(OutputSummary {
            kind: OutputKind::Mp4,
            frames: self.frames,
            files: vec![self.path.clone()],
        })
    }
}

impl Drop for Mp4Writer {
    /// A writer dropped unfinished (an error elsewhere) stops ffmpeg rather than leaving it
    /// waiting for frames.
    fn drop(&mut self) {
        drop(self.stdin.take());
        if let Some(mut c) = self.child.take() {
            let _ = c.kill();
            let _ = c.wait();
        }
    }
}
