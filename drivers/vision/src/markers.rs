//! Fiducial markers: OpenCV's ArUco and AprilTag dictionaries, detection, and the pose of each
//! marker from its four corners.
//!
//! The marker frame is the one `SOLVEPNP_IPPE_SQUARE` requires: origin at the marker's centre,
//! x to the right and y up as the marker is printed, z out of the printed face (towards a camera
//! that sees it). The corners are taken in ArUco's order: top-left, top-right, bottom-right,
//! bottom-left.

use crate::camera::CameraModel;
use crate::cv::{CvCamera, CvError};
use crate::error::{ensure_finite, VisionError};
use labflow_drivers::traits::MarkerDetection;
use nalgebra::{Isometry3, Point2, Point3, Translation3, UnitQuaternion, Vector2, Vector3};
use opencv::aruco::{self, PREDEFINED_DICTIONARY_NAME as D};
use opencv::core::{self, Mat, Point2d, Point2f, Point3d, Ptr, Vector};
use opencv::imgproc;
use opencv::prelude::*;

/// The dictionary names the language accepts, in the order OpenCV numbers them.
pub use labflow_drivers::traits::MARKER_DICTIONARIES as DICTIONARY_NAMES;

/// OpenCV's identifier for a dictionary name of the language (`4x4_50`, `apriltag_36h11`).
/// Matching ignores case and an optional `DICT_` prefix, so OpenCV's own spelling works too.
pub fn dictionary_id(name: &str) -> Result<D, VisionError> {
    let lower = name.trim().to_ascii_lowercase();
    let bare = lower.strip_prefix("dict_").unwrap_or(&lower);
    let bare = if bare == "aruco_original" { "original" } else { bare };
    let ids = [
        D::DICT_4X4_50,
        D::DICT_4X4_100,
        D::DICT_4X4_250,
        D::DICT_4X4_1000,
        D::DICT_5X5_50,
        D::DICT_5X5_100,
        D::DICT_5X5_250,
        D::DICT_5X5_1000,
        D::DICT_6X6_50,
        D::DICT_6X6_100,
        D::DICT_6X6_250,
        D::DICT_6X6_1000,
        D::DICT_7X7_50,
        D::DICT_7X7_100,
        D::DICT_7X7_250,
        D::DICT_7X7_1000,
        D::DICT_ARUCO_ORIGINAL,
        D::DICT_APRILTAG_16h5,
        D::DICT_APRILTAG_25h9,
        D::DICT_APRILTAG_36h10,
        D::DICT_APRILTAG_36h11,
    ];
    DICTIONARY_NAMES
        .iter()
        .zip(ids)
        .find(|(n, _)| **n == bare)
        .map(|(_, id)| id)
        .ok_or_else(|| VisionError::UnknownDictionary(name.to_string()))
}

/// One of OpenCV's predefined dictionaries.
pub struct Dictionary {
    name: String,
    inner: Ptr<aruco::Dictionary>,
    count: u32,
    bits: u32,
}

impl Dictionary {
    /// The dictionary with this name (see [`DICTIONARY_NAMES`]).
    pub fn new(name: &str) -> Result<Self, VisionError> {
        let id = dictionary_id(name)?;
        let inner = aruco::get_predefined_dictionary(id).map_err(VisionError::cv("loading a marker dictionary"))?;
        // Each row of the byte list is one marker, so the row count is the number of ids.
        let count = u32::try_from(inner.bytes_list().rows()).unwrap_or(0);
        let bits = u32::try_from(inner.marker_size()).unwrap_or(0);
        Ok(Dictionary { name: name.to_string(), inner, count, bits })
    }

    pub fn name(&self) -> &str {
        &self.name
    }

    /// How many markers (ids 0 to count - 1) the dictionary has.
    pub fn count(&self) -> u32 {
        self.count
    }

    /// The side of the marker's code in bits, without the one-bit black border.
    pub fn bits(&self) -> u32 {
        self.bits
    }

    pub(crate) fn raw(&self) -> &Ptr<aruco::Dictionary> {
        &self.inner
    }

