//! Overlap of yaw-rotated 3D boxes: exact bird's-eye-view polygon intersection (convex clipping)
//! times the height overlap, and AB3DMOT's 3D GIoU using the convex hull of both footprints.
//! The tracker gates on these and the evaluation matches on them, so both use one definition.

use ppt_geometry::Box3;

type P2 = [f64; 2];

fn cross(o: P2, a: P2, b: P2) -> f64 {
    (a[0] - o[0]) * (b[1] - o[1]) - (a[1] - o[1]) * (b[0] - o[0])
}

/// Area of a simple polygon (shoelace), positive for counter-clockwise order.
fn signed_area(poly: &[P2]) -> f64 {
    let n = poly.len();
    if n < 3 {
        return 0.0;
    }
    let mut s = 0.0;
    for i in 0..n {
        let a = poly[i];
        let b = poly[(i + 1) % n];
        s += a[0] * b[1] - b[0] * a[1];
    }
    s / 2.0
}

/// Intersection of two convex counter-clockwise polygons (Sutherland-Hodgman clipping).
fn clip_convex(subject: &[P2], clip: &[P2]) -> Vec<P2> {
    let mut out: Vec<P2> = subject.to_vec();
    let n = clip.len();
    for i in 0..n {
        if out.is_empty() {
            break;
        }
        let a = clip[i];
        let b = clip[(i + 1) % n];
        let input = std::mem::take(&mut out);
        let m = input.len();
        for j in 0..m {
            let p = input[j];
            let q = input[(j + 1) % m];
            let dp = cross(a, b, p);
            let dq = cross(a, b, q);
            let p_in = dp >= 0.0;
            let q_in = dq >= 0.0;
            if p_in {
                out.push(p);
            }
            if p_in != q_in {
                let t = dp / (dp - dq);
                out.push([p[0] + t * (q[0] - p[0]), p[1] + t * (q[1] - p[1])]);
            }
        }
    }
    out
}

/// Convex hull (Andrew's monotone chain), counter-clockwise.
fn convex_hull(mut pts: Vec<P2>) -> Vec<P2> {
    pts.sort_by(|a, b| a[0].total_cmp(&b[0]).then(a[1].total_cmp(&b[1])));
    pts.dedup();
    if pts.len() < 3 {
        return pts;
    }
    let mut hull: Vec<P2> = Vec::with_capacity(2 * pts.len());
    for &p in &pts {
        while hull.len() >= 2 && cross(hull[hull.len() - 2], hull[hull.len() - 1], p) <= 0.0 {
            hull.pop();
        }
        hull.push(p);
    }
    let lower_len = hull.len() + 1;
    for &p in pts.iter().rev().skip(1) {
        while hull.len() >= lower_len && cross(hull[hull.len() - 2], hull[hull.len() - 1], p) <= 0.0
        {
            hull.pop();
        }
        hull.push(p);
    }
    hull.pop();
    hull
}

/// Area of the intersection of the two boxes' bird's-eye-view footprints.
pub fn bev_intersection_area(a: &Box3, b: &Box3) -> f64 {
    let pa = a.bev_corners();
    let pb = b.bev_corners();
    signed_area(&clip_convex(&pa, &pb)).max(0.0)
}

/// Area of the convex hull of both footprints (the GIoU enclosing area).
fn bev_hull_area(a: &Box3, b: &Box3) -> f64 {
    let mut pts: Vec<P2> = a.bev_corners().to_vec();
    pts.extend_from_slice(&b.bev_corners());
    signed_area(&convex_hull(pts)).max(0.0)
}

fn height_overlap(a: &Box3, b: &Box3) -> f64 {
    let (a0, a1) = a.z_range();
    let (b0, b1) = b.z_range();
    (a1.min(b1) - a0.max(b0)).max(0.0)
}

fn height_union(a: &Box3, b: &Box3) -> f64 {
    let (a0, a1) = a.z_range();
    let (b0, b1) = b.z_range();
    a1.max(b1) - a0.min(b0)
}

