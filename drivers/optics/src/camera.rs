//! The pinhole camera with OpenCV's five-coefficient ("plumb bob") lens distortion, its
//! calibration file, projection and undistortion.
//!
//! Pixel coordinates follow OpenCV: the origin is the centre of the top-left pixel, u grows to the
//! right and v downwards. Camera-frame points are in millimetres in the optical frame (z forward,
//! x right, y down).

use crate::error::{ensure_finite, VisionError};
use nalgebra::{Matrix2, Matrix3, Point2, Point3, Unit, Vector2, Vector3};
use serde::{Deserialize, Serialize};
use std::fmt::Write as _;
use std::path::Path;

/// Intrinsics and distortion of one camera at one resolution.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct CameraModel {
    pub width: u32,
    pub height: u32,
    /// Focal lengths in pixels.
    pub fx: f64,
    pub fy: f64,
    /// Principal point in pixels.
    pub cx: f64,
    pub cy: f64,
    /// Radial distortion coefficients.
    pub k1: f64,
    pub k2: f64,
    /// Tangential distortion coefficients.
    pub p1: f64,
    pub p2: f64,
    /// Sixth-order radial coefficient.
    pub k3: f64,
}

/// How a calibration was obtained, kept in the file so a later reader can judge its quality.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct CalibrationInfo {
    /// RMS reprojection error over all corners used, pixels.
    pub rms_px: f64,
    /// Number of views that contributed.
    pub views: usize,
}

/// The most Newton iterations an undistortion may take. Real lenses converge in well under ten;
/// the limit only stops the loop for coefficients that do not describe an invertible lens there.
const UNDISTORT_MAX_ITERATIONS: usize = 50;

/// Convergence threshold in normalized image coordinates (about 1e-9 px for fx = 1000), far below
/// any error that matters, but above the round-off of the distortion polynomial.
const UNDISTORT_TOLERANCE: f64 = 1e-12;

impl CameraModel {
    /// A camera without distortion.
    pub fn pinhole(width: u32, height: u32, fx: f64, fy: f64, cx: f64, cy: f64) -> Self {
        CameraModel { width, height, fx, fy, cx, cy, k1: 0.0, k2: 0.0, p1: 0.0, p2: 0.0, k3: 0.0 }
    }

    /// Checks that the numbers can describe a camera, so later computations cannot divide by
    /// zero or propagate NaN.
    pub fn validate(&self) -> Result<(), VisionError> {
        if self.width == 0 || self.height == 0 {
            return Err(VisionError::InvalidCamera(format!("the image size {}x{} has no pixels", self.width, self.height)));
        }
        if self.width > i32::MAX as u32 || self.height > i32::MAX as u32 {
            return Err(VisionError::InvalidCamera(format!("the image size {}x{} is too large", self.width, self.height)));
        }
        let all = [self.fx, self.fy, self.cx, self.cy, self.k1, self.k2, self.p1, self.p2, self.k3];
        if !all.iter().all(|v| v.is_finite()) {
            return Err(VisionError::InvalidCamera("every intrinsic and distortion coefficient must be finite".to_string()));
        }
        if self.fx <= 0.0 || self.fy <= 0.0 {
            return Err(VisionError::InvalidCamera(format!("focal lengths must be positive, not fx = {}, fy = {}", self.fx, self.fy)));
        }
        Ok(())
    }

    /// The 3 × 3 camera matrix K.
    pub fn camera_matrix(&self) -> Matrix3<f64> {
        Matrix3::new(self.fx, 0.0, self.cx, 0.0, self.fy, self.cy, 0.0, 0.0, 1.0)
    }

    /// The distortion coefficients in OpenCV's order (k1, k2, p1, p2, k3).
    pub fn distortion(&self) -> [f64; 5] {
        [self.k1, self.k2, self.p1, self.p2, self.k3]
    }

