//! Bird's-eye frames of driving scenes, drawn by the project itself: the ego, boxes (tracks
//! filled, detections outlined, ground truth dashed) with heading ticks, velocity arrows and
//! labels, forecast paths whose opacity follows their probability, a grid, a scale bar and a
//! title, on a light background. No ROS types: callers (`ppt render`, the study report) turn
//! their messages or results into a [`Scene`] in map coordinates (metres, x east = right, y
//! north = up) and pick a [`View`].
//!
//! [`render`] draws one [`Frame`] (RGBA, opaque); the writers of [`output`] turn frames into a
//! PNG per frame, an animated GIF, or an MP4 through `ffmpeg`, chosen from the file extension.
//! Objects with a NaN or infinite number (or a non-positive size) are never drawn: they are
//! skipped and counted in [`Frame::skipped`].

#![deny(missing_docs)]

mod draw;
pub mod output;
mod palette;
mod text;

use std::path::PathBuf;

pub use draw::render;
pub use output::{create_sink, FrameSink, OutputKind, OutputSummary};

/// An sRGB colour.
pub type Rgb = [u8; 3];

/// Background of every frame.
pub const BACKGROUND: Rgb = [255, 255, 255];
/// Grid lines.
pub const GRID: Rgb = [226, 226, 226];
/// The ego vehicle's fill.
pub const EGO_COLOUR: Rgb = [40, 40, 40];
/// Text, the scale bar and the ego's outline.
pub const INK: Rgb = [20, 20, 20];

/// Everything drawn in one frame, in map coordinates (metres; x east = right, y north = up).
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Scene {
    /// Drawn top-left (e.g. the bag name and the stamp): the first line large where it fits in
    /// 60% of the frame's width, further lines (after `\n`) at the labels' size.
    pub title: String,
    /// The ego vehicle, drawn dark grey with a white heading chevron.
    pub ego: Option<Ego>,
    /// Boxes: tracks, detections, ground truth.
    pub boxes: Vec<SceneBox>,
    /// Polylines: forecast modes, past trajectories.
    pub paths: Vec<ScenePath>,
}

/// The ego vehicle: its pose in the map and its footprint.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Ego {
    /// Centre, east (m).
    pub x: f64,
    /// Centre, north (m).
    pub y: f64,
    /// Heading, radians counter-clockwise from east.
    pub yaw: f64,
    /// Length along the heading (m).
    pub length: f64,
    /// Width across the heading (m).
    pub width: f64,
}

/// One oriented box on the ground plane.
#[derive(Debug, Clone, PartialEq)]
pub struct SceneBox {
    /// Centre, east (m).
    pub x: f64,
    /// Centre, north (m).
    pub y: f64,
    /// Heading, radians counter-clockwise from east.
    pub yaw: f64,
    /// Length along the heading (m).
    pub length: f64,
    /// Width across the heading (m).
    pub width: f64,
    /// Fill or line colour (e.g. `ObjectClass::colour()` of ppt-geometry for tracks).
    pub colour: Rgb,
    /// How the box is drawn.
    pub style: BoxStyle,
    /// Text drawn beside the box (e.g. a track's id and score).
    pub label: Option<String>,
    /// Velocity in the map (m/s, east and north), drawn as an arrow from the centre to where
    /// the box would be one second later.
    pub velocity: Option<(f64, f64)>,
}

/// How a [`SceneBox`] is drawn. Filled boxes are drawn first, then dashed, then outlined ones,
/// so that detections and ground truth stay visible over the tracks they overlap.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum BoxStyle {
    /// Opaque fill with a darker edge (tracks).
    Filled,
    /// Solid outline (detections).
    Outline,
    /// Dashed outline (ground truth).
    Dashed,
}

/// A polyline, e.g. one forecast mode.
#[derive(Debug, Clone, PartialEq)]
pub struct ScenePath {
    /// Points in the map (m), in order; a path needs two to be drawn.
    pub points: Vec<(f64, f64)>,
    /// Line colour.
    pub colour: Rgb,
    /// Opacity in [0, 1] (e.g. the mode's probability; values outside are clamped).
    pub alpha: f32,
    /// Line width in pixels.
    pub width_px: f32,
    /// Text drawn at the path's last point (e.g. the probability of the most likely mode).
    pub label: Option<String>,
}

