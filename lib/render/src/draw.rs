//! [`render`]: a [`Scene`] into a [`Frame`] with tiny-skia.

use tiny_skia::{
    Color, FillRule, LineCap, LineJoin, Paint, PathBuilder, Pixmap, PixmapMut, Rect, Stroke,
    StrokeDash, Transform,
};

use crate::text::{self, TextStyle};
use crate::{
    corners, BoxStyle, Frame, LegendEntry, LegendMark, Rgb, Scene, SceneBox, ScenePath, View,
    BACKGROUND, EGO_COLOUR, GRID, INK,
};

/// How far outside the frame geometry is kept before clipping (pixels): enough for round caps
/// and strokes to end cleanly at the border, small enough for f32 and tiny-skia's fixed point.
const CLIP_PAD: f64 = 64.0;
/// Thinnest line drawn (pixels).
const MIN_STROKE_PX: f32 = 1.1;

/// Draws `scene` as seen through `view` (see [`View::sanitised`] for views that make no
/// sense): background, grid, forecast paths, the ego, boxes (filled, then dashed, then
/// outlined) with heading ticks and velocity arrows, the labels, a scale bar bottom-left and the
/// title top-left. Objects with a non-finite number or a non-positive size are not drawn and
/// are counted in [`Frame::skipped`].
pub fn render(scene: &Scene, view: &View) -> Frame {
    let view = view.sanitised();
    let size = view.size_px;
    let Some(mut pixmap) = Pixmap::new(size, size) else {
        // Unreachable for a sanitised size (1..=MAX_SIZE_PX); an empty frame rather than a panic.
        return Frame {
            width: 0,
            height: 0,
            rgba: Vec::new(),
            skipped: 0,
        };
    };
    let mut canvas = Canvas {
        pixmap: pixmap.as_mut(),
        view,
        ui: (size as f32 / 800.0).max(0.5),
        text_scale: (size / 700).max(1),
        labels: Vec::new(),
        skipped: 0,
    };
    canvas.pixmap.fill(colour(BACKGROUND, 1.0));
    canvas.grid();
    for path in &scene.paths {
        canvas.path(path);
    }
    if let Some(e) = &scene.ego {
        canvas.ego(e);
    }
    for style in [BoxStyle::Filled, BoxStyle::Dashed, BoxStyle::Outline] {
        for b in scene.boxes.iter().filter(|b| b.style == style) {
            canvas.scene_box(b);
        }
    }
    canvas.labels();
    canvas.scale_bar();
    canvas.title(&scene.title);
    let skipped = canvas.skipped;
    Frame {
        width: size,
        height: size,
        rgba: pixmap.take(),
        skipped,
    }
}

/// Draws `entries` as a legend in the top-right corner of `frame`: a mark of each entry's
/// colour and style, then its label, one entry a line.
pub(crate) fn legend(frame: &mut Frame, entries: &[LegendEntry]) {
    let (w, h) = (frame.width, frame.height);
    if entries.is_empty() || frame.check_size().is_err() {
        return;
    }
    let Some(pixmap) = PixmapMut::from_bytes(&mut frame.rgba, w, h) else {
        return;
    };
    let side = w.min(h);
    let mut canvas = Canvas {
        pixmap,
        view: View::new((0.0, 0.0), 1.0, side),
        ui: (side as f32 / 800.0).max(0.5),
        text_scale: (side / 700).max(1),
        labels: Vec::new(),
        skipped: 0,
    };
    let th = text::height(canvas.text_scale) as f32;
    let ui = canvas.ui;
    let (m, gap, line) = (10.0 * ui, 6.0 * ui, th + 6.0 * ui);
    let swatch = th.max(8.0 * ui) * 1.6;
    let text_w = entries
        .iter()
        .map(|e| text::width(&e.label, canvas.text_scale))
        .max()
        .unwrap_or(0) as f32;
    let x0 = (w as f32 - m - text_w - gap - swatch).round();
    let backing = Rect::from_xywh(
        x0 - gap,
        m - gap,
        swatch + gap + text_w + 2.0 * gap,
        line * entries.len() as f32 + gap,
    );
    if let Some(r) = backing {
        canvas.fill_px_rect(r, BACKGROUND, 0.8);
    }
    for (i, e) in entries.iter().enumerate() {
        let y = m + i as f32 * line;
        let (cy, sh) = ((y + th / 2.0).round(), (th * 0.8).round());
        let rect = Rect::from_xywh(x0, cy - (sh / 2.0).round(), swatch.round(), sh)
            .map(PathBuilder::from_rect);
        match (e.mark, rect) {
            (LegendMark::Box(BoxStyle::Filled), Some(r)) => {
                canvas.fill(&r, e.colour, 1.0);
                canvas.stroke(&r, darker(e.colour), 1.0, ui, false);
            }
            (LegendMark::Box(style), Some(r)) => {
                canvas.stroke(&r, e.colour, 1.0, 2.0, style == BoxStyle::Dashed)
            }
            (LegendMark::Line, _) => {
                let mut pb = PathBuilder::new();
                pb.move_to(x0, cy);
                pb.line_to(x0 + swatch, cy);
                if let Some(l) = pb.finish() {
                    canvas.stroke(&l, e.colour, 1.0, 2.5 * ui, false);
                }
            }
            (_, None) => {}
        }
        let style = TextStyle {
            backing: 0.0,
            ..TextStyle::label(canvas.text_scale)
        };
        text::draw(&mut canvas.pixmap, x0 + swatch + gap, y, &e.label, &style);
    }
}

