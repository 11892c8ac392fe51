//! Finding and decoding every QR code in a frame.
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
use crate::error::VisionError;
use crate::render::to_grey;
use crate::sorting::{Homography, PointPair};
use nalgebra::{Point2, Vector2};
use opencv::core::{self, Mat, Point2f, Rect, Scalar, Size, TermCriteria, Vec4i, Vector};
use opencv::imgproc;
use opencv::objdetect::{QRCodeDetector, QRCodeDetectorTrait, QRCodeDetectorTraitConst, QRCodeEncoder, QRCodeEncoderTrait};
use opencv::prelude::*;
use opencv::wechat_qrcode::{WeChatQRCode, WeChatQRCodeTrait};
use std::sync::OnceLock;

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
    detector: QRCodeDetector,
    wechat: WeChatQRCode,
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
        let detector = QRCodeDetector::default().map_err(VisionError::cv("creating the QR detector"))?;
        // Empty model paths select WeChat's classical detector, which needs no model files.
        let wechat = WeChatQRCode::new("", "", "", "").map_err(VisionError::cv("creating the WeChat QR decoder"))?;
        Ok(QrReader { detector, wechat, options, camera: None })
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

    /// The finder-pattern pass, then the fallbacks when it decodes nothing.
    fn pass(&mut self, grey: &Mat, enhanced: bool) -> Result<QrScan, VisionError> {
        let mut codes = Vec::new();
        let mut unread = Vec::new();
        let (located, finders) = locate(grey, self.camera.as_ref())?;
        for (quad, modules) in located {
            match self.decode_quad(grey, &quad, Some(modules))? {
                Some(text) => codes.push(DecodedQr { text, corners: quad, source: QrSource::FinderPatterns, enhanced }),
                None => unread.push(quad),
            }
        }
        if codes.is_empty() && self.options.opencv_detector_fallback {
            let mut points = Mat::default();
            let found = self.detector.detect_multi(grey, &mut points).map_err(VisionError::cv("detecting QR codes"))?;
            if found && !points.empty() {
                let mut extra = Vec::new();
                for quad in quads_from_mat(&points)? {
                    match self.decode_quad(grey, &quad, None)? {
                        Some(text) => extra.push(DecodedQr { text, corners: quad, source: QrSource::OpenCv, enhanced }),
                        None if !unread.iter().any(|q| same_place(q, &quad)) => unread.push(quad),
                        None => {}
                    }
                }
                merge(&mut codes, extra);
            }
        }
        let mut unlocated = Vec::new();
        // WeChat on a whole frame costs from a tenth of a second to six seconds at 1920 × 1080
        // (measured on a noisy frame of an empty table), so it runs only where a code is seen:
        // finder patterns that did not form a code, or a code that did not decode.
        let evidence = finders > 0 || !unread.is_empty();
        if codes.is_empty() && evidence && self.options.wechat_fallback {
            let mut points: Vector<Mat> = Vector::new();
            let texts = self.wechat.detect_and_decode(grey, &mut points).map_err(VisionError::cv("decoding QR codes (WeChat)"))?;
            let frame_area = f64::from(grey.cols()) * f64::from(grey.rows());
            for (text, pts) in texts.iter().zip(points.iter()) {
                if text.is_empty() {
                    continue;
                }
                // Without its CNN models WeChat (in OpenCV 4.6) reports the whole frame as the
                // code; a quadrilateral covering most of the frame is not a position.
                match quads_from_mat(&pts)?.into_iter().next() {
                    Some(quad) if quad_area(&quad) < 0.5 * frame_area => {
                        codes.push(DecodedQr { text, corners: quad, source: QrSource::WeChat, enhanced })
                    }
                    _ => unlocated.push(text),
                }
            }
        }
        let unreadable = unread.into_iter().filter(|q| !codes.iter().any(|c| same_place(q, &c.corners))).collect();
        Ok(QrScan { codes, unreadable, unlocated })
    }

    /// Rectifies the code inside `quad` into an image of its own, with a white quiet zone and
    /// nothing of its neighbours, and decodes it. Four pixels per module (when the module count
    /// is known) is plenty for the decoder and keeps its work small.
    fn decode_quad(&mut self, grey: &Mat, quad: &[Point2<f64>; 4], modules: Option<u32>) -> Result<Option<String>, VisionError> {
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

/// The area of a quadrilateral (shoelace formula).
fn quad_area(q: &[Point2<f64>; 4]) -> f64 {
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
fn quads_from_mat(points: &Mat) -> Result<Vec<[Point2<f64>; 4]>, VisionError> {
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

/// A finder pattern: the outer square of the three nested ones in a code's corners.
#[derive(Clone, Debug)]
struct Finder {
    /// The outer contour's corners in contour order.
    quad: [Point2<f64>; 4],
    /// The same corners refined to sub-pixel accuracy (distorted pixels).
    corners: [Point2<f64>; 4],
    centre: Point2<f64>,
    /// Side length, px (seven modules).
    side: f64,
}

/// A code's corners and its size in modules.
type Located = ([Point2<f64>; 4], u32);

/// Finds the corners of every QR code whose three finder patterns are visible, with its size in
/// modules, and how many finder patterns the frame shows (evidence of codes even when none
/// could be assembled).
///
/// Three finders that look like a code's (similar sizes, an L of similar arms) are not enough
/// where codes are many: on a table of stickers in rows, the top-left finders of three stickers
/// form as good an L as any code's own, and taking the best-shaped triples first paired finders of
/// different stickers (measured: 1 of 28 stickers 20 mm wide at 178 mm located correctly, 26
/// located across neighbours and then not decoded, at 100 to 200 ms of failing decoder work
/// each). So each candidate is checked against the code it implies: its timing patterns (the
/// alternating modules between the finders) must be where its geometry puts them. Candidates are
/// tried from the most compact, which is a sticker's own triple unless stickers overlap, and each
/// finder joins at most one code.
fn locate(grey: &Mat, camera: Option<&CameraModel>) -> Result<(Vec<Located>, usize), VisionError> {
    let mut finders = find_finders(grey)?;
    let pixels = Pixels::new(grey)?;
    for f in &mut finders {
        let module = f.side / 7.0;
        let corners = refine_corners(grey, &f.quad, module)?;
        f.corners = refine_by_edges(&pixels, &corners, module).unwrap_or(corners);
    }
    let mut used = vec![false; finders.len()];
    let mut quads = Vec::new();
    for triple in candidate_triples(&finders) {
        if triple.iter().any(|&f| used[f]) {
            continue;
        }
        let [tl, tr, bl] = triple;
        if let Some(found) = code_corners(&pixels, camera, &finders[tl], &finders[tr], &finders[bl]) {
            triple.iter().for_each(|&f| used[f] = true);
            quads.push(found);
        }
    }
    Ok((quads, finders.len()))
}

/// Finder patterns are dark squares holding a light square holding a dark square, with side
/// ratios 7 : 5 : 3, so they show as contours with a child and a grandchild of matching areas.
fn find_finders(grey: &Mat) -> Result<Vec<Finder>, VisionError> {
    // A window much larger than a module keeps the 3 × 3-module centre of a large code dark,
    // while still following uneven lighting across the frame.
    let longer = grey.cols().max(grey.rows());
    let block = (longer / 20) | 1;
    let mut binary = Mat::default();
    imgproc::adaptive_threshold(grey, &mut binary, 255.0, imgproc::ADAPTIVE_THRESH_MEAN_C, imgproc::THRESH_BINARY_INV, block.max(3), 10.0)
        .map_err(VisionError::cv("thresholding for QR codes"))?;
    let mut contours: Vector<Vector<core::Point>> = Vector::new();
    let mut hierarchy: Vector<Vec4i> = Vector::new();
    imgproc::find_contours_with_hierarchy(
        &binary,
        &mut contours,
        &mut hierarchy,
        imgproc::RETR_TREE,
        imgproc::CHAIN_APPROX_SIMPLE,
        core::Point::new(0, 0),
    )
    .map_err(VisionError::cv("finding QR finder patterns"))?;
    let node = |i: i32| -> Option<Vec4i> { usize::try_from(i).ok().and_then(|i| hierarchy.get(i).ok()) };
    let mut finders = Vec::new();
    for i in 0..contours.len() {
        let Ok(h) = hierarchy.get(i) else { continue };
        // [next, previous, first child, parent]: the outer square needs one child (the light
        // ring's inner edge), which needs one child (the dark centre).
        let (child, grandchild) = match node(h[2]) {
            Some(c) if c[0] < 0 && c[2] >= 0 => (h[2], c[2]),
            _ => continue,
        };
        let Some(g) = node(grandchild) else { continue };
        if g[0] >= 0 {
            continue;
        }
        let outer = contours.get(i).map_err(VisionError::cv("reading a contour"))?;
        let area_outer = imgproc::contour_area(&outer, false).map_err(VisionError::cv("measuring a contour"))?;
        // Smaller than about 1.5 px per module, a finder cannot be told from noise.
        if area_outer < 110.0 {
            continue;
        }
        let middle = contours.get(child as usize).map_err(VisionError::cv("reading a contour"))?;
        let inner = contours.get(grandchild as usize).map_err(VisionError::cv("reading a contour"))?;
        let area_middle = imgproc::contour_area(&middle, false).map_err(VisionError::cv("measuring a contour"))?;
        let area_inner = imgproc::contour_area(&inner, false).map_err(VisionError::cv("measuring a contour"))?;
        if area_inner <= 0.0 || area_middle <= 0.0 {
            continue;
        }
        // Ideal ratios are 49 / 9 ≈ 5.4 and 49 / 25 ≈ 2; thresholding moves the edges by up to
        // a pixel either way, which small finders feel most.
        let (r_inner, r_middle) = (area_outer / area_inner, area_outer / area_middle);
        if !(2.5..=12.0).contains(&r_inner) || !(1.3..=4.0).contains(&r_middle) {
            continue;
        }
        let Some(quad) = square_of(&outer)? else { continue };
        let centre = Point2::from(quad.iter().fold(Vector2::zeros(), |acc, p| acc + p.coords) / 4.0);
        finders.push(Finder { quad, corners: quad, centre, side: area_outer.sqrt() });
    }
    Ok(finders)
}

/// The four corners of a contour that is a convex quadrilateral.
fn square_of(contour: &Vector<core::Point>) -> Result<Option<[Point2<f64>; 4]>, VisionError> {
    let perimeter = imgproc::arc_length(contour, true).map_err(VisionError::cv("measuring a contour"))?;
    for fraction in [0.04, 0.08] {
        let mut approx: Vector<core::Point> = Vector::new();
        imgproc::approx_poly_dp(contour, &mut approx, fraction * perimeter, true).map_err(VisionError::cv("simplifying a contour"))?;
        if approx.len() == 4 && imgproc::is_contour_convex(&approx).map_err(VisionError::cv("checking a contour"))? {
            let p: Vec<Point2<f64>> = approx.iter().map(|p| Point2::new(f64::from(p.x), f64::from(p.y))).collect();
            return Ok(Some([p[0], p[1], p[2], p[3]]));
        }
    }
    Ok(None)
}

/// Triples of finders (top-left, top-right, bottom-left) that may form codes: similar sizes, the
/// two arms from the top-left one of similar length and roughly perpendicular. Sorted by size
/// (arm length over finder size), smallest first.
fn candidate_triples(finders: &[Finder]) -> Vec<[usize; 3]> {
    let mut candidates: Vec<(f64, [usize; 3])> = Vec::new();
    for (i, a) in finders.iter().enumerate() {
        for (j, b) in finders.iter().enumerate() {
            for (k, c) in finders.iter().enumerate().skip(j + 1) {
                if i == j || i == k {
                    continue;
                }
                let sizes = [a.side, b.side, c.side];
                let (lo, hi) = sizes.iter().fold((f64::INFINITY, 0.0f64), |(lo, hi), &s| (lo.min(s), hi.max(s)));
                if hi > 2.0 * lo {
                    continue;
                }
                let (u, v) = (b.centre - a.centre, c.centre - a.centre);
                let (lu, lv) = (u.norm(), v.norm());
                // Finder centres are (modules - 7) modules apart, from version 1 (21 modules) to
                // version 40 (177): between 2 and about 24 finder sides.
                let side = (a.side + b.side + c.side) / 3.0;
                if lu < 1.6 * side || lv < 1.6 * side || lu > 26.0 * side || lv > 26.0 * side {
                    continue;
                }
                let length_mismatch = (lu / lv).ln().abs();
                let cos = u.dot(&v) / (lu * lv);
                // Perspective skews the right angle and the equal arms; beyond these limits the
                // triple is not a code's.
                if length_mismatch > 0.6 || cos.abs() > 0.55 {
                    continue;
                }
                // In image coordinates (y down) the top-right arm turns clockwise into the
                // bottom-left one, which makes this cross product positive.
                let cross = u.x * v.y - u.y * v.x;
                let triple = if cross > 0.0 { [i, j, k] } else { [i, k, j] };
                candidates.push(((lu + lv) / side, triple));
            }
        }
    }
    candidates.sort_by(|x, y| x.0.total_cmp(&y.0));
    candidates.into_iter().map(|(_, t)| t).collect()
}

/// The grey levels of a frame, for sampling modules at sub-pixel positions.
struct Pixels<'a> {
    data: &'a [u8],
    width: usize,
    height: usize,
}

impl<'a> Pixels<'a> {
    fn new(grey: &'a Mat) -> Result<Self, VisionError> {
        let data = grey.data_bytes().map_err(VisionError::cv("reading the frame"))?;
        let (width, height) = (grey.cols() as usize, grey.rows() as usize);
        if data.len() != width * height {
            return Err(VisionError::BadImage("expected a continuous 8-bit grey frame".to_string()));
        }
        Ok(Pixels { data, width, height })
    }

    /// Bilinear interpolation; `None` outside the frame.
    fn at(&self, p: &Point2<f64>) -> Option<f64> {
        let (max_x, max_y) = ((self.width - 1) as f64, (self.height - 1) as f64);
        if !(p.x >= 0.0 && p.y >= 0.0 && p.x <= max_x && p.y <= max_y) {
            return None;
        }
        let (x0, y0) = (p.x.floor() as usize, p.y.floor() as usize);
        let (x1, y1) = ((x0 + 1).min(self.width - 1), (y0 + 1).min(self.height - 1));
        let (fx, fy) = (p.x - x0 as f64, p.y - y0 as f64);
        let v = |x: usize, y: usize| f64::from(self.data[y * self.width + x]);
        let top = v(x0, y0) * (1.0 - fx) + v(x1, y0) * fx;
        let bottom = v(x0, y1) * (1.0 - fx) + v(x1, y1) * fx;
        Some(top * (1.0 - fy) + bottom * fy)
    }
}

/// Where a code's module coordinates (x across, y down, the outer corner of the top-left finder
/// at the origin, `modules` wide) are in the image: a homography onto undistorted pixels when the
/// camera is known, then the lens distortion.
struct CodeGrid<'a> {
    homography: Homography,
    camera: Option<&'a CameraModel>,
    modules: u32,
}

impl CodeGrid<'_> {
    fn to_image(&self, x: f64, y: f64) -> Option<Point2<f64>> {
        let p = self.homography.apply(&Point2::new(x, y)).ok()?;
        Some(match self.camera {
            Some(c) => c.distort_pixel(&p),
            None => p,
        })
    }

    /// The code's outer corners: top-left, top-right, bottom-right, bottom-left.
    fn corners(&self) -> Option<[Point2<f64>; 4]> {
        let n = f64::from(self.modules);
        let quad = [self.to_image(0.0, 0.0)?, self.to_image(n, 0.0)?, self.to_image(n, n)?, self.to_image(0.0, n)?];
        (quad_area(&quad) > 0.0).then_some(quad)
    }

    /// The mean grey level over the middle of module (col, row).
    fn module(&self, pixels: &Pixels, col: f64, row: f64) -> Option<f64> {
        let (x, y) = (col + 0.5, row + 0.5);
        let mut sum = 0.0;
        for (dx, dy) in [(0.0, 0.0), (-0.25, 0.0), (0.25, 0.0), (0.0, -0.25), (0.0, 0.25)] {
            sum += pixels.at(&self.to_image(x + dx, y + dy)?)?;
        }
        Some(sum / 5.0)
    }

    /// Whether the image shows a code on this grid: the dark and light rings of the three finders
    /// set the threshold, and the two timing patterns (row and column 6, alternating from dark
    /// at module 8) and the dark module beside the bottom-left finder must read as the standard
    /// lays them out, but for one module in eight. Finders of different codes grouped into one
    /// put these samples on the stickers' data, quiet zones and the table between them.
    fn shows_code(&self, pixels: &Pixels) -> bool {
        self.check_timing(pixels).unwrap_or(false)
    }

    fn check_timing(&self, pixels: &Pixels) -> Option<bool> {
        let n = f64::from(self.modules);
        let (mut dark, mut light) = (0.0, 0.0);
        for (x0, y0) in [(0.0, 0.0), (n - 7.0, 0.0), (0.0, n - 7.0)] {
            for (c, r) in [(0.0, 3.0), (6.0, 3.0), (3.0, 0.0), (3.0, 6.0), (3.0, 3.0)] {
                dark += self.module(pixels, x0 + c, y0 + r)? / 15.0;
            }
            for (c, r) in [(1.0, 3.0), (5.0, 3.0), (3.0, 1.0), (3.0, 5.0)] {
                light += self.module(pixels, x0 + c, y0 + r)? / 12.0;
            }
        }
        // The finder contours were found with a threshold offset of 10 grey levels.
        if light - dark < 10.0 {
            return Some(false);
        }
        let threshold = (dark + light) / 2.0;
        let mut expected = vec![(8.0, n - 8.0, true)];
        for i in 8..self.modules - 8 {
            let is_dark = i % 2 == 0;
            expected.push((f64::from(i), 6.0, is_dark));
            expected.push((6.0, f64::from(i), is_dark));
        }
        let mut wrong = 0;
        for &(c, r, is_dark) in &expected {
            if (self.module(pixels, c, r)? < threshold) != is_dark {
                wrong += 1;
            }
        }
        Some(wrong * 8 <= expected.len())
    }
}