/// One line of a legend ([`Frame::draw_legend`]).
#[derive(Debug, Clone, PartialEq)]
pub struct LegendEntry {
    /// The text.
    pub label: String,
    /// The mark's colour.
    pub colour: Rgb,
    /// The mark.
    pub mark: LegendMark,
}

/// The mark drawn before a legend entry's label.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum LegendMark {
    /// A small box drawn in this style.
    Box(BoxStyle),
    /// A short line, as forecast paths are drawn.
    Line,
}

/// What part of the map a frame shows: a square of side `extent_m` metres around `centre`,
/// drawn as `size_px` x `size_px` pixels.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct View {
    /// Map point at the frame's centre (m).
    pub centre: (f64, f64),
    /// Side of the square shown (m).
    pub extent_m: f64,
    /// Side of the frame (pixels).
    pub size_px: u32,
}

impl View {
    /// Frame side used by [`View::fit`] and [`View::around`] when not set otherwise (pixels).
    pub const DEFAULT_SIZE_PX: u32 = 800;
    /// Largest frame side [`render`] draws; larger views are drawn at this size (pixels).
    pub const MAX_SIZE_PX: u32 = 8192;
    /// Smallest extent a fitted view gets, so that a lone object is not blown up (m).
    pub const MIN_FIT_EXTENT_M: f64 = 10.0;
    /// Extent used where a view's is not a positive finite number (m).
    pub const FALLBACK_EXTENT_M: f64 = 100.0;

    /// A view of `extent_m` metres around `centre`, `size_px` pixels wide and high.
    pub fn new(centre: (f64, f64), extent_m: f64, size_px: u32) -> Self {
        Self {
            centre,
            extent_m,
            size_px,
        }
    }

    /// The view [`render`] actually draws: the size clamped to `1..=MAX_SIZE_PX`, a non-finite
    /// centre replaced by the origin and a non-finite or non-positive extent by
    /// [`View::FALLBACK_EXTENT_M`].
    pub fn sanitised(self) -> View {
        let finite = self.centre.0.is_finite() && self.centre.1.is_finite();
        let extent_ok = self.extent_m.is_finite() && self.extent_m > 0.0;
        View {
            centre: if finite { self.centre } else { (0.0, 0.0) },
            extent_m: if extent_ok {
                self.extent_m
            } else {
                Self::FALLBACK_EXTENT_M
            },
            size_px: self.size_px.clamp(1, Self::MAX_SIZE_PX),
        }
    }

    /// Pixels per metre.
    pub fn pixels_per_metre(self) -> f64 {
        f64::from(self.size_px) / self.extent_m
    }

    /// The pixel position of map point (`x`, `y`): x to the right, y down, (0, 0) the frame's
    /// top-left corner; pixel (i, j) covers [i, i+1) x [j, j+1), so the view's centre is the
    /// corner shared by the four middle pixels. Points outside the view map outside
    /// `0..size_px`.
    pub fn to_pixel(self, x: f64, y: f64) -> (f32, f32) {
        let (px, py) = self.to_pixel_f64(x, y);
        (px as f32, py as f32)
    }

    pub(crate) fn to_pixel_f64(self, x: f64, y: f64) -> (f64, f64) {
        let s = self.pixels_per_metre();
        let half = f64::from(self.size_px) / 2.0;
        (
            half + (x - self.centre.0) * s,
            half - (y - self.centre.1) * s,
        )
    }