    /// The marker image: black border and code, `side_px` pixels square, no white margin.
    pub fn draw(&self, id: u32, side_px: u32) -> Result<Mat, VisionError> {
        if id >= self.count {
            return Err(VisionError::MarkerIdOutOfRange { dictionary: self.name.clone(), id, count: self.count });
        }
        let cells = self.bits + 2;
        if side_px < cells {
            return Err(VisionError::InvalidArgument(format!("a marker of {cells} cells needs at least {cells} pixels, not {side_px}")));
        }
        let id = i32::try_from(id).map_err(|_| VisionError::InvalidArgument(format!("marker id {id} is too large")))?;
        let side = i32::try_from(side_px).map_err(|_| VisionError::InvalidArgument(format!("{side_px} pixels is too large")))?;
        let mut img = Mat::default();
        aruco::draw_marker(&self.inner, id, side, &mut img, 1).map_err(VisionError::cv("drawing a marker"))?;
        Ok(img)
    }
}

/// A marker found in an image: its id and corners in (distorted) image pixels.
#[derive(Clone, Debug, PartialEq)]
pub struct MarkerCorners {
    pub id: u32,
    /// Top-left, top-right, bottom-right, bottom-left as printed.
    pub corners: [Point2<f64>; 4],
}

/// The marker's corners in its own frame, in the order `SOLVEPNP_IPPE_SQUARE` requires.
pub fn marker_object_points(size_mm: f64) -> [Point3<f64>; 4] {
    let h = size_mm / 2.0;
    [Point3::new(-h, h, 0.0), Point3::new(h, h, 0.0), Point3::new(h, -h, 0.0), Point3::new(-h, -h, 0.0)]
}

/// Finds markers of one dictionary in images.
///
/// On frames of 1600 px or more across, markers are first looked for in a half-size copy (four
/// times less work: this is what keeps a 1920 × 1080 frame within a few milliseconds) and their
/// corners are then refined in the full-size frame, so the accuracy is that of the full
/// resolution. When the half-size copy shows no marker at all, the full frame is searched, so
/// small markers alone in view are still found.
pub struct MarkerDetector {
    dictionary: Dictionary,
    /// For the full-size search: sub-pixel corner refinement, which the pose accuracy (about
    /// 1 mm at 0.5 m for a 70 mm marker) needs.
    params: Ptr<aruco::DetectorParameters>,
    /// For the half-size search: no refinement, since it is redone at full size.
    coarse: Ptr<aruco::DetectorParameters>,
    downscale: bool,
}

/// Frames at least this wide (or tall) are searched at half size first.
const DOWNSCALE_FROM_PX: i32 = 1600;

impl MarkerDetector {
    pub fn new(dictionary: &str) -> Result<Self, VisionError> {
        let dictionary = Dictionary::new(dictionary)?;
        let mut params = aruco::DetectorParameters::create().map_err(VisionError::cv("creating marker detector parameters"))?;
        params.set_corner_refinement_method(aruco::CORNER_REFINE_SUBPIX);
        // The default stopping accuracy (0.1 px) leaves errors a millimetre-level pose notices.
        params.set_corner_refinement_min_accuracy(0.01);
        params.set_corner_refinement_max_iterations(50);
        let mut coarse = aruco::DetectorParameters::create().map_err(VisionError::cv("creating marker detector parameters"))?;
        // A sticker's white margin on a darker surface forms a second square one cell outside
        // the marker's black border. By default (0.05 of the perimeter) ArUco merges squares that
        // close and keeps the larger, which is the blank sticker edge: with a one-cell margin a
        // 6 × 6 marker is then never found. Half that distance keeps both, and only the real
        // border decodes.
        for p in [&mut params, &mut coarse] {
            p.set_min_marker_distance_rate(0.025);
        }
        // One thresholding window of 7 px at half size (14 px in the frame) instead of ArUco's
        // three (3, 13 and 23 px): a cell of a marker worth finding is at least that large, and it
        // halves the time of the half-size search (2.5 ms instead of 5 ms at 1920 × 1080). The
        // full-size fallback keeps all three.
        coarse.set_adaptive_thresh_win_size_min(7);
        coarse.set_adaptive_thresh_win_size_max(7);
        Ok(MarkerDetector { dictionary, params, coarse, downscale: true })
    }

    pub fn dictionary(&self) -> &Dictionary {
        &self.dictionary
    }

    /// Whether large frames are searched at half size first (the default).
    pub fn set_downscale(&mut self, on: bool) {
        self.downscale = on;
    }