    /// Whether any distortion coefficient is non-zero.
    pub fn has_distortion(&self) -> bool {
        self.distortion().iter().any(|&c| c != 0.0)
    }

    /// Applies the lens distortion to a normalized image point (x/z, y/z).
    pub fn distort_normalized(&self, p: &Point2<f64>) -> Point2<f64> {
        let (x, y) = (p.x, p.y);
        let r2 = x * x + y * y;
        let radial = 1.0 + r2 * (self.k1 + r2 * (self.k2 + r2 * self.k3));
        Point2::new(
            x * radial + 2.0 * self.p1 * x * y + self.p2 * (r2 + 2.0 * x * x),
            y * radial + self.p1 * (r2 + 2.0 * y * y) + 2.0 * self.p2 * x * y,
        )
    }

    /// The Jacobian of `distort_normalized` at `p`.
    fn distortion_jacobian(&self, p: &Point2<f64>) -> Matrix2<f64> {
        let (x, y) = (p.x, p.y);
        let r2 = x * x + y * y;
        let radial = 1.0 + r2 * (self.k1 + r2 * (self.k2 + r2 * self.k3));
        let d_radial = self.k1 + r2 * (2.0 * self.k2 + 3.0 * self.k3 * r2);
        let xy = 2.0 * x * y * d_radial + 2.0 * self.p1 * x + 2.0 * self.p2 * y;
        Matrix2::new(
            radial + 2.0 * x * x * d_radial + 2.0 * self.p1 * y + 6.0 * self.p2 * x,
            xy,
            xy,
            radial + 2.0 * y * y * d_radial + 6.0 * self.p1 * y + 2.0 * self.p2 * x,
        )
    }

    /// Pixel coordinates of a normalized point without applying distortion.
    pub fn normalized_to_pixel(&self, p: &Point2<f64>) -> Point2<f64> {
        Point2::new(self.fx * p.x + self.cx, self.fy * p.y + self.cy)
    }

    /// Normalized coordinates of a pixel without removing distortion.
    pub fn pixel_to_normalized(&self, p: &Point2<f64>) -> Point2<f64> {
        Point2::new((p.x - self.cx) / self.fx, (p.y - self.cy) / self.fy)
    }

    /// Projects a point in the camera frame (mm) to distorted pixel coordinates, as the camera
    /// would see it.
    pub fn project(&self, p: &Point3<f64>) -> Result<Point2<f64>, VisionError> {
        ensure_finite("the point to project", &[p.x, p.y, p.z])?;
        if p.z <= 0.0 {
            return Err(VisionError::Projection(format!("the point ({}, {}, {}) mm is not in front of the camera", p.x, p.y, p.z)));
        }
        let normalized = Point2::new(p.x / p.z, p.y / p.z);
        Ok(self.normalized_to_pixel(&self.distort_normalized(&normalized)))
    }

    /// Projects a point in the camera frame (mm) to undistorted pixel coordinates (the ideal
    /// pinhole image).
    pub fn project_undistorted(&self, p: &Point3<f64>) -> Result<Point2<f64>, VisionError> {
        ensure_finite("the point to project", &[p.x, p.y, p.z])?;
        if p.z <= 0.0 {
            return Err(VisionError::Projection(format!("the point ({}, {}, {}) mm is not in front of the camera", p.x, p.y, p.z)));
        }
        Ok(self.normalized_to_pixel(&Point2::new(p.x / p.z, p.y / p.z)))
    }

