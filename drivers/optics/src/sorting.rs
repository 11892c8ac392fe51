//! The pieces of eye-in-hand QR sorting: which detections are the same sticker, and where a pixel
//! is on the table.
//!
//! A detection is the same object as an earlier one while its centroid stays in the same grid
//! cell ([`QueuedCells`]), so a sticker seen in many frames is queued for picking once. Pixels map
//! to table coordinates in the robot base frame through a planar homography ([`Homography`])
//! fitted to four or more pixel/robot point pairs; the pixels are undistorted pixels, as
//! [`labflow_drivers::traits::QrDetection`] reports them.

use crate::camera::toml_float;
use crate::error::{ensure_finite, VisionError};
use labflow_drivers::traits::QrDetection;
use nalgebra::{DMatrix, Matrix3, Point2, SMatrix, SVector, Vector3};
use serde::Deserialize;
use std::collections::HashSet;
use std::fmt::Write as _;
use std::path::Path;

/// The grid cells that already have a sticker queued for picking.
#[derive(Clone, Debug, PartialEq)]
pub struct QueuedCells {
    cell_px: f64,
    queued: HashSet<(i64, i64)>,
}

impl Default for QueuedCells {
    fn default() -> Self {
        QueuedCells { cell_px: QueuedCells::DEFAULT_CELL_PX, queued: HashSet::new() }
    }
}

impl QueuedCells {
    /// The cell size of the QR sorting study.
    pub const DEFAULT_CELL_PX: f64 = 20.0;

    pub fn new(cell_px: f64) -> Result<Self, VisionError> {
        ensure_finite("the grid cell size", &[cell_px])?;
        if cell_px <= 0.0 {
            return Err(VisionError::InvalidArgument(format!("the grid cell size must be positive, not {cell_px} px")));
        }
        Ok(QueuedCells { cell_px, queued: HashSet::new() })
    }

    pub fn cell_px(&self) -> f64 {
        self.cell_px
    }

    /// The grid cell a pixel falls in.
    pub fn cell(&self, pixel: &Point2<f64>) -> Result<(i64, i64), VisionError> {
        ensure_finite("a detection's centroid", &[pixel.x, pixel.y])?;
        // Float-to-int casts saturate, so a pixel far outside any image still gets a cell.
        Ok(((pixel.x / self.cell_px).floor() as i64, (pixel.y / self.cell_px).floor() as i64))
    }

    /// Queues a detection unless its cell already has one: true when it is new.
    pub fn admit(&mut self, detection: &QrDetection) -> Result<bool, VisionError> {
        self.admit_point(&detection.centroid)
    }

    /// Queues a pick point unless its cell already has one: true when it is new.
    pub fn admit_point(&mut self, pixel: &Point2<f64>) -> Result<bool, VisionError> {
        let cell = self.cell(pixel)?;
        Ok(self.queued.insert(cell))
    }

    /// Frees the cell of a detection once its sticker is picked, so a sticker later put there is
    /// queued again. True when the cell was queued.
    pub fn release(&mut self, detection: &QrDetection) -> Result<bool, VisionError> {
        let cell = self.cell(&detection.centroid)?;
        Ok(self.queued.remove(&cell))
    }

    pub fn contains(&self, pixel: &Point2<f64>) -> Result<bool, VisionError> {
        Ok(self.queued.contains(&self.cell(pixel)?))
    }

    pub fn len(&self) -> usize {
        self.queued.len()
    }

    pub fn is_empty(&self) -> bool {
        self.queued.is_empty()
    }

    pub fn clear(&mut self) {
        self.queued.clear();
    }
}

/// A pixel and the robot's measurement of the same table point.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PointPair {
    /// Undistorted pixel (u, v).
    pub pixel: Point2<f64>,
    /// Table point (x, y) in the robot base frame, mm.
    pub robot: Point2<f64>,
}

impl PointPair {
    pub fn new(u: f64, v: f64, x: f64, y: f64) -> Self {
        PointPair { pixel: Point2::new(u, v), robot: Point2::new(x, y) }
    }
}

/// How well a homography reproduces its point pairs.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct FitSummary {
    pub points: usize,
    pub rms_mm: f64,
    pub max_mm: f64,
}

