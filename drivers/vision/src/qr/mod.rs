//! Finding and decoding every QR code in a frame. This module is the pipeline ([`QrReader`]);
//! `qr/locate.rs` finds where codes are (finder patterns → quadrilaterals, with their corners
//! refined in `qr/locate/refine.rs`, and OpenCV's `detectMulti`), and `qr/decode.rs` reads the
//! code inside each quadrilateral (rectified, then WeChat) and, as the last resort, a whole frame.
//!
//! What OpenCV 4.6 (Debian's build) offers did not meet the pipeline's needs as such, so the
//! pieces are combined differently from a single `detectAndDecodeMulti` call:
//!
//! - Debian builds OpenCV without the quirc library, so `QRCodeDetector` can locate codes but not
//!   decode them ("Library QUIRC is not linked"); `detectMulti` also takes 40 to 75 ms on a
//!   1920 × 1080 frame and misses small codes.
//! - The WeChat detector decodes reliably, but without its CNN model files it reads one code per
//!   call and reports the whole input as the code's corners.
//!
//! So the first pass locates codes itself, the way QR readers do: finder patterns (the three
//! nested squares) are nested contours of a locally thresholded image, three of them form a
//! code, and the outer corners of the finders, refined to sub-pixel accuracy, give the code's
//! corners. Each code is then rectified into a small image of its own and decoded there by WeChat
//! (and by OpenCV's decoder when the build has one). Only when that pass decodes nothing do the
//! fallbacks run: OpenCV's `detectMulti` for locating (40 to 130 ms), then, if the frame shows a
//! finder pattern or an unreadable code, WeChat on the whole frame (whose text is kept even when
//! its position is unknown; it is kept off frames without such evidence because on a noisy empty
//! frame it was measured taking six seconds). Optionally, when decoding still fails, the
//! frame goes through the edge-preserving `detailEnhance` and everything runs again; that costs
//! a large fraction of a second at 1920 × 1080, so it is off by default and never runs on frames
//! that decode.

use crate::camera::CameraModel;
use crate::cv::CvError;
use crate::error::VisionError;
use crate::render::to_grey;
use decode::Decoder;
use nalgebra::{Point2, Vector2};
use opencv::core::{self, Mat};
use opencv::imgproc;
use opencv::objdetect::QRCodeDetector;
use opencv::prelude::*;

mod decode;
mod locate;

/// How hard to try.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct QrOptions {
    /// Locate codes with OpenCV's `QRCodeDetector::detectMulti` when the finder-pattern pass
    /// decodes nothing (slow: tens of milliseconds per frame).
    pub opencv_detector_fallback: bool,
    /// Run the WeChat detector on the whole frame when nothing else decoded but the frame shows
    /// a finder pattern or an unreadable code.
    pub wechat_fallback: bool,
    /// Enhance the frame with `detailEnhance` and try again when decoding fails.
    pub enhance_on_failure: bool,
    /// `detailEnhance`'s spatial and range parameters (OpenCV's defaults are 10 and 0.15).
    pub enhance_sigma_s: f32,
    pub enhance_sigma_r: f32,
}

impl Default for QrOptions {
    fn default() -> Self {
        QrOptions {
            opencv_detector_fallback: true,
            wechat_fallback: true,
            enhance_on_failure: false,
            enhance_sigma_s: 10.0,
            enhance_sigma_r: 0.15,
        }
    }
}

/// Which detector located a code.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum QrSource {
    /// The finder-pattern pass of this module.
    FinderPatterns,
    /// OpenCV's `QRCodeDetector::detectMulti`.
    OpenCv,
    /// The WeChat detector on the whole frame (with OpenCV versions that report real corners).
    WeChat,
}

/// A decoded code in (distorted) image pixels.
#[derive(Clone, Debug, PartialEq)]
pub struct DecodedQr {
    pub text: String,
    /// The code's outer corners: top-left, top-right, bottom-right, bottom-left as printed.
    pub corners: [Point2<f64>; 4],
    pub source: QrSource,
    /// Whether it was read only after enhancement.
    pub enhanced: bool,
}

impl DecodedQr {
    /// The mean of the corners: where the QR sorting study picks.
    pub fn centroid(&self) -> Point2<f64> {
        centroid(&self.corners)
    }

    /// Where the diagonals cross: the image of the code's centre, also on a tilted code.
    pub fn centre(&self) -> Option<Point2<f64>> {
        quad_centre(&self.corners)
    }
}

