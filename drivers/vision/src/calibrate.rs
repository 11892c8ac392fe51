//! Intrinsic calibration from views of a printed chessboard (OpenCV's `calibrateCamera`).

use crate::camera::{CalibrationInfo, CameraModel};
use crate::cv::CvError;
use crate::error::{ensure_finite, VisionError};
use crate::markers::isometry_from_rvec_tvec;
use nalgebra::{Point2, Point3};
use opencv::calib3d;
use opencv::core::{self, Mat, Point2f, Point3f, Size, TermCriteria, Vector};
use opencv::imgproc;
use opencv::prelude::*;
use std::path::Path;

/// The board: inner corners (where four squares meet) across and down, and the printed square.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ChessboardSpec {
    pub inner_cols: u32,
    pub inner_rows: u32,
    pub square_mm: f64,
}

impl Default for ChessboardSpec {
    /// OpenCV's sample board: 9 × 6 inner corners, 25 mm squares.
    fn default() -> Self {
        ChessboardSpec { inner_cols: 9, inner_rows: 6, square_mm: 25.0 }
    }
}

impl ChessboardSpec {
    fn validate(&self) -> Result<(), VisionError> {
        ensure_finite("the square size", &[self.square_mm])?;
        if self.square_mm <= 0.0 {
            return Err(VisionError::InvalidArgument(format!("the square size must be positive, not {} mm", self.square_mm)));
        }
        // OpenCV's detector needs more than two inner corners each way.
        if self.inner_cols < 3 || self.inner_rows < 3 || self.inner_cols > 200 || self.inner_rows > 200 {
            return Err(VisionError::InvalidArgument(format!(
                "a chessboard to calibrate with needs 3 to 200 inner corners each way, not {} × {}",
                self.inner_cols, self.inner_rows
            )));
        }
        Ok(())
    }

    fn pattern(&self) -> Size {
        // `validate` bounds both counts by 200.
        Size::new(self.inner_cols as i32, self.inner_rows as i32)
    }

    /// The inner corners on the board (z = 0), row by row as `findChessboardCorners` returns them.
    pub fn object_points(&self) -> Vec<Point3<f64>> {
        (0..self.inner_rows)
            .flat_map(|r| (0..self.inner_cols).map(move |c| (c, r)))
            .map(|(c, r)| Point3::new(f64::from(c) * self.square_mm, f64::from(r) * self.square_mm, 0.0))
            .collect()
    }
}

/// What to calibrate and when to give up.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct CalibrationOptions {
    pub board: ChessboardSpec,
    /// Fewer views with the board found than this is an error. Three is the least that fixes
    /// focal lengths, principal point and distortion; ten or more at varied tilts give good ones.
    pub min_views: usize,
    /// Keep k3 at zero. Ordinary lenses do not need it, and with few views it overfits and
    /// makes the model wrong in the image corners; wide-angle lenses may need it free.
    pub fix_k3: bool,
}

impl Default for CalibrationOptions {
    fn default() -> Self {
        CalibrationOptions { board: ChessboardSpec::default(), min_views: 3, fix_k3: true }
    }
}

/// The result of a calibration.
#[derive(Clone, Debug, PartialEq)]
pub struct Calibration {
    pub model: CameraModel,
    /// RMS reprojection error over all corners of all views used, pixels.
    pub rms_px: f64,
    /// Whether the board was found in each image, in order.
    pub found: Vec<bool>,
    /// RMS reprojection error of each view used, pixels, in the order of the images.
    pub per_view_rms_px: Vec<f64>,
}

impl Calibration {
    pub fn views_used(&self) -> usize {
        self.found.iter().filter(|f| **f).count()
    }

    pub fn info(&self) -> CalibrationInfo {
        CalibrationInfo { rms_px: self.rms_px, views: self.views_used() }
    }

    /// Writes the calibration file with its quality.
    pub fn save(&self, path: impl AsRef<Path>) -> Result<(), VisionError> {
        self.model.save_with(path, Some(&self.info()))
    }
}