/// The code's outer corners from its three finders, if the image shows a code there. The twelve
/// finder corners, refined to sub-pixel accuracy, sit at known module coordinates once the code's
/// size is known, so a homography fitted to them gives all four outer corners; the fourth
/// (bottom-right) corner is an extrapolation across the code, which twelve points make far
/// steadier than the two edges nearest to it. If the fit fails, the fourth corner is where the
/// outer edges of the top-right and bottom-left finders meet (straight lines stay straight under
/// perspective), and the size is the version nearest to the finders' spacing whose timing
/// patterns are found.
fn code_corners(pixels: &Pixels, camera: Option<&CameraModel>, tl: &Finder, tr: &Finder, bl: &Finder) -> Option<Located> {
    let module = (tl.side + tr.side + bl.side) / 21.0;
    let (q_tl, q_tr, q_bl) = (&tl.corners, &tr.corners, &bl.corners);
    let right = tr.centre - tl.centre;
    let down = bl.centre - tl.centre;
    if let Some(grid) = fitted_grid(camera, [tl, tr, bl], &right, &down) {
        // The fit is good to a quarter module, so a grid that does not show the timing patterns
        // is not a code's.
        return if grid.shows_code(pixels) { Some((grid.corners()?, grid.modules)) } else { None };
    }
    let centre = Point2::from((tr.centre.coords + bl.centre.coords) / 2.0);
    let outer = |quad: &[Point2<f64>; 4]| -> usize {
        (0..4).max_by(|&a, &b| (quad[a] - centre).norm().total_cmp(&(quad[b] - centre).norm())).unwrap_or(0)
    };
    let (o_tl, o_tr, o_bl) = (outer(q_tl), outer(q_tr), outer(q_bl));
    // Of the outer corner's two neighbours, the one along the code's edge.
    let along = |quad: &[Point2<f64>; 4], o: usize, dir: &Vector2<f64>| -> Point2<f64> {
        let (n1, n2) = (quad[(o + 1) % 4], quad[(o + 3) % 4]);
        let score = |n: Point2<f64>| (n - quad[o]).normalize().dot(&dir.normalize());
        if score(n1) >= score(n2) {
            n1
        } else {
            n2
        }
    };
    let tr_edge = along(q_tr, o_tr, &down);
    let bl_edge = along(q_bl, o_bl, &right);
    let (p_tl, p_tr, p_bl) = (q_tl[o_tl], q_tr[o_tr], q_bl[o_bl]);
    let parallelogram = Point2::from(p_tr.coords + p_bl.coords - p_tl.coords);
    let br = match intersect(&p_tr, &tr_edge, &p_bl, &bl_edge) {
        // Perspective moves the fourth corner away from the parallelogram's, but not by more than
        // a fraction of the code; beyond that the edge directions were not measured well.
        Some(p) if (p - parallelogram).norm() < 0.25 * (p_tr - p_tl).norm().max((p_bl - p_tl).norm()) => p,
        _ => parallelogram,
    };
    let quad = [p_tl, p_tr, br, p_bl];
    if quad_area(&quad) <= 0.0 {
        return None;
    }
    let undistorted = match camera {
        Some(c) => [
            c.undistort_pixel(&quad[0]).ok()?,
            c.undistort_pixel(&quad[1]).ok()?,
            c.undistort_pixel(&quad[2]).ok()?,
            c.undistort_pixel(&quad[3]).ok()?,
        ],
        None => quad,
    };
    // The version from the finder size, then its neighbours.
    let estimate = (((p_tr - p_tl).norm() / module - 17.0) / 4.0).round().clamp(1.0, 40.0) as u32;
    for version in [estimate, estimate - 1, estimate + 1] {
        if !(1..=40).contains(&version) {
            continue;
        }
        let n = 17 + 4 * version;
        let nf = f64::from(n);
        let corners = [Point2::new(0.0, 0.0), Point2::new(nf, 0.0), Point2::new(nf, nf), Point2::new(0.0, nf)];
        let Ok(homography) = Homography::from_pairs(&pairs(&undistorted, &corners)) else { continue };
        if (CodeGrid { homography, camera, modules: n }).shows_code(pixels) {
            return Some((quad, n));
        }
    }
    None
}