    /// The view that frames every finite object of `scene` (the ego, each box's corners, each
    /// path's points) with `margin_m` metres to spare on each side, at least
    /// [`View::MIN_FIT_EXTENT_M`] wide, [`View::DEFAULT_SIZE_PX`] pixels (set `size_px` after to
    /// change it). A scene with nothing finite gives a view of the fallback extent around the
    /// origin.
    pub fn fit(scene: &Scene, margin_m: f64) -> View {
        let mut points: Vec<(f64, f64)> = Vec::new();
        if let Some(e) = &scene.ego {
            if let Some(c) = corners(e.x, e.y, e.yaw, e.length, e.width) {
                points.extend(c);
            }
        }
        for b in &scene.boxes {
            if let Some(c) = corners(b.x, b.y, b.yaw, b.length, b.width) {
                points.extend(c);
            }
        }
        for p in &scene.paths {
            if p.points
                .iter()
                .all(|&(x, y)| x.is_finite() && y.is_finite())
            {
                points.extend(p.points.iter().copied());
            }
        }
        Self::around(points, margin_m, Self::DEFAULT_SIZE_PX).unwrap_or(View {
            centre: (0.0, 0.0),
            extent_m: Self::FALLBACK_EXTENT_M,
            size_px: Self::DEFAULT_SIZE_PX,
        })
    }

    /// The square view that holds every finite point of `points` with `margin_m` metres to
    /// spare (a non-finite or negative margin counts as 0), at least
    /// [`View::MIN_FIT_EXTENT_M`] wide; `None` when no point is finite.
    pub fn around(
        points: impl IntoIterator<Item = (f64, f64)>,
        margin_m: f64,
        size_px: u32,
    ) -> Option<View> {
        let mut lo = (f64::INFINITY, f64::INFINITY);
        let mut hi = (f64::NEG_INFINITY, f64::NEG_INFINITY);
        for (x, y) in points {
            if x.is_finite() && y.is_finite() {
                lo = (lo.0.min(x), lo.1.min(y));
                hi = (hi.0.max(x), hi.1.max(y));
            }
        }
        if !lo.0.is_finite() {
            return None;
        }
        let margin = if margin_m.is_finite() {
            margin_m.max(0.0)
        } else {
            0.0
        };
        let extent = ((hi.0 - lo.0).max(hi.1 - lo.1) + 2.0 * margin).max(Self::MIN_FIT_EXTENT_M);
        Some(View {
            centre: ((lo.0 + hi.0) / 2.0, (lo.1 + hi.1) / 2.0),
            extent_m: if extent.is_finite() {
                extent
            } else {
                Self::FALLBACK_EXTENT_M
            },
            size_px,
        })
    }
}

/// The four corners of an oriented box (front-left, front-right, rear-right, rear-left), or
/// `None` when a number is not finite or a size is not positive.
pub(crate) fn corners(
    x: f64,
    y: f64,
    yaw: f64,
    length: f64,
    width: f64,
) -> Option<[(f64, f64); 4]> {
    let ok =
        [x, y, yaw, length, width].iter().all(|v| v.is_finite()) && length > 0.0 && width > 0.0;
    if !ok {
        return None;
    }
    let (s, c) = yaw.sin_cos();
    let (hl, hw) = (length / 2.0, width / 2.0);
    let at = |a: f64, b: f64| (x + c * a - s * b, y + s * a + c * b);
    Some([at(hl, hw), at(hl, -hw), at(-hl, -hw), at(-hl, hw)])
}

/// One drawn frame: `width` x `height` RGBA pixels, row-major from the top-left, every pixel
/// opaque.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Frame {
    /// Width (pixels).
    pub width: u32,
    /// Height (pixels).
    pub height: u32,
    /// `width * height * 4` bytes: R, G, B, A per pixel.
    pub rgba: Vec<u8>,
    /// Objects of the scene (ego, boxes, paths) that were not drawn because a number was NaN or
    /// infinite, or a size not positive.
    pub skipped: usize,
}

impl Frame {
    /// The RGBA value of pixel (`x`, `y`); `[0, 0, 0, 0]` outside the frame.
    pub fn pixel(&self, x: u32, y: u32) -> [u8; 4] {
        if x >= self.width || y >= self.height {
            return [0; 4];
        }
        let i = (y as usize * self.width as usize + x as usize) * 4;
        match self.rgba.get(i..i + 4) {
            Some(p) => [p[0], p[1], p[2], p[3]],
            None => [0; 4],
        }
    }