/// 3D intersection over union of two yaw-rotated boxes, in [0, 1].
pub fn iou_3d(a: &Box3, b: &Box3) -> f64 {
    let inter = bev_intersection_area(a, b) * height_overlap(a, b);
    let union = a.volume() + b.volume() - inter;
    if union > 0.0 {
        inter / union
    } else {
        0.0
    }
}

/// Bird's-eye-view IoU of the footprints, in [0, 1].
pub fn iou_bev(a: &Box3, b: &Box3) -> f64 {
    let inter = bev_intersection_area(a, b);
    let union = a.size.x * a.size.y + b.size.x * b.size.y - inter;
    if union > 0.0 {
        inter / union
    } else {
        0.0
    }
}

/// AB3DMOT's 3D generalized IoU, in [-1, 1]: IoU minus the share of the enclosing volume
/// (footprint hull area times the union of the height ranges) not covered by the union.
pub fn giou_3d(a: &Box3, b: &Box3) -> f64 {
    let inter = bev_intersection_area(a, b) * height_overlap(a, b);
    let union = a.volume() + b.volume() - inter;
    let enclosing = bev_hull_area(a, b) * height_union(a, b);
    if union <= 0.0 || enclosing <= 0.0 {
        return -1.0;
    }
    inter / union - (enclosing - union) / enclosing
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{Point3, Vector3};
    use std::f64::consts::FRAC_PI_4;

    fn b(x: f64, y: f64, z: f64, l: f64, w: f64, h: f64, yaw: f64) -> Box3 {
        Box3::new(Point3::new(x, y, z), Vector3::new(l, w, h), yaw)
    }

    #[test]
    fn identical_boxes() {
        let a = b(1.0, 2.0, 0.0, 4.0, 2.0, 1.5, 0.7);
        assert!((iou_3d(&a, &a) - 1.0).abs() < 1e-12);
        assert!((giou_3d(&a, &a) - 1.0).abs() < 1e-12);
    }

    #[test]
    fn axis_aligned_shifted_boxes_by_hand() {
        // 2x2x2 boxes shifted by 1 in x and 1 in z: intersection 1*2*1 = 2, union 8+8-2 = 14.
        let a = b(0.0, 0.0, 0.0, 2.0, 2.0, 2.0, 0.0);
        let c = b(1.0, 0.0, 1.0, 2.0, 2.0, 2.0, 0.0);
        assert!((iou_3d(&a, &c) - 2.0 / 14.0).abs() < 1e-12);
        // Hull footprint 3x2 = 6, height union 3 -> enclosing 18.
        let g = 2.0 / 14.0 - (18.0 - 14.0) / 18.0;
        assert!((giou_3d(&a, &c) - g).abs() < 1e-12);
    }

    #[test]
    fn rotated_square_by_hand() {
        // A unit square and the same square rotated 45 degrees: the octagon has area
        // 2*(sqrt(2)-1) = 0.828427...
        let a = b(0.0, 0.0, 0.0, 1.0, 1.0, 1.0, 0.0);
        let r = b(0.0, 0.0, 0.0, 1.0, 1.0, 1.0, FRAC_PI_4);
        let inter = 2.0 * (2.0f64.sqrt() - 1.0);
        assert!((bev_intersection_area(&a, &r) - inter).abs() < 1e-12);
        assert!((iou_3d(&a, &r) - inter / (2.0 - inter)).abs() < 1e-12);
    }

    #[test]
    fn disjoint_boxes_have_negative_giou() {
        let a = b(0.0, 0.0, 0.0, 2.0, 2.0, 2.0, 0.0);
        let c = b(4.0, 0.0, 0.0, 2.0, 2.0, 2.0, 0.0);
        assert_eq!(iou_3d(&a, &c), 0.0);
        // hull 6x2=12, height 2 -> 24, union 16: giou = -(24-16)/24
        assert!((giou_3d(&a, &c) + 8.0 / 24.0).abs() < 1e-12);
        assert!(iou_bev(&a, &c) == 0.0);
    }
}