fn colour(c: Rgb, alpha: f32) -> Color {
    Color::from_rgba8(
        c[0],
        c[1],
        c[2],
        (alpha.clamp(0.0, 1.0) * 255.0).round() as u8,
    )
}

fn paint(c: Rgb, alpha: f32) -> Paint<'static> {
    let mut p = Paint::default();
    p.set_color(colour(c, alpha));
    p.anti_alias = true;
    p
}

/// `c` darkened towards black, for edges and arrows of a filled box.
fn darker(c: Rgb) -> Rgb {
    c.map(|v| (f32::from(v) * 0.55) as u8)
}

/// The "nice" length (1, 2 or 5 times a power of ten) closest below `x`.
pub(crate) fn nice_step(x: f64) -> f64 {
    if !(x.is_finite() && x > 0.0) {
        return 1.0;
    }
    let p = 10f64.powf(x.log10().floor());
    [5.0, 2.0, 1.0]
        .into_iter()
        .map(|m| m * p)
        .find(|&s| s <= x)
        .unwrap_or(p)
}

struct Canvas<'a> {
    pixmap: PixmapMut<'a>,
    view: View,
    /// Stroke widths and margins scale with the frame: 1 at 800 pixels.
    ui: f32,
    text_scale: u32,
    /// Text drawn after every shape: (x, y, text), top-left corner.
    labels: Vec<(f32, f32, String)>,
    skipped: usize,
}