/// The board's inner corners in an 8-bit image, refined to sub-pixel accuracy, or `None` when the
/// whole board is not visible.
pub fn find_chessboard(image: &Mat, board: &ChessboardSpec) -> Result<Option<Vec<Point2<f64>>>, VisionError> {
    board.validate()?;
    let grey = crate::render::to_grey(image)?;
    let grey: &Mat = &grey;
    let mut corners: Vector<Point2f> = Vector::new();
    // The sector-based detector takes about half a second per 1920 × 1080 view whatever the
    // image holds. The classic `findChessboardCorners` is faster when the board is there, but
    // on a noisy view of a board of other dimensions than asked for it was measured taking over
    // five minutes, which an operator with a mistyped board size must not meet.
    let flags = calib3d::CALIB_CB_NORMALIZE_IMAGE;
    let found = calib3d::find_chessboard_corners_sb(&grey, board.pattern(), &mut corners, flags)
        .map_err(VisionError::cv("finding a chessboard"))?;
    if !found || corners.len() != (board.inner_cols * board.inner_rows) as usize {
        return Ok(None);
    }
    // The refinement window must stay inside the squares next to each corner, or it would lock
    // on to a neighbouring corner; a third of the smallest corner spacing does.
    let pts: Vec<Point2f> = corners.to_vec();
    let cols = board.inner_cols as usize;
    let spacing = pts
        .iter()
        .enumerate()
        .filter(|(i, _)| (i + 1) % cols != 0)
        .map(|(i, p)| ((pts[i + 1].x - p.x).powi(2) + (pts[i + 1].y - p.y).powi(2)).sqrt())
        .fold(f32::INFINITY, f32::min);
    let half = ((spacing / 3.0).floor() as i32).clamp(2, 11);
    let criteria =
        TermCriteria::new(core::TermCriteria_COUNT + core::TermCriteria_EPS, 50, 1e-4).map_err(VisionError::cv("refining corners"))?;
    // The sector-based corners are good to about a fifth of a pixel; cornerSubPix on the saddle
    // points brings a calibration's RMS from 0.17 to 0.03 px on rendered views.
    imgproc::corner_sub_pix(&grey, &mut corners, Size::new(half, half), Size::new(-1, -1), criteria)
        .map_err(VisionError::cv("refining chessboard corners"))?;
    Ok(Some(corners.iter().map(|p| Point2::new(f64::from(p.x), f64::from(p.y))).collect()))
}

/// Calibrates from images of the board (all the same size).
pub fn calibrate(images: &[Mat], options: &CalibrationOptions) -> Result<Calibration, VisionError> {
    options.board.validate()?;
    let first = images.first().ok_or(VisionError::TooFewViews { needed: options.min_views.max(1), found: 0, total: 0 })?;
    let size = first.size().map_err(VisionError::cv("reading an image size"))?;
    let mut views = Vec::with_capacity(images.len());
    for (i, image) in images.iter().enumerate() {
        let s = image.size().map_err(VisionError::cv("reading an image size"))?;
        if s != size {
            return Err(VisionError::BadImage(format!(
                "image {} is {}×{}, but the first is {}×{}: calibrate one resolution at a time",
                i + 1,
                s.width,
                s.height,
                size.width,
                size.height
            )));
        }
        views.push(find_chessboard(image, &options.board)?);
    }
    calibrate_from_corners(&views, size, options)
}

/// Calibrates from image files (any format OpenCV reads).
pub fn calibrate_files<P: AsRef<Path>>(paths: &[P], options: &CalibrationOptions) -> Result<Calibration, VisionError> {
    let images = paths.iter().map(|p| read_image(p.as_ref())).collect::<Result<Vec<_>, _>>()?;
    calibrate(&images, options)
}

/// Reads an image file, as an error when it is missing or not an image OpenCV can decode.
pub fn read_image(path: &Path) -> Result<Mat, VisionError> {
    if !path.is_file() {
        return Err(VisionError::Io { path: path.to_path_buf(), message: "no such file".to_string() });
    }
    let image = opencv::imgcodecs::imread(path, opencv::imgcodecs::IMREAD_UNCHANGED).map_err(VisionError::cv("reading an image"))?;
    if image.empty() {
        return Err(VisionError::Io { path: path.to_path_buf(), message: "not an image OpenCV can read".to_string() });
    }
    Ok(image)
}