/// Everything one frame showed.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct QrScan {
    pub codes: Vec<DecodedQr>,
    /// Corners of codes that were found but that no pass could decode.
    pub unreadable: Vec<[Point2<f64>; 4]>,
    /// Texts decoded by the whole-frame fallback whose position in the image is unknown.
    pub unlocated: Vec<String>,
}

/// The mean of four corners.
pub fn centroid(corners: &[Point2<f64>; 4]) -> Point2<f64> {
    let sum = corners.iter().fold(Vector2::zeros(), |acc, c| acc + c.coords);
    Point2::from(sum / 4.0)
}

/// Where the diagonals of a quadrilateral cross. Perspective maps a square's centre to this point,
/// while the mean of the corners drifts towards the nearer edge of a tilted code (more than a
/// pixel for a 45 mm code tilted by 15° at 0.4 m). `None` for a degenerate quadrilateral.
pub fn quad_centre(corners: &[Point2<f64>; 4]) -> Option<Point2<f64>> {
    intersect(&corners[0], &corners[2], &corners[1], &corners[3])
}

/// Reads QR codes. Holds the detectors, which are worth reusing across frames.
pub struct QrReader {
    /// OpenCV's detector, for its `detectMulti` locator.
    locator: QRCodeDetector,
    decoder: Decoder,
    options: QrOptions,
    camera: Option<CameraModel>,
}

impl QrReader {
    pub fn new(options: QrOptions) -> Result<Self, VisionError> {
        if !(options.enhance_sigma_s.is_finite() && options.enhance_sigma_r.is_finite()) {
            return Err(VisionError::NotFinite("the enhancement parameters".to_string()));
        }
        if !(0.0..=200.0).contains(&options.enhance_sigma_s) || !(0.0..=1.0).contains(&options.enhance_sigma_r) {
            return Err(VisionError::InvalidArgument("detailEnhance needs sigma_s in [0, 200] and sigma_r in [0, 1]".to_string()));
        }
        let locator = QRCodeDetector::default().map_err(VisionError::cv("creating the QR detector"))?;
        Ok(QrReader { locator, decoder: Decoder::new()?, options, camera: None })
    }

    /// The camera the frames come from. With it, code corners are fitted in undistorted
    /// coordinates, where a code is exactly a homography of its module grid; without it, lens
    /// distortion bends large codes near the image edges by a pixel or more.
    pub fn with_camera(mut self, camera: CameraModel) -> Result<Self, VisionError> {
        camera.validate()?;
        self.camera = Some(camera);
        Ok(self)
    }

    pub fn options(&self) -> &QrOptions {
        &self.options
    }

    /// Every code in an 8-bit image (grey, BGR or BGRA).
    pub fn read(&mut self, image: &Mat) -> Result<QrScan, VisionError> {
        let grey = to_grey(image)?;
        let grey: &Mat = &grey;
        let mut scan = self.pass(grey, false)?;
        let failed = scan.codes.is_empty() || !scan.unreadable.is_empty();
        if self.options.enhance_on_failure && failed {
            // detailEnhance works on three channels.
            let mut bgr = Mat::default();
            imgproc::cvt_color(&grey, &mut bgr, imgproc::COLOR_GRAY2BGR, 0).map_err(VisionError::cv("converting to colour"))?;
            let mut enhanced = Mat::default();
            opencv::photo::detail_enhance(&bgr, &mut enhanced, self.options.enhance_sigma_s, self.options.enhance_sigma_r)
                .map_err(VisionError::cv("enhancing the frame"))?;
            let enhanced_grey = to_grey(&enhanced)?;
            let again = self.pass(&enhanced_grey, true)?;
            merge(&mut scan.codes, again.codes);
            for quad in again.unreadable {
                if !scan.unreadable.iter().any(|q| same_place(q, &quad)) {
                    scan.unreadable.push(quad);
                }
            }
            for text in again.unlocated {
                if !scan.unlocated.contains(&text) {
                    scan.unlocated.push(text);
                }
            }
            let codes = &scan.codes;
            scan.unreadable.retain(|q| !codes.iter().any(|c| same_place(q, &c.corners)));
        }
        Ok(scan)
    }