/// The module grid from a homography fitted to the twelve finder corners (in undistorted pixels
/// when the camera is known); `None` when the corners cannot be labelled or the fit is poor.
fn fitted_grid<'a>(
    camera: Option<&'a CameraModel>,
    finders: [&Finder; 3],
    right: &Vector2<f64>,
    down: &Vector2<f64>,
) -> Option<CodeGrid<'a>> {
    // Which corner of its finder each vertex is, from its offset in the code's own axes.
    let basis = nalgebra::Matrix2::from_columns(&[*right, *down]).try_inverse()?;
    let undistort = |p: &Point2<f64>| -> Option<Point2<f64>> {
        match camera {
            Some(c) => c.undistort_pixel(p).ok(),
            None => Some(*p),
        }
    };
    let label = |f: &Finder| -> Option<[Point2<f64>; 4]> {
        let mut slots: [Option<Point2<f64>>; 4] = [None; 4];
        for p in &f.corners {
            let ab = basis * (p - f.centre);
            let slot = match (ab.x > 0.0, ab.y > 0.0) {
                (false, false) => 0,
                (true, false) => 1,
                (true, true) => 2,
                (false, true) => 3,
            };
            if slots[slot].replace(undistort(p)?).is_some() {
                return None;
            }
        }
        Some([slots[0]?, slots[1]?, slots[2]?, slots[3]?])
    };
    let [f_tl, f_tr, f_bl] = finders;
    let (tl, tr, bl) = (label(f_tl)?, label(f_tr)?, label(f_bl)?);
    let square =
        |x0: f64, y0: f64| [Point2::new(x0, y0), Point2::new(x0 + 7.0, y0), Point2::new(x0 + 7.0, y0 + 7.0), Point2::new(x0, y0 + 7.0)];
    // The code's size from where the other finders' centres fall in the top-left finder's module
    // coordinates (3.5 modules in from the far edge), rounded to a real version (17 + 4v).
    let to_modules: Vec<PointPair> = tl.iter().zip(square(0.0, 0.0)).map(|(p, m)| PointPair { pixel: *p, robot: m }).collect();
    let local = Homography::from_pairs(&to_modules).ok()?;
    let centre = |q: &[Point2<f64>; 4]| Point2::from(q.iter().fold(Vector2::zeros(), |acc, p| acc + p.coords) / 4.0);
    let tr_centre = local.apply(&centre(&tr)).ok()?;
    let bl_centre = local.apply(&centre(&bl)).ok()?;
    let estimate = (tr_centre.x + bl_centre.y) / 2.0 + 3.5;
    let version = ((estimate - 17.0) / 4.0).round().clamp(1.0, 40.0);
    let n = 17.0 + 4.0 * version;
    let mut all = pairs(&tl, &square(0.0, 0.0));
    all.extend(pairs(&tr, &square(n - 7.0, 0.0)));
    all.extend(pairs(&bl, &square(0.0, n - 7.0)));
    let homography = Homography::from_pairs(&all).ok()?;
    // Corners off by more than a quarter module mean a wrong size or a mislabelled corner.
    let worst = homography.residuals(&all).ok()?.into_iter().fold(0.0, f64::max);
    let module_px = (tr[1] - tl[0]).norm() / n;
    if worst > 0.25 * module_px.max(1.0) {
        return None;
    }
    // The version is between 1 and 40, so the count is exact.
    Some(CodeGrid { homography, camera, modules: n as u32 })
}

