//! What a located QR code says: the code inside a quadrilateral, rectified into a small image
//! of its own and read by the WeChat decoder (and by OpenCV's when the build has one); and the
//! WeChat decoder on a whole frame, the last resort, which reads codes but often not where they
//! are. Nothing here looks for codes: `locate` does.

use super::{quad_area, quads_from_mat};
use crate::cv::CvError;
use crate::error::VisionError;
use nalgebra::Point2;
use opencv::core::{self, Mat, Point2f, Rect, Scalar, Size, Vector};
use opencv::imgproc;
use opencv::objdetect::{QRCodeDetector, QRCodeDetectorTrait, QRCodeEncoder, QRCodeEncoderTrait};
use opencv::prelude::*;
use opencv::wechat_qrcode::{WeChatQRCode, WeChatQRCodeTrait};
use std::sync::OnceLock;

/// A code the decoder read on a whole frame, and its corners when the decoder says where it is.
pub(super) struct FrameCode {
    pub text: String,
    pub corners: Option<[Point2<f64>; 4]>,
}

/// The decoders, worth reusing across frames.
pub(super) struct Decoder {
    wechat: WeChatQRCode,
    /// OpenCV's decoder, used only when the build has quirc (`opencv_decoder_available`).
    detector: QRCodeDetector,
}

impl Decoder {
    pub(super) fn new() -> Result<Decoder, VisionError> {
        // Empty model paths select WeChat's classical detector, which needs no model files.
        let wechat = WeChatQRCode::new("", "", "", "").map_err(VisionError::cv("creating the WeChat QR decoder"))?;
        let detector = QRCodeDetector::default().map_err(VisionError::cv("creating the QR detector"))?;
        Ok(Decoder { wechat, detector })
    }

    /// Rectifies the code inside `quad` into an image of its own, with a white quiet zone and
    /// nothing of its neighbours, and decodes it. Four pixels per module (when the module count
    /// is known) is plenty for the decoder and keeps its work small.
    pub(super) fn decode_quad(&mut self, grey: &Mat, quad: &[Point2<f64>; 4], modules: Option<u32>) -> Result<Option<String>, VisionError> {
        let side = match modules {
            Some(n) => (f64::from(n) * 4.0).clamp(84.0, 480.0),
            None => {
                // Unknown module count: a little larger than the code is in the frame.
                let side_px = (0..4).map(|i| (quad[(i + 1) % 4] - quad[i]).norm()).sum::<f64>() / 4.0;
                (side_px * 1.5).clamp(120.0, 480.0).round()
            }
        };
        let margin = (side * 0.2).round();
        let total = (side + 2.0 * margin) as i32;
        let src: Vector<Point2f> = quad.iter().map(|p| Point2f::new(p.x as f32, p.y as f32)).collect();
        let (a, b) = (margin as f32, (margin + side) as f32);
        let dst: Vector<Point2f> = [(a, a), (b, a), (b, b), (a, b)].iter().map(|&(x, y)| Point2f::new(x, y)).collect();
        let h = imgproc::get_perspective_transform(&src, &dst, core::DECOMP_LU).map_err(VisionError::cv("rectifying a QR code"))?;
        let mut crop = Mat::default();
        imgproc::warp_perspective(
            grey,
            &mut crop,
            &h,
            Size::new(total, total),
            imgproc::INTER_LINEAR,
            core::BORDER_CONSTANT,
            Scalar::all(255.0),
        )
        .map_err(VisionError::cv("rectifying a QR code"))?;
        // Whiten everything beyond a small slack around the code: that is the quiet zone, and it
        // keeps a neighbouring code out of the decoder's view.
        let slack = (side * 0.03).round() as i32;
        let (lo, hi) = (margin as i32 - slack, (margin + side) as i32 + slack);
        for band in [
            Rect::new(0, 0, total, lo),
            Rect::new(0, hi, total, total - hi),
            Rect::new(0, 0, lo, total),
            Rect::new(hi, 0, total - hi, total),
        ] {
            let mut region = crop.roi_mut(band).map_err(VisionError::cv("whitening the quiet zone"))?;
            region.set_to(&Scalar::all(255.0), &core::no_array()).map_err(VisionError::cv("whitening the quiet zone"))?;
        }
        let mut points: Vector<Mat> = Vector::new();
        let texts = self.wechat.detect_and_decode(&crop, &mut points).map_err(VisionError::cv("decoding a QR code (WeChat)"))?;
        if let Some(text) = texts.iter().find(|t| !t.is_empty()) {
            return Ok(Some(text));
        }
        if opencv_decoder_available() {
            let corners: Vector<Point2f> = dst;
            let bytes = self.detector.decode_def(&crop, &corners).map_err(VisionError::cv("decoding a QR code"))?;
            if !bytes.is_empty() {
                return Ok(Some(String::from_utf8_lossy(&bytes).into_owned()));
            }
        }
        Ok(None)
    }

    /// Every code the WeChat decoder reads on the whole frame, with its corners when they are a
    /// position: without its CNN models WeChat (in OpenCV 4.6) reports the whole frame as the
    /// code, and a quadrilateral covering most of the frame is not one.
    pub(super) fn decode_frame(&mut self, grey: &Mat) -> Result<Vec<FrameCode>, VisionError> {
        let mut points: Vector<Mat> = Vector::new();
        let texts = self.wechat.detect_and_decode(grey, &mut points).map_err(VisionError::cv("decoding QR codes (WeChat)"))?;
        let frame_area = f64::from(grey.cols()) * f64::from(grey.rows());
        let mut out = Vec::new();
        for (text, pts) in texts.iter().zip(points.iter()) {
            if text.is_empty() {
                continue;
            }
            let corners = quads_from_mat(&pts)?.into_iter().next().filter(|quad| quad_area(quad) < 0.5 * frame_area);
            out.push(FrameCode { text, corners });
        }
        Ok(out)
    }
}

/// Whether this OpenCV build's `QRCodeDetector` can decode (it needs the quirc library), found out
/// once by decoding a code drawn for the purpose.
fn opencv_decoder_available() -> bool {
    static AVAILABLE: OnceLock<bool> = OnceLock::new();
    *AVAILABLE.get_or_init(|| probe_opencv_decoder().unwrap_or(false))
}

fn probe_opencv_decoder() -> opencv::Result<bool> {
    let mut encoder = QRCodeEncoder::create_def()?;
    let mut code = Mat::default();
    encoder.encode("labflow", &mut code)?;
    let mut big = Mat::default();
    let side = code.cols() * 8;
    imgproc::resize(&code, &mut big, Size::new(side, side), 0.0, 0.0, imgproc::INTER_NEAREST)?;
    let mut framed = Mat::default();
    core::copy_make_border(&big, &mut framed, 64, 64, 64, 64, core::BORDER_CONSTANT, Scalar::all(255.0))?;
    // Without quirc, OpenCV's first decode prints a notice on standard output, where it would
    // corrupt a JSON report; a build that has quirc says so in its build information, so the
    // probe only runs on those.
    if !core::get_build_information()?.to_ascii_lowercase().contains("quirc") {
        return Ok(false);
    }
    let mut detector = QRCodeDetector::default()?;
    Ok(detector.detect_and_decode_def(&framed)? == b"labflow")
}
