//! What OpenCV adds to the plain types of `labflow-optics`: its errors as `VisionError`s, and a
//! camera model as OpenCV's matrices.

use crate::camera::CameraModel;
use crate::error::VisionError;
use opencv::core::{Mat, MatTraitConst, Size};

/// Wraps an OpenCV error with what was being done when it happened: `VisionError::cv("...")`.
pub(crate) trait CvError {
    fn cv(context: &'static str) -> impl FnOnce(opencv::Error) -> VisionError;
}

impl CvError for VisionError {
    fn cv(context: &'static str) -> impl FnOnce(opencv::Error) -> VisionError {
        move |e| VisionError::OpenCv { context, message: e.message }
    }
}

/// A camera model as OpenCV takes it.
pub trait CvCamera {
    /// The image size as OpenCV's `Size`.
    fn size(&self) -> Size;
    /// K as a CV_64F Mat for OpenCV calls.
    fn cv_camera_matrix(&self) -> Result<Mat, VisionError>;
    /// The distortion coefficients as a 1 × 5 CV_64F Mat for OpenCV calls.
    fn cv_distortion(&self) -> Result<Mat, VisionError>;
    /// The image as an ideal pinhole camera with the same K would have seen it.
    fn undistort_image(&self, image: &Mat) -> Result<Mat, VisionError>;
}

impl CvCamera for CameraModel {
    fn size(&self) -> Size {
        // `validate` bounds both dimensions by i32::MAX; saturate for unvalidated models.
        Size::new(i32::try_from(self.width).unwrap_or(i32::MAX), i32::try_from(self.height).unwrap_or(i32::MAX))
    }

    fn cv_camera_matrix(&self) -> Result<Mat, VisionError> {
        let k = [[self.fx, 0.0, self.cx], [0.0, self.fy, self.cy], [0.0, 0.0, 1.0]];
        Mat::from_slice_2d(&k).map_err(VisionError::cv("building the camera matrix"))
    }

    fn cv_distortion(&self) -> Result<Mat, VisionError> {
        Mat::from_slice_2d(&[self.distortion()]).map_err(VisionError::cv("building the distortion coefficients"))
    }

    fn undistort_image(&self, image: &Mat) -> Result<Mat, VisionError> {
        self.validate()?;
        if image.empty() {
            return Err(VisionError::EmptyImage);
        }
        let k = self.cv_camera_matrix()?;
        let d = self.cv_distortion()?;
        let mut out = Mat::default();
        opencv::calib3d::undistort(image, &mut out, &k, &d, &k).map_err(VisionError::cv("undistorting an image"))?;
        Ok(out)
    }
}