    /// The markers in an 8-bit image (grey, BGR or BGRA), with corners in image pixels.
    pub fn detect(&self, image: &Mat) -> Result<Vec<MarkerCorners>, VisionError> {
        self.detect_in(image, None)
    }

    /// As `detect`, with the lens model used to fit the marker's edges as straight lines in
    /// undistorted coordinates (where they are straight).
    pub fn detect_undistorting(&self, image: &Mat, camera: &CameraModel) -> Result<Vec<MarkerCorners>, VisionError> {
        camera.validate()?;
        self.detect_in(image, Some(camera))
    }

    fn detect_in(&self, image: &Mat, camera: Option<&CameraModel>) -> Result<Vec<MarkerCorners>, VisionError> {
        let grey = crate::render::to_grey(image)?;
        let grey: &Mat = &grey;
        let mut found = Vec::new();
        if self.downscale && grey.cols().max(grey.rows()) >= DOWNSCALE_FROM_PX {
            let mut small = Mat::default();
            let size = core::Size::new(grey.cols() / 2, grey.rows() / 2);
            imgproc::resize(&grey, &mut small, size, 0.0, 0.0, imgproc::INTER_AREA).map_err(VisionError::cv("shrinking the frame"))?;
            found = self.detect_at(&small, &self.coarse)?;
            for m in found.iter_mut() {
                // Half-size pixel i averages full-size pixels 2i and 2i + 1, centred on 2i + 0.5.
                for c in m.corners.iter_mut() {
                    *c = Point2::new(2.0 * c.x + 0.5, 2.0 * c.y + 0.5);
                }
                m.corners = self.refine(grey, &m.corners)?;
            }
        }
        if found.is_empty() {
            found = self.detect_at(grey, &self.params)?;
        }
        let pixels = GreyPixels::new(grey)?;
        for m in found.iter_mut() {
            if let Some(better) = fit_edges(&pixels, camera, &m.corners, self.dictionary.bits() + 2) {
                m.corners = better;
            }
        }
        Ok(found)
    }

    fn detect_at(&self, grey: &Mat, params: &Ptr<aruco::DetectorParameters>) -> Result<Vec<MarkerCorners>, VisionError> {
        let mut corners: Vector<Vector<Point2f>> = Vector::new();
        let mut ids: Vector<i32> = Vector::new();
        let mut rejected: Vector<Vector<Point2f>> = Vector::new();
        aruco::detect_markers(grey, self.dictionary.raw(), &mut corners, &mut ids, params, &mut rejected)
            .map_err(VisionError::cv("detecting markers"))?;
        let mut out = Vec::with_capacity(ids.len());
        for (quad, id) in corners.iter().zip(ids.iter()) {
            if quad.len() != 4 {
                continue;
            }
            let c: Vec<Point2<f64>> = quad.iter().map(|p| Point2::new(f64::from(p.x), f64::from(p.y))).collect();
            let id = u32::try_from(id)
                .map_err(|_| VisionError::OpenCv { context: "detecting markers", message: format!("negative id {id}") })?;
            out.push(MarkerCorners { id, corners: [c[0], c[1], c[2], c[3]] });
        }
        out.sort_by_key(|m| m.id);
        Ok(out)
    }

    /// Sub-pixel corners in the full-size frame. The window stays within half a code cell so it
    /// sees only the black border's outer corner, not the code's cells behind it.
    fn refine(&self, grey: &Mat, corners: &[Point2<f64>; 4]) -> Result<[Point2<f64>; 4], VisionError> {
        let side = (0..4).map(|i| (corners[(i + 1) % 4] - corners[i]).norm()).sum::<f64>() / 4.0;
        let cell = side / f64::from(self.dictionary.bits() + 2);
        let half = ((cell * 0.5) as i32).clamp(2, 6);
        let (w, h) = (f64::from(grey.cols()), f64::from(grey.rows()));
        let margin = f64::from(half + 2);
        // cornerSubPix needs its whole window inside the image.
        if corners.iter().any(|p| p.x < margin || p.y < margin || p.x > w - margin || p.y > h - margin) {
            return Ok(*corners);
        }
        let mut pts: Vector<Point2f> = corners.iter().map(|p| Point2f::new(p.x as f32, p.y as f32)).collect();
        let criteria = core::TermCriteria::new(core::TermCriteria_COUNT + core::TermCriteria_EPS, 50, 0.001)
            .map_err(VisionError::cv("refining marker corners"))?;
        imgproc::corner_sub_pix(grey, &mut pts, core::Size::new(half, half), core::Size::new(-1, -1), criteria)
            .map_err(VisionError::cv("refining marker corners"))?;
        let mut out = *corners;
        for (o, p) in out.iter_mut().zip(pts.iter()) {
            *o = Point2::new(f64::from(p.x), f64::from(p.y));
        }
        Ok(out)
    }