impl Canvas<'_> {
    fn size(&self) -> f64 {
        f64::from(self.view.size_px)
    }

    fn px(&self, p: (f64, f64)) -> (f64, f64) {
        self.view.to_pixel_f64(p.0, p.1)
    }

    fn grid(&mut self) {
        let step = nice_step(self.view.extent_m / 8.0);
        let half = self.view.extent_m / 2.0;
        let paint = {
            let mut p = paint(GRID, 1.0);
            p.anti_alias = false;
            p
        };
        let size = self.size() as f32;
        let (cx, cy) = self.view.centre;
        let first = |c: f64| ((c - half) / step).ceil() as i64;
        let last = |c: f64| ((c + half) / step).floor() as i64;
        // At most ~17 lines a direction (step >= extent / 16); guard the count anyway.
        for i in first(cx)..=last(cx).min(first(cx) + 64) {
            let (x, _) = self.px((i as f64 * step, cy));
            if let Some(r) = Rect::from_xywh(x.floor() as f32, 0.0, 1.0, size) {
                self.pixmap
                    .fill_rect(r, &paint, Transform::identity(), None);
            }
        }
        for j in first(cy)..=last(cy).min(first(cy) + 64) {
            let (_, y) = self.px((cx, j as f64 * step));
            if let Some(r) = Rect::from_xywh(0.0, y.floor() as f32, size, 1.0) {
                self.pixmap
                    .fill_rect(r, &paint, Transform::identity(), None);
            }
        }
    }

    /// A polygon in map coordinates, clipped to the frame (plus a pad); `None` when nothing of it
    /// is near the frame.
    fn polygon(&self, points: &[(f64, f64)]) -> Option<tiny_skia::Path> {
        let px: Vec<(f64, f64)> = points.iter().map(|&p| self.px(p)).collect();
        let clipped = clip_polygon(&px, -CLIP_PAD, self.size() + CLIP_PAD);
        let (first, rest) = clipped.split_first()?;
        let mut pb = PathBuilder::new();
        pb.move_to(first.0 as f32, first.1 as f32);
        for p in rest {
            pb.line_to(p.0 as f32, p.1 as f32);
        }
        pb.close();
        pb.finish()
    }

    /// A polyline in map coordinates, clipped to the frame (plus a pad), possibly in pieces.
    fn polyline(&self, points: &[(f64, f64)]) -> Option<tiny_skia::Path> {
        let (lo, hi) = (-CLIP_PAD, self.size() + CLIP_PAD);
        // Points closer than a pixel to the last one kept add nothing but stroking work.
        let mut px: Vec<(f64, f64)> = Vec::with_capacity(points.len());
        for (i, &p) in points.iter().enumerate() {
            let q = self.px(p);
            let last = i + 1 == points.len();
            match px.last() {
                Some(&l) if !last && (q.0 - l.0).hypot(q.1 - l.1) < 0.8 => {}
                _ => px.push(q),
            }
        }
        let mut pb = PathBuilder::new();
        let mut pen: Option<(f64, f64)> = None;
        for w in px.windows(2) {
            let Some((a, b)) = clip_segment(w[0], w[1], lo, hi) else {
                pen = None;
                continue;
            };
            if pen != Some(a) {
                pb.move_to(a.0 as f32, a.1 as f32);
            }
            pb.line_to(b.0 as f32, b.1 as f32);
            pen = Some(b);
        }
        pb.finish()
    }

    /// Strokes `path` with round caps and joins.
    fn stroke(&mut self, path: &tiny_skia::Path, c: Rgb, alpha: f32, width: f32, dash: bool) {
        self.stroke_with(path, c, alpha, width, dash, LineJoin::Round, LineCap::Round);
    }

    #[allow(clippy::too_many_arguments)]
    fn stroke_with(
        &mut self,
        path: &tiny_skia::Path,
        c: Rgb,
        alpha: f32,
        width: f32,
        dash: bool,
        line_join: LineJoin,
        line_cap: LineCap,
    ) {
        let stroke = Stroke {
            // tiny-skia strokes lines of at most one pixel as anti-aliased hairlines, whose
            // blitter trips a debug assertion on some clipped lines: never that thin.
            width: width.max(MIN_STROKE_PX),
            line_cap,
            line_join,
            dash: if dash {
                StrokeDash::new(vec![6.0 * self.ui, 4.0 * self.ui], 0.0)
            } else {
                None
            },
            ..Stroke::default()
        };
        self.pixmap
            .stroke_path(path, &paint(c, alpha), &stroke, Transform::identity(), None);
    }

    /// A filled dot: a polygon of 8 to 32 sides (cheaper than tiny-skia's conic circles).
    fn dot(&mut self, x: f64, y: f64, r: f64, c: Rgb, alpha: f32) {
        let sides = ((r * 2.5) as usize).clamp(8, 32);
        let mut pb = PathBuilder::new();
        for k in 0..sides {
            let a = k as f64 * std::f64::consts::TAU / sides as f64;
            let (px, py) = ((x + r * a.cos()) as f32, (y + r * a.sin()) as f32);
            if k == 0 {
                pb.move_to(px, py);
            } else {
                pb.line_to(px, py);
            }
        }
        pb.close();
        if let Some(p) = pb.finish() {
            self.fill(&p, c, alpha);
        }
    }

    /// Fills `r` snapped to whole pixels, without anti-aliasing (tiny-skia's anti-aliased
    /// rectangles trip a debug assertion on some fractional edges).
    fn fill_px_rect(&mut self, r: Rect, c: Rgb, alpha: f32) {
        let snapped = Rect::from_ltrb(
            r.left().round(),
            r.top().round(),
            r.right().round().max(r.left().round() + 1.0),
            r.bottom().round().max(r.top().round() + 1.0),
        );
        if let Some(r) = snapped {
            let mut p = paint(c, alpha);
            p.anti_alias = false;
            self.pixmap.fill_rect(r, &p, Transform::identity(), None);
        }
    }

    fn fill(&mut self, path: &tiny_skia::Path, c: Rgb, alpha: f32) {
        self.pixmap.fill_path(
            path,
            &paint(c, alpha),
            FillRule::Winding,
            Transform::identity(),
            None,
        );
    }

    fn path(&mut self, p: &ScenePath) {
        let finite = p
            .points
            .iter()
            .all(|&(x, y)| x.is_finite() && y.is_finite());
        if !finite || !p.alpha.is_finite() || !p.width_px.is_finite() || p.width_px <= 0.0 {
            self.skipped += 1;
            return;
        }
        if p.points.len() < 2 {
            return;
        }
        let width = p.width_px.min(64.0);
        if let Some(line) = self.polyline(&p.points) {
            // Bevel joins and butt caps: at these widths they look the same as round ones and
            // stroke several times faster; the end gets a dot.
            self.stroke_with(
                &line,
                p.colour,
                p.alpha,
                width,
                false,
                LineJoin::Bevel,
                LineCap::Butt,
            );
        }
        let Some(&end) = p.points.last() else {
            return;
        };
        let (ex, ey) = self.px(end);
        if self.near_frame(ex, ey) {
            let r = (width * 0.9).max(1.5 * self.ui);
            self.dot(ex, ey, f64::from(r), p.colour, p.alpha);
            if let Some(label) = &p.label {
                let h = text::height(self.text_scale) as f32;
                self.labels
                    .push((ex as f32 + r + 3.0, ey as f32 - h / 2.0, label.clone()));
            }
        }
    }

    fn near_frame(&self, x: f64, y: f64) -> bool {
        let (lo, hi) = (-CLIP_PAD, self.size() + CLIP_PAD);
        (lo..=hi).contains(&x) && (lo..=hi).contains(&y)
    }

    fn ego(&mut self, e: &crate::Ego) {
        let Some(c) = corners(e.x, e.y, e.yaw, e.length, e.width) else {
            self.skipped += 1;
            return;
        };
        let Some(body) = self.polygon(&c) else {
            return;
        };
        self.fill(&body, EGO_COLOUR, 1.0);
        self.stroke(&body, INK, 1.0, 1.0 * self.ui, false);
        // A white chevron in the front half: nose at the front edge, wings at 15% ahead of the
        // centre, so the centre itself stays the ego's colour.
        let (s, co) = e.yaw.sin_cos();
        let at = |a: f64, b: f64| (e.x + co * a - s * b, e.y + s * a + co * b);
        let (hl, hw) = (e.length / 2.0, e.width / 2.0);
        let chevron = [
            at(hl * 0.9, 0.0),
            at(hl * 0.3, hw * 0.6),
            at(hl * 0.3, -hw * 0.6),
        ];
        if let Some(tri) = self.polygon(&chevron) {
            self.fill(&tri, BACKGROUND, 1.0);
        }
    }

    fn scene_box(&mut self, b: &SceneBox) {
        let Some(c) = corners(b.x, b.y, b.yaw, b.length, b.width) else {
            self.skipped += 1;
            return;
        };
        let velocity = match b.velocity {
            Some((vx, vy)) if !(vx.is_finite() && vy.is_finite()) => {
                self.skipped += 1;
                return;
            }
            v => v,
        };
        let Some(outline) = self.polygon(&c) else {
            return;
        };
        let line = 1.5 * self.ui;
        let edge = match b.style {
            BoxStyle::Filled => {
                self.fill(&outline, b.colour, 1.0);
                let edge = darker(b.colour);
                self.stroke(&outline, edge, 1.0, 1.0 * self.ui, false);
                edge
            }
            BoxStyle::Outline => {
                let (j, c) = (LineJoin::Miter, LineCap::Butt);
                self.stroke_with(&outline, b.colour, 1.0, line, false, j, c);
                b.colour
            }
            BoxStyle::Dashed => {
                let (j, c) = (LineJoin::Miter, LineCap::Butt);
                self.stroke_with(&outline, b.colour, 1.0, line, true, j, c);
                b.colour
            }
        };
        // Heading tick: the front quarter of the centre line.
        let (s, co) = b.yaw.sin_cos();
        let hl = b.length / 2.0;
        let tick = [
            (b.x + co * hl * 0.5, b.y + s * hl * 0.5),
            (b.x + co * hl, b.y + s * hl),
        ];
        if let Some(t) = self.polyline(&tick) {
            self.stroke(&t, edge, 1.0, line, false);
        }
        if let Some((vx, vy)) = velocity {
            self.arrow((b.x, b.y), (b.x + vx, b.y + vy), edge);
        }
        if let Some(label) = &b.label {
            let px: Vec<(f64, f64)> = c.iter().map(|&p| self.px(p)).collect();
            let max_x = px.iter().map(|p| p.0).fold(f64::NEG_INFINITY, f64::max);
            let min_y = px.iter().map(|p| p.1).fold(f64::INFINITY, f64::min);
            let h = f64::from(text::height(self.text_scale));
            let (x, y) = (max_x + 2.0, min_y - h - 1.0);
            if self.near_frame(x, y) {
                self.labels.push((x as f32, y as f32, label.clone()));
            }
        }
    }

    /// A line from `from` to `to` (map) with a head at `to`; nothing when shorter than 3 pixels.
    fn arrow(&mut self, from: (f64, f64), to: (f64, f64), c: Rgb) {
        let (a, b) = (self.px(from), self.px(to));
        let (dx, dy) = (b.0 - a.0, b.1 - a.1);
        let len = dx.hypot(dy);
        if len.is_nan() || len < 3.0 {
            return;
        }
        if let Some(shaft) = self.polyline(&[from, to]) {
            self.stroke(&shaft, c, 1.0, 1.5 * self.ui, false);
        }
        if !self.near_frame(b.0, b.1) {
            return;
        }
        let head = f64::from(5.0 * self.ui).min(len * 0.6);
        let (ux, uy) = (dx / len, dy / len);
        let base = (b.0 - ux * head, b.1 - uy * head);
        let w = head * 0.5;
        let mut pb = PathBuilder::new();
        pb.move_to(b.0 as f32, b.1 as f32);
        pb.line_to((base.0 - uy * w) as f32, (base.1 + ux * w) as f32);
        pb.line_to((base.0 + uy * w) as f32, (base.1 - ux * w) as f32);
        pb.close();
        if let Some(tri) = pb.finish() {
            self.fill(&tri, c, 1.0);
        }
    }

    fn labels(&mut self) {
        let style = TextStyle::label(self.text_scale);
        for (x, y, s) in std::mem::take(&mut self.labels) {
            text::draw(&mut self.pixmap, x, y, &s, &style);
        }
    }

    /// The title top-left: its first line twice the label size where that fits in 60% of the
    /// frame's width, the other lines at the label size.
    fn title(&mut self, title: &str) {
        let m = 6.0 * self.ui;
        let mut y = m;
        for (i, line) in title.lines().enumerate() {
            let double = self.text_scale * 2;
            let fits = f64::from(text::width(line, double)) <= 0.6 * self.size();
            let scale = if i == 0 && fits {
                double
            } else {
                self.text_scale
            };
            text::draw(&mut self.pixmap, m, y, line, &TextStyle::label(scale));
            y += text::height(scale) as f32 + 3.0 * self.ui;
        }
    }

    fn scale_bar(&mut self) {
        let mpp = self.view.extent_m / self.size();
        let metres = nice_step(self.view.extent_m / 5.0);
        let len = (metres / mpp) as f32;
        let m = 10.0 * self.ui;
        let size = self.size() as f32;
        let (x0, y0) = (m, size - m);
        let thick = (3.0 * self.ui).max(1.0);
        let rects = [
            Rect::from_xywh(x0, y0 - thick, len, thick),
            Rect::from_xywh(x0, y0 - 3.0 * thick, thick, 3.0 * thick),
            Rect::from_xywh(x0 + len - thick, y0 - 3.0 * thick, thick, 3.0 * thick),
        ];
        for r in rects.into_iter().flatten() {
            self.fill_px_rect(r, INK, 1.0);
        }
        let label = if metres >= 1.0 {
            format!("{metres:.0} m")
        } else {
            format!("{metres} m")
        };
        let style = TextStyle::label(self.text_scale);
        let h = text::height(self.text_scale) as f32;
        text::draw(
            &mut self.pixmap,
            x0,
            y0 - 3.0 * thick - h - 2.0,
            &label,
            &style,
        );
    }
}

