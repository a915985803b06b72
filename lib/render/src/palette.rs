//! The GIF writer's one fixed palette and nearest-colour lookup by arithmetic (no per-frame
//! quantiser: NeuQuant takes longer than drawing the frame).
//!
//! Indices 0..216 are a 6x6x6 colour cube (levels 0, 51, ..., 255), 216..255 39 greys from black
//! to white, and 255 is transparent (pixels unchanged since the previous frame).

/// Palette entries that hold colours.
const CUBE: usize = 216;
const GREYS: usize = 39;
/// The transparent index.
pub(crate) const TRANSPARENT: u8 = 255;

/// The palette as GIF wants it: 256 RGB triples.
pub(crate) fn palette() -> Vec<u8> {
    let mut p = Vec::with_capacity(256 * 3);
    for r in 0..6u8 {
        for g in 0..6u8 {
            for b in 0..6u8 {
                p.extend([r * 51, g * 51, b * 51]);
            }
        }
    }
    for k in 0..GREYS {
        let v = grey_level(k);
        p.extend([v, v, v]);
    }
    p.extend([255, 0, 255]);
    debug_assert_eq!(p.len(), 256 * 3);
    p
}

fn grey_level(k: usize) -> u8 {
    ((k * 255 + (GREYS - 1) / 2) / (GREYS - 1)) as u8
}

/// Nearest-colour lookup tables.
pub(crate) struct Quantiser {
    /// Channel value -> nearest cube level (0..6).
    level: [u8; 256],
    /// Grey value -> nearest grey index (0..GREYS).
    grey: [u8; 256],
}

impl Quantiser {
    pub(crate) fn new() -> Self {
        let mut level = [0u8; 256];
        let mut grey = [0u8; 256];
        for v in 0..256usize {
            level[v] = ((v + 25) / 51) as u8;
            grey[v] = ((v * (GREYS - 1) + 127) / 255) as u8;
        }
        Self { level, grey }
    }

    /// The palette index nearest to an RGB colour (squared distance, cube or grey ramp).
    pub(crate) fn index(&self, r: u8, g: u8, b: u8) -> u8 {
        let gi = self.grey
            [((u32::from(r) * 299 + u32::from(g) * 587 + u32::from(b) * 114) / 1000) as usize]
            as usize;
        let gv = i32::from(grey_level(gi));
        let d = |a: u8, v: i32| (i32::from(a) - v).pow(2);
        let grey_err = d(r, gv) + d(g, gv) + d(b, gv);
        let (lr, lg, lb) = (
            self.level[r as usize],
            self.level[g as usize],
            self.level[b as usize],
        );
        let cube_err =
            d(r, i32::from(lr) * 51) + d(g, i32::from(lg) * 51) + d(b, i32::from(lb) * 51);
        if grey_err < cube_err {
            (CUBE + gi) as u8
        } else {
            lr * 36 + lg * 6 + lb
        }
    }

    /// Palette indices of an RGBA buffer.
    pub(crate) fn indices(&self, rgba: &[u8]) -> Vec<u8> {
        let mut last = (u32::MAX, 0u8);
        let mut out = Vec::with_capacity(rgba.len() / 4);
        out.extend(rgba.chunks_exact(4).map(|p| {
            let key = u32::from_le_bytes([p[0], p[1], p[2], 0]);
            if key != last.0 {
                last = (key, self.index(p[0], p[1], p[2]));
            }
            last.1
        }));
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn exact_colours_map_to_themselves() {
        let q = Quantiser::new();
        let p = palette();
        for i in 0..255usize {
            let (r, g, b) = (p[i * 3], p[i * 3 + 1], p[i * 3 + 2]);
            let j = q.index(r, g, b) as usize;
            assert_eq!(
                [p[j * 3], p[j * 3 + 1], p[j * 3 + 2]],
                [r, g, b],
                "entry {i}"
            );
        }
        // Nearest, within a cube step, never the transparent entry.
        for v in (0..=255u8).step_by(5) {
            let j = q.index(v, 255 - v, v / 2) as usize;
            assert!(j < 255);
            assert!((i32::from(p[j * 3]) - i32::from(v)).abs() <= 26);
        }
    }
}