    /// The markers in an image with the pose of each, for markers of side `size_mm`.
    pub fn detect_with_pose(&self, image: &Mat, camera: &CameraModel, size_mm: f64) -> Result<Vec<MarkerDetection>, VisionError> {
        check_marker_size(size_mm)?;
        camera.validate()?;
        self.detect_in(image, Some(camera))?.iter().map(|m| marker_pose(camera, m.id, &m.corners, size_mm)).collect()
    }
}

/// Read access to an 8-bit grey image with bilinear sampling.
pub(crate) struct GreyPixels<'a> {
    data: &'a [u8],
    width: usize,
    height: usize,
}

impl<'a> GreyPixels<'a> {
    pub(crate) fn new(grey: &'a Mat) -> Result<Self, VisionError> {
        if grey.typ() != core::CV_8UC1 || !grey.is_continuous() {
            return Err(VisionError::BadImage("expected a continuous one-channel 8-bit image".to_string()));
        }
        let data = grey.data_bytes().map_err(VisionError::cv("reading pixels"))?;
        Ok(GreyPixels { data, width: grey.cols() as usize, height: grey.rows() as usize })
    }

    /// The grey level at (x, y), interpolated between the four nearest pixel centres.
    pub(crate) fn sample(&self, x: f64, y: f64) -> Option<f64> {
        if !(x >= 0.0 && y >= 0.0) {
            return None;
        }
        let (x0, y0) = (x.floor() as usize, y.floor() as usize);
        if x0 + 1 >= self.width || y0 + 1 >= self.height {
            return None;
        }
        let (fx, fy) = (x - x0 as f64, y - y0 as f64);
        let at = |c: usize, r: usize| f64::from(self.data[r * self.width + c]);
        let top = at(x0, y0) * (1.0 - fx) + at(x0 + 1, y0) * fx;
        let bottom = at(x0, y0 + 1) * (1.0 - fx) + at(x0 + 1, y0 + 1) * fx;
        Some(top * (1.0 - fy) + bottom * fy)
    }
}

/// The corners as intersections of straight lines fitted to the four outer edges of the black
/// border. Each edge point is where the grey level crosses halfway between the border's black and
/// the margin's white along the edge normal, which a symmetric blur does not move; `cornerSubPix`
/// on a lone corner is pulled inwards by a few tenths of a pixel, more at the acute corners of a
/// tilted marker, which is a millimetre of depth at half a metre. With the lens model the edges
/// are fitted in undistorted coordinates, where they are straight. `None` when too few edge
/// points are clear, and the corners stay as they were.
fn fit_edges(pixels: &GreyPixels<'_>, camera: Option<&CameraModel>, corners: &[Point2<f64>; 4], cells: u32) -> Option<[Point2<f64>; 4]> {
    let centre = Point2::from(corners.iter().fold(Vector2::zeros(), |acc, c| acc + c.coords) / 4.0);
    let side = (0..4).map(|i| (corners[(i + 1) % 4] - corners[i]).norm()).sum::<f64>() / 4.0;
    let cell = side / f64::from(cells);
    // Search within the black border cell and the white margin cell next to it.
    let reach = (cell * 0.45).clamp(1.5, 8.0);
    let mut lines = Vec::with_capacity(4);
    for i in 0..4 {
        let (a, b) = (corners[i], corners[(i + 1) % 4]);
        let along = b - a;
        let mut normal = Vector2::new(along.y, -along.x).normalize();
        if normal.dot(&(a + along / 2.0 - centre)) < 0.0 {
            normal = -normal;
        }
        let count = ((along.norm() / 4.0) as usize).clamp(8, 30);
        let mut points = Vec::with_capacity(count);
        for k in 0..count {
            // Away from the corners, where the other edge would disturb the profile.
            let t = 0.15 + 0.7 * (k as f64 + 0.5) / count as f64;
            let p = a + along * t;
            if let Some(edge) = edge_crossing(pixels, &p, &normal, reach) {
                let edge = match camera {
                    Some(c) => c.undistort_pixel(&edge).ok()?,
                    None => edge,
                };
                points.push(edge);
            }
        }
        if points.len() < 6 {
            return None;
        }
        lines.push(fit_line(&points)?);
    }
    let mut out = [Point2::origin(); 4];
    for i in 0..4 {
        // Corner i joins the edge ending there (i - 1) and the edge starting there (i).
        let (p1, d1) = lines[(i + 3) % 4];
        let (p2, d2) = lines[i];
        let denom = d1.x * d2.y - d1.y * d2.x;
        if denom.abs() < 1e-6 {
            return None;
        }
        let t = ((p2 - p1).x * d2.y - (p2 - p1).y * d2.x) / denom;
        let undistorted = p1 + d1 * t;
        let corner = match camera {
            Some(c) => c.distort_pixel(&undistorted),
            None => undistorted,
        };
        // A corner that moved by more than half a cell was fitted to something else.
        if !(corner - corners[i]).norm().is_finite() || (corner - corners[i]).norm() > 0.5 * cell.max(2.0) {
            return None;
        }
        out[i] = corner;
    }
    Some(out)
}