/// Calibrates from corners already found, one entry per image (`None` where the board was not
/// found), for an image of `size`.
pub fn calibrate_from_corners(
    views: &[Option<Vec<Point2<f64>>>],
    size: Size,
    options: &CalibrationOptions,
) -> Result<Calibration, VisionError> {
    options.board.validate()?;
    let board = &options.board;
    let expected = (board.inner_cols * board.inner_rows) as usize;
    let found: Vec<bool> = views.iter().map(|v| v.as_ref().is_some_and(|c| c.len() == expected)).collect();
    let used = found.iter().filter(|f| **f).count();
    let needed = options.min_views.max(1);
    if used < needed {
        return Err(VisionError::TooFewViews { needed, found: used, total: views.len() });
    }
    if size.width <= 0 || size.height <= 0 {
        return Err(VisionError::EmptyImage);
    }
    let object = board.object_points();
    let object_cv: Vector<Point3f> = object.iter().map(|p| Point3f::new(p.x as f32, p.y as f32, p.z as f32)).collect();
    let mut object_points: Vector<Vector<Point3f>> = Vector::new();
    let mut image_points: Vector<Vector<Point2f>> = Vector::new();
    let mut used_corners = Vec::new();
    for corners in views.iter().zip(&found).filter(|(_, f)| **f).filter_map(|(v, _)| v.as_ref()) {
        let flat: Vec<f64> = corners.iter().flat_map(|p| [p.x, p.y]).collect();
        ensure_finite("a chessboard corner", &flat)?;
        object_points.push(object_cv.clone());
        image_points.push(corners.iter().map(|p| Point2f::new(p.x as f32, p.y as f32)).collect());
        used_corners.push(corners);
    }
    let mut k = Mat::default();
    let mut d = Mat::default();
    let mut rvecs: Vector<Mat> = Vector::new();
    let mut tvecs: Vector<Mat> = Vector::new();
    let flags = if options.fix_k3 { calib3d::CALIB_FIX_K3 } else { 0 };
    let criteria =
        TermCriteria::new(core::TermCriteria_COUNT + core::TermCriteria_EPS, 100, f64::EPSILON).map_err(VisionError::cv("calibrating"))?;
    let rms = calib3d::calibrate_camera(&object_points, &image_points, size, &mut k, &mut d, &mut rvecs, &mut tvecs, flags, criteria)
        .map_err(VisionError::cv("calibrating the camera"))?;
    let kv = read_f64s(&k)?;
    let dv = read_f64s(&d)?;
    if kv.len() != 9 || dv.len() < 5 {
        return Err(VisionError::OpenCv { context: "calibrating the camera", message: "unexpected result shape".to_string() });
    }
    let model = CameraModel {
        width: size.width as u32,
        height: size.height as u32,
        fx: kv[0],
        fy: kv[4],
        cx: kv[2],
        cy: kv[5],
        k1: dv[0],
        k2: dv[1],
        p1: dv[2],
        p2: dv[3],
        k3: dv[4],
    };
    model.validate().map_err(|e| VisionError::Degenerate(format!("the calibration did not converge to a usable camera: {e}")))?;
    ensure_finite("the calibration RMS", &[rms])?;
    let mut per_view_rms_px = Vec::with_capacity(used_corners.len());
    for (i, corners) in used_corners.iter().enumerate() {
        let rv = rvecs.get(i).map_err(VisionError::cv("reading view poses"))?;
        let tv = tvecs.get(i).map_err(VisionError::cv("reading view poses"))?;
        let pose = isometry_from_rvec_tvec(&rv, &tv)?;
        per_view_rms_px.push(crate::markers::rms_reprojection(&model, &pose, &object, corners)?);
    }
    Ok(Calibration { model, rms_px: rms, found, per_view_rms_px })
}

fn read_f64s(m: &Mat) -> Result<Vec<f64>, VisionError> {
    let mut as_f64 = Mat::default();
    m.convert_to(&mut as_f64, core::CV_64F, 1.0, 0.0).map_err(VisionError::cv("reading a result"))?;
    let flat = as_f64.reshape(1, 1).map_err(VisionError::cv("reading a result"))?;
    Ok(flat.data_typed::<f64>().map_err(VisionError::cv("reading a result"))?.to_vec())
}