    /// The finder-pattern pass, then the fallbacks when it decodes nothing. Each located code is
    /// decoded on its own.
    fn pass(&mut self, grey: &Mat, enhanced: bool) -> Result<QrScan, VisionError> {
        let mut codes = Vec::new();
        let mut unread = Vec::new();
        let (located, finders) = locate::by_finder_patterns(grey, self.camera.as_ref())?;
        for located in located {
            match self.decoder.decode_quad(grey, &located.corners, Some(located.modules))? {
                Some(text) => codes.push(DecodedQr { text, corners: located.corners, source: QrSource::FinderPatterns, enhanced }),
                None => unread.push(located.corners),
            }
        }
        if codes.is_empty() && self.options.opencv_detector_fallback {
            let mut extra = Vec::new();
            for quad in locate::by_opencv(&mut self.locator, grey)? {
                match self.decoder.decode_quad(grey, &quad, None)? {
                    Some(text) => extra.push(DecodedQr { text, corners: quad, source: QrSource::OpenCv, enhanced }),
                    None if !unread.iter().any(|q| same_place(q, &quad)) => unread.push(quad),
                    None => {}
                }
            }
            merge(&mut codes, extra);
        }
        let mut unlocated = Vec::new();
        // WeChat on a whole frame costs from a tenth of a second to six seconds at 1920 × 1080
        // (measured on a noisy frame of an empty table), so it runs only where a code is seen:
        // finder patterns that did not form a code, or a code that did not decode.
        let evidence = finders > 0 || !unread.is_empty();
        if codes.is_empty() && evidence && self.options.wechat_fallback {
            for decode::FrameCode { text, corners } in self.decoder.decode_frame(grey)? {
                match corners {
                    Some(quad) => codes.push(DecodedQr { text, corners: quad, source: QrSource::WeChat, enhanced }),
                    None => unlocated.push(text),
                }
            }
        }
        let unreadable = unread.into_iter().filter(|q| !codes.iter().any(|c| same_place(q, &c.corners))).collect();
        Ok(QrScan { codes, unreadable, unlocated })
    }
}

/// The area of a quadrilateral (shoelace formula).
pub(super) fn quad_area(q: &[Point2<f64>; 4]) -> f64 {
    let mut twice = 0.0;
    for i in 0..4 {
        let (a, b) = (q[i], q[(i + 1) % 4]);
        twice += a.x * b.y - b.x * a.y;
    }
    twice.abs() / 2.0
}

/// Whether two quadrilaterals are the same code: centroids closer than half the smaller side.
fn same_place(a: &[Point2<f64>; 4], b: &[Point2<f64>; 4]) -> bool {
    let side = |q: &[Point2<f64>; 4]| (0..4).map(|i| (q[(i + 1) % 4] - q[i]).norm()).fold(f64::INFINITY, f64::min);
    (centroid(a) - centroid(b)).norm() < 0.5 * side(a).min(side(b))
}

/// Adds the codes of `extra` that are not already in `codes`.
fn merge(codes: &mut Vec<DecodedQr>, extra: Vec<DecodedQr>) {
    for code in extra {
        if !codes.iter().any(|c| same_place(&c.corners, &code.corners)) {
            codes.push(code);
        }
    }
}

/// Groups of four corners from an OpenCV point array (N × 4 two-channel, or 4 × 2 one-channel,
/// float or double).
pub(super) fn quads_from_mat(points: &Mat) -> Result<Vec<[Point2<f64>; 4]>, VisionError> {
    let mut as_f64 = Mat::default();
    points.convert_to(&mut as_f64, core::CV_64F, 1.0, 0.0).map_err(VisionError::cv("reading QR corners"))?;
    let continuous = if as_f64.is_continuous() { as_f64 } else { as_f64.try_clone().map_err(VisionError::cv("reading QR corners"))? };
    // A one-channel, one-row view exposes the coordinates whatever the channel layout.
    let flat = continuous.reshape(1, 1).map_err(VisionError::cv("reading QR corners"))?;
    let data = flat.data_typed::<f64>().map_err(VisionError::cv("reading QR corners"))?;
    if data.len() % 8 != 0 {
        return Err(VisionError::OpenCv {
            context: "reading QR corners",
            message: format!("{} coordinates do not form quadrilaterals", data.len()),
        });
    }
    Ok(data
        .chunks_exact(8)
        .map(|c| [Point2::new(c[0], c[1]), Point2::new(c[2], c[3]), Point2::new(c[4], c[5]), Point2::new(c[6], c[7])])
        .filter(|q| q.iter().all(|p| p.x.is_finite() && p.y.is_finite()) && quad_area(q) > 0.0)
        .collect())
}

/// Where the line through a and b meets the line through c and d.
pub(super) fn intersect(a: &Point2<f64>, b: &Point2<f64>, c: &Point2<f64>, d: &Point2<f64>) -> Option<Point2<f64>> {
    let r = b - a;
    let s = d - c;
    let denom = r.x * s.y - r.y * s.x;
    if denom.abs() < 1e-9 * r.norm() * s.norm() {
        return None;
    }
    let t = ((c.x - a.x) * s.y - (c.y - a.y) * s.x) / denom;
    Some(a + r * t)
}