/// Liang-Barsky: the part of segment `a`-`b` inside the square [lo, hi]^2, or `None`.
fn clip_segment(
    a: (f64, f64),
    b: (f64, f64),
    lo: f64,
    hi: f64,
) -> Option<((f64, f64), (f64, f64))> {
    let (dx, dy) = (b.0 - a.0, b.1 - a.1);
    let (mut t0, mut t1) = (0.0f64, 1.0f64);
    for (p, q) in [
        (-dx, a.0 - lo),
        (dx, hi - a.0),
        (-dy, a.1 - lo),
        (dy, hi - a.1),
    ] {
        if p == 0.0 {
            if q < 0.0 {
                return None;
            }
            continue;
        }
        let r = q / p;
        if p < 0.0 {
            t0 = t0.max(r);
        } else {
            t1 = t1.min(r);
        }
        if t0 > t1 {
            return None;
        }
    }
    let at = |t: f64| (a.0 + t * dx, a.1 + t * dy);
    Some((at(t0), at(t1)))
}

/// Sutherland-Hodgman: the (convex) polygon `points` clipped to the square [lo, hi]^2.
fn clip_polygon(points: &[(f64, f64)], lo: f64, hi: f64) -> Vec<(f64, f64)> {
    let mut poly = points.to_vec();
    // (axis, bound, keep when coordinate >= bound)
    for (axis, bound, above) in [(0, lo, true), (0, hi, false), (1, lo, true), (1, hi, false)] {
        let coord = |p: &(f64, f64)| if axis == 0 { p.0 } else { p.1 };
        let inside = |p: &(f64, f64)| {
            if above {
                coord(p) >= bound
            } else {
                coord(p) <= bound
            }
        };
        let mut out = Vec::with_capacity(poly.len() + 2);
        for i in 0..poly.len() {
            let cur = poly[i];
            let prev = poly[(i + poly.len() - 1) % poly.len()];
            let cross = |a: (f64, f64), b: (f64, f64)| {
                let t = (bound - coord(&a)) / (coord(&b) - coord(&a));
                (a.0 + t * (b.0 - a.0), a.1 + t * (b.1 - a.1))
            };
            match (inside(&prev), inside(&cur)) {
                (true, true) => out.push(cur),
                (true, false) => out.push(cross(prev, cur)),
                (false, true) => {
                    out.push(cross(prev, cur));
                    out.push(cur);
                }
                (false, false) => {}
            }
        }
        poly = out;
        if poly.is_empty() {
            break;
        }
    }
    poly
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn nice_steps() {
        assert_eq!(nice_step(7.0), 5.0);
        assert_eq!(nice_step(20.0), 20.0);
        assert_eq!(nice_step(0.3), 0.2);
        assert_eq!(nice_step(f64::NAN), 1.0);
    }

    #[test]
    fn clipping() {
        assert_eq!(
            clip_segment((-10.0, 5.0), (20.0, 5.0), 0.0, 10.0),
            Some(((0.0, 5.0), (10.0, 5.0)))
        );
        assert_eq!(clip_segment((-10.0, -5.0), (-1.0, 20.0), 0.0, 10.0), None);
        let sq = clip_polygon(
            &[(-5.0, -5.0), (15.0, -5.0), (15.0, 15.0), (-5.0, 15.0)],
            0.0,
            10.0,
        );
        assert_eq!(sq.len(), 4);
        assert!(sq
            .iter()
            .all(|p| (0.0..=10.0).contains(&p.0) && (0.0..=10.0).contains(&p.1)));
        assert!(clip_polygon(&[(20.0, 20.0), (30.0, 20.0), (30.0, 30.0)], 0.0, 10.0).is_empty());
    }
}
