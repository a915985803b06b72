//! Text from the public-domain 8x8 bitmap font of `font8x8` (ASCII; other characters are
//! drawn as `?`), scaled by whole pixels onto a translucent white box so that it stays legible
//! over lines and boxes.

use tiny_skia::PixmapMut;

use crate::{Rgb, BACKGROUND, INK};

/// Glyph cell side at scale 1 (pixels).
const CELL: u32 = 8;

/// How text is drawn.
pub(crate) struct TextStyle {
    /// Pixels per font pixel.
    pub scale: u32,
    /// Glyph colour.
    pub ink: Rgb,
    /// Opacity of the box behind the text (0: none).
    pub backing: f32,
}

impl TextStyle {
    /// Dark text on a mostly opaque white box.
    pub fn label(scale: u32) -> Self {
        Self {
            scale: scale.max(1),
            ink: INK,
            backing: 0.75,
        }
    }
}

/// Height of a line of text at `scale` (pixels).
pub(crate) fn height(scale: u32) -> u32 {
    CELL * scale.max(1)
}

/// Width of `s` at `scale` (pixels).
pub(crate) fn width(s: &str, scale: u32) -> u32 {
    (s.chars().count() as u32).saturating_mul(CELL * scale.max(1))
}

fn glyph(c: char) -> [u8; 8] {
    let i = if c.is_ascii() {
        c as usize
    } else {
        '?' as usize
    };
    font8x8::legacy::BASIC_LEGACY
        .get(i)
        .copied()
        .unwrap_or(font8x8::legacy::NOTHING_TO_DISPLAY)
}

/// Draws `s` with its top-left corner at (`x`, `y`); whatever falls outside the pixmap is
/// dropped.
pub(crate) fn draw(pixmap: &mut PixmapMut<'_>, x: f32, y: f32, s: &str, style: &TextStyle) {
    if s.is_empty() || !(x.is_finite() && y.is_finite()) {
        return;
    }
    let (w, h) = (pixmap.width() as i64, pixmap.height() as i64);
    let scale = style.scale.max(1) as i64;
    let (x0, y0) = (x.round() as i64, y.round() as i64);
    let text_w = i64::from(width(s, style.scale));
    let text_h = i64::from(height(style.scale));
    if x0 >= w || y0 >= h || x0 + text_w <= 0 || y0 + text_h <= 0 {
        return;
    }
    let data = pixmap.data_mut();
    let mut blend = |px: i64, py: i64, c: Rgb, a: f32| {
        if px < 0 || py < 0 || px >= w || py >= h {
            return;
        }
        let i = ((py * w + px) * 4) as usize;
        if let Some(p) = data.get_mut(i..i + 3) {
            for (v, c) in p.iter_mut().zip(c) {
                *v = (f32::from(*v) * (1.0 - a) + f32::from(c) * a).round() as u8;
            }
        }
    };
    if style.backing > 0.0 {
        let pad = scale;
        for py in y0 - pad..y0 + text_h + pad {
            for px in x0 - pad..x0 + text_w + pad {
                blend(px, py, BACKGROUND, style.backing);
            }
        }
    }
    for (k, c) in s.chars().enumerate() {
        let gx = x0 + k as i64 * CELL as i64 * scale;
        if gx >= w {
            break;
        }
        for (row, bits) in glyph(c).iter().enumerate() {
            for col in 0..8 {
                if bits & (1 << col) == 0 {
                    continue;
                }
                for dy in 0..scale {
                    for dx in 0..scale {
                        blend(
                            gx + col * scale + dx,
                            y0 + row as i64 * scale + dy,
                            style.ink,
                            1.0,
                        );
                    }
                }
            }
        }
    }
}
