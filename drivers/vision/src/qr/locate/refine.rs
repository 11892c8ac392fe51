//! Sub-pixel corners of a finder pattern: `cornerSubPix` first, then the intersections of its
//! four outer edges, each located along its length, which blur cannot round off.

use super::Pixels;
use crate::cv::CvError;
use crate::error::VisionError;
use crate::qr::{centroid, intersect};
use nalgebra::{Point2, Vector2};
use opencv::core::{self, Mat, Point2f, Size, TermCriteria, Vector};
use opencv::imgproc;
use opencv::prelude::*;

/// Moves a finder's corners onto the true corner positions with `cornerSubPix`, using a window
/// smaller than a module so it sees only the finder's own edges. The window is square in the
/// image, so on a code turned by 45° its corners reach √2 times further along the code's axes;
/// 0.55 module keeps even those within the separator.
pub(super) fn refine_corners(grey: &Mat, quad: &[Point2<f64>; 4], module: f64) -> Result<[Point2<f64>; 4], VisionError> {
    let half = ((module * 0.55) as i32).clamp(2, 8);
    let (w, h) = (f64::from(grey.cols()), f64::from(grey.rows()));
    let margin = f64::from(half + 2);
    // cornerSubPix needs its whole window inside the image.
    if quad.iter().any(|p| p.x < margin || p.y < margin || p.x > w - margin || p.y > h - margin) {
        return Ok(*quad);
    }
    let mut pts: Vector<Point2f> = quad.iter().map(|p| Point2f::new(p.x as f32, p.y as f32)).collect();
    let criteria =
        TermCriteria::new(core::TermCriteria_COUNT + core::TermCriteria_EPS, 30, 0.01).map_err(VisionError::cv("refining QR corners"))?;
    imgproc::corner_sub_pix(grey, &mut pts, Size::new(half, half), Size::new(-1, -1), criteria)
        .map_err(VisionError::cv("refining QR corners"))?;
    let mut out = *quad;
    for (o, p) in out.iter_mut().zip(pts.iter()) {
        let moved = Point2::new(f64::from(p.x), f64::from(p.y));
        // A corner that wandered further than the window was pulled onto another edge.
        if (moved - *o).norm() <= f64::from(half) {
            *o = moved;
        }
    }
    Ok(out)
}

/// Moves a finder's corners onto the intersections of its four outer edges, each located to
/// sub-pixel accuracy along its length. A corner estimate from the gradients around the corner
/// (`cornerSubPix`) lands inside a convex corner, where blur rounds it off: measured 0.1 to 0.2 px
/// per finder corner at 4.6 px per module, which the fit across the code turned into outer
/// corners 0.25 to 0.3 px inside the code on average and up to 0.7 px. A straight edge keeps its
/// place under any symmetric blur, so the edges are measured away from the corners: across each
/// edge, between the dark ring's middle and the light module's beside it, the profile's area
/// above the dark level puts the edge where a step with the same area would be. `None` when an
/// edge has too little contrast or too few points, or the corners move by more than half a
/// module, which the caller takes as keeping the corners it had.
pub(super) fn refine_by_edges(pixels: &Pixels, corners: &[Point2<f64>; 4], module: f64) -> Option<[Point2<f64>; 4]> {
    let centre = centroid(corners);
    let half = 0.5 * module;
    // Steps of about a quarter pixel across the edge.
    let steps = ((2.0 * half / 0.25).ceil() as usize).clamp(4, 64);
    let ds = 2.0 * half / steps as f64;
    let mut lines = Vec::with_capacity(4);
    for i in 0..4 {
        let (a, b) = (corners[i], corners[(i + 1) % 4]);
        let length = (b - a).norm();
        if length < 4.0 {
            return None;
        }
        let along = (b - a) / length;
        let mut normal = Vector2::new(-along.y, along.x);
        if normal.dot(&(a - centre)) < 0.0 {
            normal = -normal;
        }
        // Away from the corners, where the neighbouring edges' blur does not reach.
        let count = ((0.6 * length / 1.5).round() as usize).clamp(3, 24);
        let mut points = Vec::with_capacity(count);
        for k in 0..count {
            let t = 0.2 + 0.6 * (k as f64 + 0.5) / count as f64;
            let base = a + (b - a) * t;
            let at = |s: f64| pixels.at(&(base + normal * s));
            let dark = (at(-half)? + at(-0.8 * half)?) / 2.0;
            let light = (at(half)? + at(0.8 * half)?) / 2.0;
            if light - dark < 10.0 {
                continue;
            }
            let mut above = 0.0;
            for j in 0..steps {
                let s = -half + (j as f64 + 0.5) * ds;
                above += ((at(s)? - dark) / (light - dark)).clamp(0.0, 1.0) * ds;
            }
            points.push(base + normal * (half - above));
        }
        lines.push(fit_line(&points)?);
    }
    let mut out = *corners;
    for (i, corner) in out.iter_mut().enumerate() {
        // Corner i is where edge i - 1 (ending there) meets edge i (starting there).
        let ((p, d), (q, e)) = (lines[(i + 3) % 4], lines[i]);
        let moved = intersect(&p, &(p + d), &q, &(q + e))?;
        if (moved - *corner).norm() > half {
            return None;
        }
        *corner = moved;
    }
    Some(out)
}

/// The total-least-squares line through points (a point on it and its direction), after dropping
/// points far off a first fit; `None` for fewer than three points.
fn fit_line(points: &[Point2<f64>]) -> Option<(Point2<f64>, Vector2<f64>)> {
    let fit = |points: &[&Point2<f64>]| -> Option<(Point2<f64>, Vector2<f64>)> {
        if points.len() < 3 {
            return None;
        }
        let n = points.len() as f64;
        let mean = Point2::from(points.iter().fold(Vector2::zeros(), |acc, p| acc + p.coords) / n);
        let (mut sxx, mut sxy, mut syy) = (0.0, 0.0, 0.0);
        for p in points {
            let d = *p - mean;
            sxx += d.x * d.x;
            sxy += d.x * d.y;
            syy += d.y * d.y;
        }
        // The direction of largest spread: the principal axis of the 2 × 2 scatter matrix.
        let angle = 0.5 * (2.0 * sxy).atan2(sxx - syy);
        Some((mean, Vector2::new(angle.cos(), angle.sin())))
    };
    let all: Vec<&Point2<f64>> = points.iter().collect();
    let (p, d) = fit(&all)?;
    let off = |q: &Point2<f64>| ((q - p).x * d.y - (q - p).y * d.x).abs();
    let rms = (all.iter().map(|q| off(q).powi(2)).sum::<f64>() / all.len() as f64).sqrt();
    let kept: Vec<&Point2<f64>> = all.iter().copied().filter(|q| off(q) <= (3.0 * rms).max(0.3)).collect();
    fit(&kept)
}