/// A planar homography from undistorted pixels to table coordinates (mm):
/// `[x·w, y·w, w]ᵀ = H · [u, v, 1]ᵀ`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Homography {
    matrix: Matrix3<f64>,
}

/// Below this ratio of the second-smallest to the largest singular value the point pairs leave
/// the homography undetermined (collinear points); real pairs are many orders of magnitude above.
const DEGENERATE_RATIO: f64 = 1e-9;

impl Homography {
    /// A homography from its matrix, which must be finite and invertible.
    pub fn from_matrix(matrix: Matrix3<f64>) -> Result<Self, VisionError> {
        ensure_finite("the homography matrix", matrix.as_slice())?;
        let scale = matrix.norm();
        if scale == 0.0 || matrix.determinant().abs() <= 1e-12 * scale.powi(3) {
            return Err(VisionError::Degenerate("the homography matrix is singular".to_string()));
        }
        Ok(Homography { matrix })
    }

    pub fn matrix(&self) -> &Matrix3<f64> {
        &self.matrix
    }

    /// Fits a homography to point pairs: exact for four, least squares in table millimetres for
    /// more (normalized DLT, then Levenberg-Marquardt on the transfer error).
    pub fn from_pairs(pairs: &[PointPair]) -> Result<Self, VisionError> {
        if pairs.len() < 4 {
            return Err(VisionError::TooFewPoints { needed: 4, got: pairs.len() });
        }
        for (i, p) in pairs.iter().enumerate() {
            ensure_finite(&format!("point pair {}", i + 1), &[p.pixel.x, p.pixel.y, p.robot.x, p.robot.y])?;
        }
        let pixels: Vec<Point2<f64>> = pairs.iter().map(|p| p.pixel).collect();
        let robots: Vec<Point2<f64>> = pairs.iter().map(|p| p.robot).collect();
        let tp = normalizing_transform(&pixels, "pixel")?;
        let tr = normalizing_transform(&robots, "robot")?;
        let np: Vec<Point2<f64>> = pixels.iter().map(|p| transform(&tp, p)).collect();
        let nr: Vec<Point2<f64>> = robots.iter().map(|p| transform(&tr, p)).collect();

        // Direct linear transform: two rows per pair, padded with zero rows so the SVD also
        // returns the null vector when there are exactly four pairs (eight rows).
        let rows = (2 * pairs.len()).max(9);
        let mut a = DMatrix::<f64>::zeros(rows, 9);
        for (i, (p, r)) in np.iter().zip(&nr).enumerate() {
            let (u, v, x, y) = (p.x, p.y, r.x, r.y);
            let r0 = [u, v, 1.0, 0.0, 0.0, 0.0, -x * u, -x * v, -x];
            let r1 = [0.0, 0.0, 0.0, u, v, 1.0, -y * u, -y * v, -y];
            for j in 0..9 {
                a[(2 * i, j)] = r0[j];
                a[(2 * i + 1, j)] = r1[j];
            }
        }
        let svd = a.svd(false, true);
        let v_t = svd.v_t.ok_or_else(|| VisionError::Degenerate("the SVD of the point pairs failed".to_string()))?;
        let mut order: Vec<usize> = (0..svd.singular_values.len()).collect();
        order.sort_by(|&i, &j| svd.singular_values[i].total_cmp(&svd.singular_values[j]));
        let largest = svd.singular_values[order[order.len() - 1]];
        let second_smallest = svd.singular_values[order[1]];
        if largest.partial_cmp(&0.0) != Some(std::cmp::Ordering::Greater) || second_smallest / largest < DEGENERATE_RATIO {
            return Err(VisionError::Degenerate(
                "the point pairs do not determine a homography (three or more of four points, or all points, are collinear)".to_string(),
            ));
        }
        let h = v_t.row(order[0]);
        let mut hn = Matrix3::new(h[0], h[1], h[2], h[3], h[4], h[5], h[6], h[7], h[8]);
        if hn[(2, 2)].abs() > 1e-8 * hn.norm() {
            hn /= hn[(2, 2)];
            if pairs.len() > 4 {
                hn = refine(&hn, &np, &nr);
            }
        }
        let tr_inv = tr.try_inverse().ok_or_else(|| VisionError::Degenerate("the robot points coincide".to_string()))?;
        let mut m = tr_inv * hn * tp;
        // Scaling by H₃₃ makes the file readable (the last entry is 1) and is exact enough:
        // the projective scale does not change the mapping.
        if m[(2, 2)].abs() > 1e-12 * m.norm() {
            m /= m[(2, 2)];
        }
        let homography = Homography::from_matrix(m).map_err(|_| {
            VisionError::Degenerate("the point pairs give a singular homography (three of them are collinear on one side only)".to_string())
        })?;
        Ok(homography)
    }