/// Where the grey level along `normal` through `p` crosses halfway from dark (inside) to bright
/// (outside), if the profile shows a clear edge.
fn edge_crossing(pixels: &GreyPixels<'_>, p: &Point2<f64>, normal: &Vector2<f64>, reach: f64) -> Option<Point2<f64>> {
    // Half-pixel steps: the crossing is interpolated between samples of a bilinear image, which
    // is itself linear between pixel centres, so finer steps add work and no accuracy.
    const STEP: f64 = 0.5;
    let n = (2.0 * reach / STEP) as usize + 1;
    let mut profile = Vec::with_capacity(n);
    for k in 0..n {
        let s = -reach + STEP * k as f64;
        let q = p + normal * s;
        profile.push((s, pixels.sample(q.x, q.y)?));
    }
    let dark = (profile[0].1 + profile[1].1) / 2.0;
    let bright = (profile[n - 1].1 + profile[n - 2].1) / 2.0;
    // Less contrast than this is noise or a missing margin, not the border's edge.
    if bright - dark < 30.0 {
        return None;
    }
    let half = (dark + bright) / 2.0;
    let k = profile.windows(2).position(|w| w[0].1 < half && w[1].1 >= half)?;
    // Only one crossing: a second one means another edge inside the search range.
    if profile[k + 1..].windows(2).any(|w| w[0].1 >= half && w[1].1 < half) {
        return None;
    }
    let ((s0, v0), (s1, v1)) = (profile[k], profile[k + 1]);
    let s = s0 + (half - v0) / (v1 - v0) * (s1 - s0);
    Some(p + normal * s)
}

/// The total-least-squares line through points: a point on it and its unit direction.
fn fit_line(points: &[Point2<f64>]) -> Option<(Point2<f64>, Vector2<f64>)> {
    let n = points.len() as f64;
    let mean = points.iter().fold(Vector2::zeros(), |acc, p| acc + p.coords) / n;
    let (mut sxx, mut sxy, mut syy) = (0.0, 0.0, 0.0);
    for p in points {
        let d = p.coords - mean;
        sxx += d.x * d.x;
        sxy += d.x * d.y;
        syy += d.y * d.y;
    }
    // The direction of largest spread: the eigenvector of the scatter matrix's larger eigenvalue.
    let angle = 0.5 * (2.0 * sxy).atan2(sxx - syy);
    let dir = Vector2::new(angle.cos(), angle.sin());
    dir.iter().all(|v| v.is_finite()).then_some((Point2::from(mean), dir))
}

fn check_marker_size(size_mm: f64) -> Result<(), VisionError> {
    ensure_finite("the marker size", &[size_mm])?;
    if size_mm <= 0.0 {
        return Err(VisionError::InvalidArgument(format!("the marker size must be positive, not {size_mm} mm")));
    }
    Ok(())
}