/// Module coordinates paired with image points, as the homography fit takes them (its "pixel"
/// side is the module grid, its "robot" side the image).
fn pairs(image: &[Point2<f64>; 4], modules: &[Point2<f64>; 4]) -> Vec<PointPair> {
    modules.iter().zip(image).map(|(m, p)| PointPair { pixel: *m, robot: *p }).collect()
}

/// Moves a finder's corners onto the true corner positions with `cornerSubPix`, using a window
/// smaller than a module so it sees only the finder's own edges. The window is square in the
/// image, so on a code turned by 45° its corners reach √2 times further along the code's axes;
/// 0.55 module keeps even those within the separator.
fn refine_corners(grey: &Mat, quad: &[Point2<f64>; 4], module: f64) -> Result<[Point2<f64>; 4], VisionError> {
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
fn refine_by_edges(pixels: &Pixels, corners: &[Point2<f64>; 4], module: f64) -> Option<[Point2<f64>; 4]> {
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

/// Where the line through a and b meets the line through c and d.
fn intersect(a: &Point2<f64>, b: &Point2<f64>, c: &Point2<f64>, d: &Point2<f64>) -> Option<Point2<f64>> {
    let r = b - a;
    let s = d - c;
    let denom = r.x * s.y - r.y * s.x;
    if denom.abs() < 1e-9 * r.norm() * s.norm() {
        return None;
    }
    let t = ((c.x - a.x) * s.y - (c.y - a.y) * s.x) / denom;
    Some(a + r * t)
}