    /// The table point (mm) of an undistorted pixel.
    pub fn apply(&self, pixel: &Point2<f64>) -> Result<Point2<f64>, VisionError> {
        ensure_finite("the pixel to map", &[pixel.x, pixel.y])?;
        let q = self.matrix * Vector3::new(pixel.x, pixel.y, 1.0);
        if q.z.abs() <= 1e-12 * q.norm() {
            return Err(VisionError::Projection(format!("pixel ({}, {}) is on the horizon of the table plane", pixel.x, pixel.y)));
        }
        let p = Point2::new(q.x / q.z, q.y / q.z);
        ensure_finite("the mapped point", &[p.x, p.y])?;
        Ok(p)
    }

    /// The distance (mm) between each pair's robot point and where its pixel maps.
    pub fn residuals(&self, pairs: &[PointPair]) -> Result<Vec<f64>, VisionError> {
        pairs.iter().map(|p| Ok((self.apply(&p.pixel)? - p.robot).norm())).collect()
    }

    /// RMS and largest residual over the pairs.
    pub fn summary(&self, pairs: &[PointPair]) -> Result<FitSummary, VisionError> {
        let r = self.residuals(pairs)?;
        let rms_mm = (r.iter().map(|e| e * e).sum::<f64>() / r.len().max(1) as f64).sqrt();
        let max_mm = r.iter().copied().fold(0.0, f64::max);
        Ok(FitSummary { points: pairs.len(), rms_mm, max_mm })
    }

    /// The homography file's text. The matrix is written in Rust's shortest round-trip form (up
    /// to 17 significant digits), so it reads back bit-identically: a rounded matrix can be
    /// millimetres off at the image edges.
    pub fn to_toml(&self, fit: Option<&FitSummary>) -> String {
        let mut s = String::new();
        // Writing into a String cannot fail; the results are ignored for that reason.
        let _ = writeln!(s, "# Homography from undistorted pixels (u, v) to table points (x, y) in mm in the robot base frame:");
        let _ = writeln!(s, "# [x*w, y*w, w] = H * [u, v, 1]. Numbers are exact (shortest round-trip form); do not round them.");
        let _ = writeln!(s);
        let _ = writeln!(s, "[homography]");
        let _ = writeln!(s, "matrix = [");
        for r in 0..3 {
            let row: Vec<String> = (0..3).map(|c| toml_float(self.matrix[(r, c)])).collect();
            let _ = writeln!(s, "  [{}],", row.join(", "));
        }
        let _ = writeln!(s, "]");
        if let Some(fit) = fit {
            let _ = writeln!(s);
            let _ = writeln!(s, "# How well the matrix reproduces the point pairs it was fitted to.");
            let _ = writeln!(s, "[fit]");
            let _ = writeln!(s, "points = {}", fit.points);
            let _ = writeln!(s, "rms_mm = {}", finite_or_zero(fit.rms_mm));
            let _ = writeln!(s, "max_mm = {}", finite_or_zero(fit.max_mm));
        }
        s
    }

    /// Reads a homography file's text.
    pub fn from_toml(text: &str) -> Result<Self, VisionError> {
        Self::from_toml_with_fit(text).map(|(h, _)| h)
    }

    /// Reads a homography file's text with its optional `[fit]` section.
    pub fn from_toml_with_fit(text: &str) -> Result<(Self, Option<FitSummary>), VisionError> {
        let file: HomographyFile =
            toml::from_str(text).map_err(|e| VisionError::Parse { what: "homography".to_string(), message: e.to_string() })?;
        let m = file.homography.matrix;
        let matrix = Matrix3::new(m[0][0], m[0][1], m[0][2], m[1][0], m[1][1], m[1][2], m[2][0], m[2][1], m[2][2]);
        let fit = file.fit.map(|f| FitSummary { points: f.points, rms_mm: f.rms_mm, max_mm: f.max_mm });
        Ok((Homography::from_matrix(matrix)?, fit))
    }