/// The pose of the square marker `id` of side `size_mm` from its corners in (distorted) image
/// pixels, as the driver layer reports it (with the RMS distance between the detected corners and
/// those projected from the pose): `SOLVEPNP_IPPE_SQUARE`, then a Levenberg-Marquardt refinement of
/// the reprojection error, which IPPE does not minimise exactly.
pub fn marker_pose(camera: &CameraModel, id: u32, corners: &[Point2<f64>; 4], size_mm: f64) -> Result<MarkerDetection, VisionError> {
    check_marker_size(size_mm)?;
    let flat: Vec<f64> = corners.iter().flat_map(|c| [c.x, c.y]).collect();
    ensure_finite("a marker corner", &flat)?;
    let object = marker_object_points(size_mm);
    let object_cv: Vector<Point3d> = object.iter().map(|p| Point3d::new(p.x, p.y, p.z)).collect();
    let image_cv: Vector<Point2d> = corners.iter().map(|p| Point2d::new(p.x, p.y)).collect();
    let k = camera.cv_camera_matrix()?;
    let d = camera.cv_distortion()?;
    let mut rvec = Mat::default();
    let mut tvec = Mat::default();
    let found =
        opencv::calib3d::solve_pnp(&object_cv, &image_cv, &k, &d, &mut rvec, &mut tvec, false, opencv::calib3d::SOLVEPNP_IPPE_SQUARE)
            .map_err(VisionError::cv("estimating a marker pose"))?;
    if !found {
        return Err(VisionError::Degenerate("solvePnP found no pose for the marker corners".to_string()));
    }
    let criteria = core::TermCriteria::new(core::TermCriteria_COUNT + core::TermCriteria_EPS, 30, 1e-12)
        .map_err(VisionError::cv("setting refinement criteria"))?;
    opencv::calib3d::solve_pnp_refine_lm(&object_cv, &image_cv, &k, &d, &mut rvec, &mut tvec, criteria)
        .map_err(VisionError::cv("refining a marker pose"))?;
    let pose = isometry_from_rvec_tvec(&rvec, &tvec)?;
    let reprojection_error = rms_reprojection(camera, &pose, &object, corners)?;
    Ok(MarkerDetection { id, camera_from_marker: pose, reprojection_error: labflow_drivers::units::Pixels::new(reprojection_error) })
}

/// The RMS distance (px) between `observed` and the projection of `object` seen from `pose`.
pub(crate) fn rms_reprojection(
    camera: &CameraModel,
    camera_from_object: &Isometry3<f64>,
    object: &[Point3<f64>],
    observed: &[Point2<f64>],
) -> Result<f64, VisionError> {
    let mut sum = 0.0;
    for (p, o) in object.iter().zip(observed) {
        let projected = camera.project(&(camera_from_object * p))?;
        sum += (projected - o).norm_squared();
    }
    Ok((sum / object.len().max(1) as f64).sqrt())
}

/// An isometry from OpenCV's rotation vector and translation (3 × 1 CV_64F each).
pub(crate) fn isometry_from_rvec_tvec(rvec: &Mat, tvec: &Mat) -> Result<Isometry3<f64>, VisionError> {
    let r = vec3_from_mat(rvec)?;
    let t = vec3_from_mat(tvec)?;
    ensure_finite("an estimated pose", &[r.x, r.y, r.z, t.x, t.y, t.z])?;
    Ok(Isometry3::from_parts(Translation3::from(t), UnitQuaternion::from_scaled_axis(r)))
}

/// A 3-vector from a Mat with three elements, whatever its shape or float depth.
pub(crate) fn vec3_from_mat(m: &Mat) -> Result<Vector3<f64>, VisionError> {
    let mut as_f64 = Mat::default();
    m.convert_to(&mut as_f64, core::CV_64F, 1.0, 0.0).map_err(VisionError::cv("reading a vector"))?;
    let flat = as_f64.reshape(1, 1).map_err(VisionError::cv("reading a vector"))?;
    let data = flat.data_typed::<f64>().map_err(VisionError::cv("reading a vector"))?;
    if data.len() != 3 {
        return Err(VisionError::OpenCv { context: "reading a vector", message: format!("expected 3 values, got {}", data.len()) });
    }
    Ok(Vector3::new(data[0], data[1], data[2]))
}