    /// Removes the distortion from a distorted normalized point, starting Newton's method at
    /// `guess`. Rendering calls this with the neighbouring pixel's answer, which halves the work.
    pub fn undistort_normalized_from(&self, distorted: &Point2<f64>, guess: &Point2<f64>) -> Option<Point2<f64>> {
        let target = distorted.coords;
        let mut x = guess.coords;
        for _ in 0..UNDISTORT_MAX_ITERATIONS {
            let p = Point2::from(x);
            let residual: Vector2<f64> = target - self.distort_normalized(&p).coords;
            if residual.amax() < UNDISTORT_TOLERANCE {
                // A solution where the Jacobian is not positive definite lies beyond the radius at
                // which the distortion folds back on itself: not a point a real lens images there.
                return (self.distortion_jacobian(&p).determinant() > 0.0).then_some(p);
            }
            // The 2 × 2 system is solved in closed form: this runs for every pixel of a
            // rendered frame's lens map, where a general solver would dominate the cost.
            let j = self.distortion_jacobian(&p);
            let det = j[(0, 0)] * j[(1, 1)] - j[(0, 1)] * j[(1, 0)];
            if det.abs() < 1e-300 {
                return None;
            }
            x.x += (j[(1, 1)] * residual.x - j[(0, 1)] * residual.y) / det;
            x.y += (j[(0, 0)] * residual.y - j[(1, 0)] * residual.x) / det;
            if !x.iter().all(|v| v.is_finite()) {
                return None;
            }
        }
        None
    }

    /// The distorted pixel (as the camera sees it) of an undistorted pixel.
    pub fn distort_pixel(&self, undistorted: &Point2<f64>) -> Point2<f64> {
        self.normalized_to_pixel(&self.distort_normalized(&self.pixel_to_normalized(undistorted)))
    }

    /// The undistorted normalized coordinates (x/z, y/z) of the ray through a distorted pixel.
    pub fn undistort_normalized(&self, pixel: &Point2<f64>) -> Result<Point2<f64>, VisionError> {
        ensure_finite("the pixel to undistort", &[pixel.x, pixel.y])?;
        let distorted = self.pixel_to_normalized(pixel);
        if !self.has_distortion() {
            return Ok(distorted);
        }
        self.undistort_normalized_from(&distorted, &distorted)
            .ok_or_else(|| VisionError::Projection(format!("the lens model cannot be inverted at pixel ({}, {})", pixel.x, pixel.y)))
    }

    /// The undistorted pixel (ideal pinhole image, same K) of a distorted pixel.
    pub fn undistort_pixel(&self, pixel: &Point2<f64>) -> Result<Point2<f64>, VisionError> {
        Ok(self.normalized_to_pixel(&self.undistort_normalized(pixel)?))
    }

    /// The unit ray in the camera frame through a distorted pixel.
    pub fn ray(&self, pixel: &Point2<f64>) -> Result<Unit<Vector3<f64>>, VisionError> {
        let n = self.undistort_normalized(pixel)?;
        Ok(Unit::new_normalize(Vector3::new(n.x, n.y, 1.0)))
    }

    /// The calibration file text (see `to_toml_with`).
    pub fn to_toml(&self) -> Result<String, VisionError> {
        self.to_toml_with(None)
    }

    /// The calibration file text, optionally with how the calibration was obtained.
    ///
    /// Every number is written in Rust's shortest round-trip form (at most 17 significant
    /// digits), so reading the file back gives bit-identical values.
    pub fn to_toml_with(&self, info: Option<&CalibrationInfo>) -> Result<String, VisionError> {
        self.validate()?;
        let mut s = String::new();
        // Writing into a String cannot fail; the results are ignored for that reason.
        let _ = writeln!(s, "# Camera calibration: OpenCV pinhole model with k1, k2, p1, p2, k3 distortion.");
        let _ = writeln!(s, "# Pixels: origin at the centre of the top-left pixel, u right, v down.");
        let _ = writeln!(s);
        let _ = writeln!(s, "[camera]");
        let _ = writeln!(s, "width = {}", self.width);
        let _ = writeln!(s, "height = {}", self.height);
        let _ = writeln!(s);
        let _ = writeln!(s, "[intrinsics]");
        for (name, v) in [("fx", self.fx), ("fy", self.fy), ("cx", self.cx), ("cy", self.cy)] {
            let _ = writeln!(s, "{name} = {}", toml_float(v));
        }
        let _ = writeln!(s);
        let _ = writeln!(s, "[distortion]");
        for (name, v) in [("k1", self.k1), ("k2", self.k2), ("p1", self.p1), ("p2", self.p2), ("k3", self.k3)] {
            let _ = writeln!(s, "{name} = {}", toml_float(v));
        }
        if let Some(info) = info {
            ensure_finite("the calibration RMS", &[info.rms_px])?;
            let _ = writeln!(s);
            let _ = writeln!(s, "[calibration]");
            let _ = writeln!(s, "rms_px = {}", toml_float(info.rms_px));
            let _ = writeln!(s, "views = {}", info.views);
        }
        Ok(s)
    }