    /// Draws a legend in the top-right corner: for each entry a mark of its colour (a box of
    /// its style, or a line) and its label.
    pub fn draw_legend(&mut self, entries: &[LegendEntry]) {
        draw::legend(self, entries);
    }

    /// The RGB bytes, alpha dropped (every pixel is opaque).
    pub fn to_rgb(&self) -> Vec<u8> {
        self.rgba
            .chunks_exact(4)
            .flat_map(|p| [p[0], p[1], p[2]])
            .collect()
    }

    /// The frame as a PNG file (8-bit RGB, fast compression).
    pub fn to_png(&self) -> Result<Vec<u8>, RenderError> {
        self.check_size()?;
        let mut out = Vec::new();
        let mut enc = png::Encoder::new(&mut out, self.width, self.height);
        enc.set_color(png::ColorType::Rgb);
        enc.set_depth(png::BitDepth::Eight);
        enc.set_compression(png::Compression::Fast);
        let mut writer = enc.write_header().map_err(RenderError::Png)?;
        writer
            .write_image_data(&self.to_rgb())
            .map_err(RenderError::Png)?;
        writer.finish().map_err(RenderError::Png)?;
        Ok(out)
    }

    /// An error unless `rgba` holds exactly `width * height` pixels and the frame is not empty.
    pub(crate) fn check_size(&self) -> Result<(), RenderError> {
        let want = self.width as usize * self.height as usize * 4;
        if self.width == 0 || self.height == 0 || self.rgba.len() != want {
            return Err(RenderError::FrameSize {
                expected: (self.width, self.height),
                got: (self.width, self.height),
                bytes: self.rgba.len(),
            });
        }
        Ok(())
    }
}

/// Why a frame could not be encoded or written.
#[derive(Debug, thiserror::Error)]
pub enum RenderError {
    /// Reading or writing a file failed.
    #[error("{what} {}: {source}", path.display())]
    Io {
        /// What was being done (`creating`, `writing`...).
        what: &'static str,
        /// The file.
        path: PathBuf,
        /// The error.
        source: std::io::Error,
    },
    /// PNG encoding failed.
    #[error("encoding PNG: {0}")]
    Png(#[source] png::EncodingError),
    /// GIF encoding failed.
    #[error("encoding GIF: {0}")]
    Gif(#[source] gif::EncodingError),
    /// A frame's size is not the output's, or its pixel buffer not its size.
    #[error("frame of {}x{} pixels ({bytes} bytes) where {}x{} RGBA pixels were expected", got.0, got.1, expected.0, expected.1)]
    FrameSize {
        /// The output's size.
        expected: (u32, u32),
        /// The frame's stated size.
        got: (u32, u32),
        /// The frame's buffer length.
        bytes: usize,
    },
    /// The output is too large for the format (GIF frames are at most 65535 pixels a side).
    #[error("{format} frames are at most {max} pixels a side, not {width}x{height}")]
    TooLarge {
        /// The format.
        format: &'static str,
        /// The largest side.
        max: u32,
        /// Requested width.
        width: u32,
        /// Requested height.
        height: u32,
    },
    /// Frames per second not a positive finite number.
    #[error("frames per second must be a positive finite number, not {0}")]
    Fps(f64),
    /// The output file's extension names no format this crate writes.
    #[error("cannot tell the output format of {}: the file name must end in .png (one PNG per frame), .gif (animated GIF) or .mp4 (video through ffmpeg)", .0.display())]
    UnknownFormat(PathBuf),
    /// `ffmpeg` could not be started.
    #[error("writing {} needs ffmpeg on the PATH, and it could not be started ({source}); install it (e.g. apt-get install ffmpeg) or write .gif or .png instead", path.display())]
    FfmpegMissing {
        /// The video that was to be written.
        path: PathBuf,
        /// Why starting it failed.
        source: std::io::Error,
    },
    /// `ffmpeg` failed.
    #[error("ffmpeg failed writing {}: {message}", path.display())]
    Ffmpeg {
        /// The video being written.
        path: PathBuf,
        /// Its exit status and the end of what it printed.
        message: String,
    },
}

#[cfg(test)]
mod render_tests;