    pub fn save(&self, path: impl AsRef<Path>, fit: Option<&FitSummary>) -> Result<(), VisionError> {
        let path = path.as_ref();
        std::fs::write(path, self.to_toml(fit)).map_err(VisionError::io(path))
    }

    pub fn load(path: impl AsRef<Path>) -> Result<Self, VisionError> {
        let path = path.as_ref();
        let text = std::fs::read_to_string(path).map_err(VisionError::io(path))?;
        Self::from_toml(&text).map_err(|e| crate::camera::with_path(e, path))
    }
}

fn finite_or_zero(v: f64) -> String {
    toml_float(if v.is_finite() { v } else { 0.0 })
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct HomographyFile {
    homography: HomographySection,
    fit: Option<FitSection>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct HomographySection {
    matrix: [[f64; 3]; 3],
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct FitSection {
    points: usize,
    rms_mm: f64,
    max_mm: f64,
}

/// Hartley's normalization: move the centroid to the origin and scale the mean distance to √2,
/// which keeps the DLT well conditioned whatever the units.
fn normalizing_transform(points: &[Point2<f64>], which: &str) -> Result<Matrix3<f64>, VisionError> {
    let n = points.len() as f64;
    let c = points.iter().fold(nalgebra::Vector2::zeros(), |acc, p| acc + p.coords) / n;
    let mean_dist = points.iter().map(|p| (p.coords - c).norm()).sum::<f64>() / n;
    if mean_dist.is_nan() || mean_dist <= 0.0 || !mean_dist.is_finite() {
        return Err(VisionError::Degenerate(format!("all {which} points coincide")));
    }
    let s = std::f64::consts::SQRT_2 / mean_dist;
    Ok(Matrix3::new(s, 0.0, -s * c.x, 0.0, s, -s * c.y, 0.0, 0.0, 1.0))
}

fn transform(m: &Matrix3<f64>, p: &Point2<f64>) -> Point2<f64> {
    let q = m * Vector3::new(p.x, p.y, 1.0);
    Point2::new(q.x / q.z, q.y / q.z)
}

/// Levenberg-Marquardt on the eight free entries of a homography (H₃₃ = 1) minimising the squared
/// transfer error; in normalized coordinates that is the error in mm up to one scale factor,
/// because Hartley's normalization scales both axes alike.
fn refine(h0: &Matrix3<f64>, from: &[Point2<f64>], to: &[Point2<f64>]) -> Matrix3<f64> {
    let to_params = |h: &Matrix3<f64>| {
        SVector::<f64, 8>::from_column_slice(&[h[(0, 0)], h[(0, 1)], h[(0, 2)], h[(1, 0)], h[(1, 1)], h[(1, 2)], h[(2, 0)], h[(2, 1)]])
    };
    let to_matrix = |p: &SVector<f64, 8>| Matrix3::new(p[0], p[1], p[2], p[3], p[4], p[5], p[6], p[7], 1.0);
    let cost = |h: &Matrix3<f64>| -> f64 {
        from.iter()
            .zip(to)
            .map(|(p, r)| {
                let q = h * Vector3::new(p.x, p.y, 1.0);
                (Point2::new(q.x / q.z, q.y / q.z) - r).norm_squared()
            })
            .sum()
    };
    let mut params = to_params(h0);
    let mut current = cost(h0);
    let mut lambda = 1e-3;
    for _ in 0..100 {
        let h = to_matrix(&params);
        let mut jtj = SMatrix::<f64, 8, 8>::zeros();
        let mut jtr = SVector::<f64, 8>::zeros();
        for (p, r) in from.iter().zip(to) {
            let (u, v) = (p.x, p.y);
            let w = h[(2, 0)] * u + h[(2, 1)] * v + 1.0;
            let x = (h[(0, 0)] * u + h[(0, 1)] * v + h[(0, 2)]) / w;
            let y = (h[(1, 0)] * u + h[(1, 1)] * v + h[(1, 2)]) / w;
            let jx = SVector::<f64, 8>::from_column_slice(&[u / w, v / w, 1.0 / w, 0.0, 0.0, 0.0, -x * u / w, -x * v / w]);
            let jy = SVector::<f64, 8>::from_column_slice(&[0.0, 0.0, 0.0, u / w, v / w, 1.0 / w, -y * u / w, -y * v / w]);
            jtj += jx * jx.transpose() + jy * jy.transpose();
            jtr += jx * (x - r.x) + jy * (y - r.y);
        }
        let mut improved = false;
        for _ in 0..10 {
            let mut damped = jtj;
            for i in 0..8 {
                damped[(i, i)] *= 1.0 + lambda;
            }
            let Some(step) = damped.lu().solve(&(-jtr)) else { break };
            let candidate = params + step;
            let c = cost(&to_matrix(&candidate));
            if c.is_finite() && c < current {
                let converged = current - c <= 1e-15 * current.max(1e-300);
                params = candidate;
                current = c;
                lambda = (lambda / 10.0).max(1e-12);
                improved = !converged;
                break;
            }
            lambda *= 10.0;
        }
        if !improved {
            break;
        }
    }
    to_matrix(&params)
}

/// Reads point pairs from CSV text: a header naming the columns `u`, `v`, `x`, `y` (in any
/// order), then one pair per line. Blank lines and lines starting with `#` are skipped.
pub fn parse_point_pairs_csv(text: &str) -> Result<Vec<PointPair>, VisionError> {
    let err = |line: usize, message: String| VisionError::Parse { what: format!("point pairs, line {line}"), message };
    let mut lines = text.lines().enumerate().map(|(i, l)| (i + 1, l.trim())).filter(|(_, l)| !l.is_empty() && !l.starts_with('#'));
    let (header_line, header) = lines.next().ok_or_else(|| err(1, "no header: expected `u,v,x,y`".to_string()))?;
    let names: Vec<String> = header.split(',').map(|c| c.trim().to_ascii_lowercase()).collect();
    let mut index = [usize::MAX; 4];
    for (col, name) in names.iter().enumerate() {
        let slot = match name.as_str() {
            "u" => 0,
            "v" => 1,
            "x" => 2,
            "y" => 3,
            other => return Err(err(header_line, format!("unknown column `{other}`: the header must name u, v, x and y"))),
        };
        if index[slot] != usize::MAX {
            return Err(err(header_line, format!("column `{name}` appears twice")));
        }
        index[slot] = col;
    }
    if index.contains(&usize::MAX) || names.len() != 4 {
        return Err(err(header_line, format!("the header `{header}` must name exactly the columns u, v, x and y")));
    }
    let mut pairs = Vec::new();
    for (line, row) in lines {
        let cells: Vec<&str> = row.split(',').map(str::trim).collect();
        if cells.len() != 4 {
            return Err(err(line, format!("expected 4 values, found {}", cells.len())));
        }
        let mut values = [0.0; 4];
        for (slot, &col) in index.iter().enumerate() {
            let cell = cells[col];
            let value: f64 = cell.parse().map_err(|_| err(line, format!("`{cell}` is not a number")))?;
            if !value.is_finite() {
                return Err(err(line, format!("`{cell}` is not a finite number")));
            }
            // Pixels of any real sensor and table points within 100 m; beyond that the number is
            // a typo, and squaring it in the fit would overflow.
            if value.abs() > MAX_COORDINATE {
                return Err(err(line, format!("`{cell}` is larger than {MAX_COORDINATE} (pixels or mm)")));
            }
            values[slot] = value;
        }
        pairs.push(PointPair::new(values[0], values[1], values[2], values[3]));
    }
    Ok(pairs)
}

/// The largest coordinate a point-pair file may hold (pixels or mm).
pub const MAX_COORDINATE: f64 = 100_000.0;

/// Reads point pairs from a CSV file (see [`parse_point_pairs_csv`]).
pub fn read_point_pairs_csv(path: impl AsRef<Path>) -> Result<Vec<PointPair>, VisionError> {
    let path = path.as_ref();
    let text = std::fs::read_to_string(path).map_err(VisionError::io(path))?;
    parse_point_pairs_csv(&text).map_err(|e| match e {
        VisionError::Parse { what, message } => VisionError::Parse { what: format!("{}: {what}", path.display()), message },
        other => other,
    })
}