    /// Reads a calibration file's text.
    pub fn from_toml(text: &str) -> Result<Self, VisionError> {
        Self::from_toml_with_info(text).map(|(model, _)| model)
    }

    /// Reads a calibration file's text with its optional `[calibration]` section.
    pub fn from_toml_with_info(text: &str) -> Result<(Self, Option<CalibrationInfo>), VisionError> {
        let file: CalibrationFile =
            toml::from_str(text).map_err(|e| VisionError::Parse { what: "camera calibration".to_string(), message: e.to_string() })?;
        let model = CameraModel {
            width: file.camera.width,
            height: file.camera.height,
            fx: file.intrinsics.fx,
            fy: file.intrinsics.fy,
            cx: file.intrinsics.cx,
            cy: file.intrinsics.cy,
            k1: file.distortion.k1,
            k2: file.distortion.k2,
            p1: file.distortion.p1,
            p2: file.distortion.p2,
            k3: file.distortion.k3,
        };
        model.validate()?;
        let info = file.calibration.map(|c| CalibrationInfo { rms_px: c.rms_px, views: c.views });
        Ok((model, info))
    }

    /// Loads a calibration file.
    pub fn load(path: impl AsRef<Path>) -> Result<Self, VisionError> {
        let path = path.as_ref();
        let text = std::fs::read_to_string(path).map_err(VisionError::io(path))?;
        Self::from_toml(&text).map_err(|e| with_path(e, path))
    }

    /// Saves the calibration file.
    pub fn save(&self, path: impl AsRef<Path>) -> Result<(), VisionError> {
        self.save_with(path, None)
    }

    /// Saves the calibration file with how the calibration was obtained.
    pub fn save_with(&self, path: impl AsRef<Path>, info: Option<&CalibrationInfo>) -> Result<(), VisionError> {
        let path = path.as_ref();
        let text = self.to_toml_with(info)?;
        std::fs::write(path, text).map_err(VisionError::io(path))
    }
}

/// Names the file in a parse error so the operator knows which one is wrong.
pub fn with_path(e: VisionError, path: &Path) -> VisionError {
    match e {
        VisionError::Parse { what, message } => VisionError::Parse { what: format!("{} ({what})", path.display()), message },
        VisionError::InvalidCamera(m) => VisionError::InvalidCamera(format!("{}: {m}", path.display())),
        other => other,
    }
}

/// A finite f64 as a TOML float that reads back bit-identically. Rust's `Debug` form is the
/// shortest string that round-trips, always has a `.` or an exponent (so TOML reads a float, not
/// an integer), and uses only syntax TOML accepts (`1e-7`, `-0.0`).
pub fn toml_float(v: f64) -> String {
    format!("{v:?}")
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct CalibrationFile {
    camera: CameraSection,
    intrinsics: IntrinsicsSection,
    distortion: DistortionSection,
    calibration: Option<CalibrationSection>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct CameraSection {
    width: u32,
    height: u32,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct IntrinsicsSection {
    fx: f64,
    fy: f64,
    cx: f64,
    cy: f64,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct DistortionSection {
    k1: f64,
    k2: f64,
    p1: f64,
    p2: f64,
    k3: f64,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct CalibrationSection {
    rms_px: f64,
    views: usize,
}
