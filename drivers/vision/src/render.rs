//! Synthetic camera images of planar stickers (markers, QR codes, chessboards) seen through a
//! real lens model, so the detection pipeline can be tested and simulated against poses known
//! exactly.
//!
//! Each item is a flat square or rectangle with a printed texture. Its frame has the origin at
//! the centre of the sticker, x to the right and y up as printed, and z out of the printed face;
//! an item faces the camera when its z axis points back at it (for example, a rotation of 180°
//! about x). This is the frame [`crate::markers::marker_pose`] estimates.
//!
//! Rendering happens in two steps. First every item is drawn into an ideal pinhole image (the
//! same K, without distortion, enlarged so that it covers everything the distorted image sees)
//! with `warpPerspective`; each item is drawn supersampled over its own bounding box and averaged
//! down, which antialiases its edges the way a sensor integrates light over a pixel. Then the
//! distortion is applied by remapping: for every pixel of the camera image the map holds where
//! its ray lands in the ideal image. The map depends only on the camera model, so it is computed
//! once per model and shared.

use crate::camera::CameraModel;
use crate::cv::{CvCamera, CvError};
use crate::error::{ensure_finite, VisionError};
use crate::markers::Dictionary;
use labflow_drivers::traits::Image;
use nalgebra::{Matrix3, Point2, Point3};
use opencv::core::{self, Mat, Rect, Scalar, Size, Vector};
use opencv::imgproc;
use opencv::objdetect::{QRCodeEncoder, QRCodeEncoderTrait};
use opencv::prelude::*;
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use std::sync::{Arc, Mutex};

pub use labflow_optics::scene::{ItemKind, RenderOptions, Scene, SceneItem};

/// Texture pixels per marker cell or chessboard square, and per QR module: enough that a texel
/// is smaller than a supersample of any sticker a detector can read, so the bilinear ramp
/// across a printed edge (one texel wide) adds no visible blur.
const CELL_PX: i32 = 32;
const QR_MODULE_PX: i32 = 8;
/// Quiet zone around a QR code, modules (ISO/IEC 18004).
const QR_QUIET_MODULES: i32 = 4;
/// The most subsamples an item's bounding box may have; a closer or larger item is drawn with
/// fewer subsamples per pixel rather than exhausting memory.
const MAX_SUPERSAMPLED_PIXELS: i64 = 40_000_000;
/// Points nearer the camera plane than this (mm) cannot be drawn.
const NEAR_MM: f64 = 1.0;

/// A texture and the physical rectangle it covers, centred on the item origin.
struct Texture {
    image: Mat,
    width_mm: f64,
    height_mm: f64,
}

/// Where every pixel of the distorted image looks in the ideal image.
struct DistortionMap {
    /// CV_32FC2 map for `remap`, or empty when the lens has no distortion.
    map: Mat,
    /// The ideal image: its size and where the camera image's principal point is in it.
    canvas: Size,
    offset: (f64, f64),
}

/// Renders scenes for one camera model.
#[derive(Clone)]
pub struct Renderer {
    camera: CameraModel,
    map: Arc<DistortionMap>,
}

/// The maps of the last few camera models, so `render` and every `Renderer` for the same model
/// share one map instead of recomputing a million undistortions per frame.
static MAP_CACHE: Mutex<Vec<(CameraModel, Arc<DistortionMap>)>> = Mutex::new(Vec::new());
const MAP_CACHE_SIZE: usize = 4;

/// Renders one frame. Prefer a [`Renderer`] for many frames; this one looks its map up by model.
pub fn render(camera: &CameraModel, scene: &Scene, options: &RenderOptions) -> Result<Mat, VisionError> {
    Renderer::new(camera)?.render(scene, options)
}

impl Renderer {
    pub fn new(camera: &CameraModel) -> Result<Self, VisionError> {
        camera.validate()?;
        {
            let cache = MAP_CACHE.lock().unwrap_or_else(|poisoned| poisoned.into_inner());
            if let Some((_, map)) = cache.iter().find(|(c, _)| c == camera) {
                return Ok(Renderer { camera: *camera, map: map.clone() });
            }
        }
        let map = Arc::new(distortion_map(camera)?);
        let mut cache = MAP_CACHE.lock().unwrap_or_else(|poisoned| poisoned.into_inner());
        if cache.len() >= MAP_CACHE_SIZE {
            cache.remove(0);
        }
        cache.push((*camera, map.clone()));
        Ok(Renderer { camera: *camera, map })
    }

    pub fn camera(&self) -> &CameraModel {
        &self.camera
    }

    /// The camera image of the scene: CV_8UC1, or CV_8UC3 (BGR) with `options.color`.
    pub fn render(&self, scene: &Scene, options: &RenderOptions) -> Result<Mat, VisionError> {
        options.validate()?;
        let bg = Scalar::all(f64::from(options.background));
        let mut canvas = Mat::new_size_with_default(self.map.canvas, core::CV_8UC1, bg).map_err(VisionError::cv("allocating the image"))?;
        for (index, item) in scene.items.iter().enumerate() {
            self.draw_item(&mut canvas, item, options.supersample).map_err(|e| match e {
                VisionError::Render(m) => VisionError::Render(format!("item {index}: {m}")),
                other => other,
            })?;
        }
        let mut image = if self.map.map.empty() {
            canvas
        } else {
            let mut out = Mat::default();
            imgproc::remap(&canvas, &mut out, &self.map.map, &core::no_array(), imgproc::INTER_LINEAR, core::BORDER_CONSTANT, bg)
                .map_err(VisionError::cv("applying the lens distortion"))?;
            out
        };
        image = post_process(image, options)?;
        if options.color {
            let mut bgr = Mat::default();
            imgproc::cvt_color(&image, &mut bgr, imgproc::COLOR_GRAY2BGR, 0).map_err(VisionError::cv("converting to colour"))?;
            image = bgr;
        }
        Ok(image)
    }

    /// Draws one item into the ideal (undistorted) canvas.
    fn draw_item(&self, canvas: &mut Mat, item: &SceneItem, supersample: u32) -> Result<(), VisionError> {
        let pose = &item.camera_from_item;
        let q = pose.rotation.coords;
        let t = pose.translation.vector;
        ensure_finite("an item pose", &[q.x, q.y, q.z, q.w, t.x, t.y, t.z])?;
        let texture = texture(&item.kind)?;
        let (hw, hh) = (texture.width_mm / 2.0, texture.height_mm / 2.0);
        let corners = [Point3::new(-hw, hh, 0.0), Point3::new(hw, hh, 0.0), Point3::new(hw, -hh, 0.0), Point3::new(-hw, -hh, 0.0)];
        let in_camera: Vec<Point3<f64>> = corners.iter().map(|c| pose * c).collect();
        if in_camera.iter().all(|p| p.z < NEAR_MM) {
            // Entirely behind the camera: nothing to draw.
            return Ok(());
        }
        if in_camera.iter().any(|p| p.z < NEAR_MM) {
            return Err(VisionError::Render("the sticker crosses the plane of the lens".to_string()));
        }
        let (ox, oy) = self.map.offset;
        let c = &self.camera;
        let kc = Matrix3::new(c.fx, 0.0, c.cx + ox, 0.0, c.fy, c.cy + oy, 0.0, 0.0, 1.0);
        let projected: Vec<Point2<f64>> =
            in_camera.iter().map(|p| Point2::new(kc[(0, 0)] * p.x / p.z + kc[(0, 2)], kc[(1, 1)] * p.y / p.z + kc[(1, 2)])).collect();
        let (min_x, max_x) = projected.iter().fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), p| (lo.min(p.x), hi.max(p.x)));
        let (min_y, max_y) = projected.iter().fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), p| (lo.min(p.y), hi.max(p.y)));
        let size = self.map.canvas;
        let x0 = (min_x.floor() - 1.0).max(0.0);
        let y0 = (min_y.floor() - 1.0).max(0.0);
        let x1 = (max_x.ceil() + 2.0).min(f64::from(size.width));
        let y1 = (max_y.ceil() + 2.0).min(f64::from(size.height));
        if x1 <= x0 || y1 <= y0 {
            // Outside the field of view.
            return Ok(());
        }
        // The bounds are clamped to the canvas, whose size is an i32, so these casts are exact.
        let roi = Rect::new(x0 as i32, y0 as i32, (x1 - x0) as i32, (y1 - y0) as i32);
        let area = i64::from(roi.width) * i64::from(roi.height);
        let mut s = i64::from(supersample);
        while s > 1 && area * s * s > MAX_SUPERSAMPLED_PIXELS {
            s -= 1;
        }
        let s_f = s as f64;
        // Texture pixel (u, v) → item plane (X, Y): pixel centres sit at integer coordinates and
        // the texture's outer edges at -0.5 and size - 0.5, as OpenCV samples them.
        let (tw, th) = (f64::from(texture.image.cols()), f64::from(texture.image.rows()));
        let a = Matrix3::new(
            texture.width_mm / tw,
            0.0,
            (0.5 / tw - 0.5) * texture.width_mm,
            0.0,
            -texture.height_mm / th,
            (0.5 - 0.5 / th) * texture.height_mm,
            0.0,
            0.0,
            1.0,
        );
        let r = pose.rotation.to_rotation_matrix();
        let rm = r.matrix();
        let plane = Matrix3::new(rm[(0, 0)], rm[(0, 1)], t.x, rm[(1, 0)], rm[(1, 1)], t.y, rm[(2, 0)], rm[(2, 1)], t.z);
        // Canvas pixel → supersampled pixel: the s × s subsamples of a pixel average back to it.
        let ss = Matrix3::new(s_f, 0.0, s_f * (0.5 - x0) - 0.5, 0.0, s_f, s_f * (0.5 - y0) - 0.5, 0.0, 0.0, 1.0);
        let h = ss * kc * plane * a;
        let h_cv =
            Mat::from_slice_2d(&[[h[(0, 0)], h[(0, 1)], h[(0, 2)]], [h[(1, 0)], h[(1, 1)], h[(1, 2)]], [h[(2, 0)], h[(2, 1)], h[(2, 2)]]])
                .map_err(VisionError::cv("building the texture warp"))?;
        let mut region = canvas.roi_mut(roi).map_err(VisionError::cv("selecting the item's region"))?;
        let ss_size = Size::new(roi.width * s as i32, roi.height * s as i32);
        let mut big = Mat::default();
        imgproc::resize(&region, &mut big, ss_size, 0.0, 0.0, imgproc::INTER_NEAREST).map_err(VisionError::cv("supersampling"))?;
        imgproc::warp_perspective(
            &texture.image,
            &mut big,
            &h_cv,
            ss_size,
            // Bilinear sampling turns each texture edge into a ramp centred on the true edge, so
            // averaging the subsamples gives the exact coverage of each pixel; nearest sampling
            // would quantize edges to 1/s pixel (a few tenths of a millimetre of marker pose).
            imgproc::INTER_LINEAR,
            core::BORDER_TRANSPARENT,
            Scalar::all(0.0),
        )
        .map_err(VisionError::cv("drawing an item"))?;
        let mut small = Mat::default();
        imgproc::resize(&big, &mut small, Size::new(roi.width, roi.height), 0.0, 0.0, imgproc::INTER_AREA)
            .map_err(VisionError::cv("averaging subsamples"))?;
        small.copy_to(&mut region).map_err(VisionError::cv("drawing an item"))?;
        Ok(())
    }
}

/// Blur, exposure and noise, computed in floating point and rounded once at the end.
fn post_process(image: Mat, options: &RenderOptions) -> Result<Mat, VisionError> {
    if options.blur_sigma == 0.0 && options.gain == 1.0 && options.brightness == 0.0 && options.noise_sigma == 0.0 {
        return Ok(image);
    }
    let mut f = Mat::default();
    image.convert_to(&mut f, core::CV_32F, options.gain, options.brightness).map_err(VisionError::cv("converting the image"))?;
    if options.blur_sigma > 0.0 {
        let mut blurred = Mat::default();
        // Blurring after the gain is the same as before it: both are linear.
        imgproc::gaussian_blur(&f, &mut blurred, Size::new(0, 0), options.blur_sigma, options.blur_sigma, core::BORDER_REPLICATE)
            .map_err(VisionError::cv("blurring"))?;
        f = blurred;
    }
    if options.noise_sigma > 0.0 {
        let mut rng = ChaCha8Rng::seed_from_u64(options.seed);
        let sigma = options.noise_sigma as f32;
        let data = f.data_typed_mut::<f32>().map_err(VisionError::cv("adding noise"))?;
        let mut chunks = data.chunks_exact_mut(2);
        for pair in &mut chunks {
            let (a, b) = gaussian_pair(&mut rng);
            pair[0] += sigma * a;
            pair[1] += sigma * b;
        }
        for last in chunks.into_remainder() {
            *last += sigma * gaussian_pair(&mut rng).0;
        }
    }
    let mut out = Mat::default();
    f.convert_to(&mut out, core::CV_8U, 1.0, 0.0).map_err(VisionError::cv("converting the image"))?;
    Ok(out)
}

/// Two independent standard normal samples (Box-Muller).
fn gaussian_pair(rng: &mut ChaCha8Rng) -> (f32, f32) {
    // 1 - u lies in (0, 1], so its logarithm is finite.
    let u1: f32 = 1.0 - rng.random::<f32>();
    let u2: f32 = rng.random::<f32>();
    let r = (-2.0 * u1.ln()).sqrt();
    let theta = std::f32::consts::TAU * u2;
    (r * theta.cos(), r * theta.sin())
}

/// Computes where each distorted pixel looks in an ideal image large enough to hold all of it.
fn distortion_map(camera: &CameraModel) -> Result<DistortionMap, VisionError> {
    let size = camera.size();
    if !camera.has_distortion() {
        return Ok(DistortionMap { map: Mat::default(), canvas: size, offset: (0.0, 0.0) });
    }
    let (w, h) = (size.width, size.height);
    // The ideal image must cover where the border of the distorted image lands; sample the border
    // densely enough that the curve between samples cannot bulge out by a pixel.
    let mut border = Vec::new();
    for x in (0..w).step_by(4).chain([w - 1]) {
        border.push((f64::from(x), 0.0));
        border.push((f64::from(x), f64::from(h - 1)));
    }
    for y in (0..h).step_by(4).chain([h - 1]) {
        border.push((0.0, f64::from(y)));
        border.push((f64::from(w - 1), f64::from(y)));
    }
    let (mut min_x, mut min_y, mut max_x, mut max_y) = (0.0f64, 0.0f64, f64::from(w - 1), f64::from(h - 1));
    for (u, v) in border {
        if let Ok(p) = camera.undistort_pixel(&Point2::new(u, v)) {
            min_x = min_x.min(p.x);
            min_y = min_y.min(p.y);
            max_x = max_x.max(p.x);
            max_y = max_y.max(p.y);
        }
    }
    // A lens with extreme distortion would need an unbounded canvas; three times the image in
    // each direction is plenty for real lenses, and pixels beyond it show the background.
    let limit_x = f64::from(w);
    let limit_y = f64::from(h);
    let ox = (-min_x).clamp(0.0, limit_x).ceil() + 2.0;
    let oy = (-min_y).clamp(0.0, limit_y).ceil() + 2.0;
    let cw = (ox + max_x.min(2.0 * limit_x) + 3.0).ceil();
    let ch = (oy + max_y.min(2.0 * limit_y) + 3.0).ceil();
    let canvas = Size::new(cw as i32, ch as i32);

    let mut map =
        Mat::new_size_with_default(size, core::CV_32FC2, Scalar::all(-1.0)).map_err(VisionError::cv("allocating the lens map"))?;
    let fx = camera.fx;
    let fy = camera.fy;
    let cx = camera.cx + ox;
    let cy = camera.cy + oy;
    for v in 0..h {
        let row = map.at_row_mut::<core::Vec2f>(v).map_err(VisionError::cv("filling the lens map"))?;
        let mut guess = camera.pixel_to_normalized(&Point2::new(0.0, f64::from(v)));
        for (u, cell) in row.iter_mut().enumerate() {
            let distorted = camera.pixel_to_normalized(&Point2::new(u as f64, f64::from(v)));
            match camera.undistort_normalized_from(&distorted, &guess) {
                Some(n) => {
                    guess = n;
                    *cell = core::Vec2f::from([(fx * n.x + cx) as f32, (fy * n.y + cy) as f32]);
                }
                None => {
                    // Beyond the invertible part of the lens model: show the background, and
                    // restart the next pixel's search from its own distorted position.
                    guess = distorted;
                    *cell = core::Vec2f::from([-10.0, -10.0]);
                }
            }
        }
    }
    Ok(DistortionMap { map, canvas, offset: (ox, oy) })
}

fn check_size(what: &str, mm: f64) -> Result<(), VisionError> {
    ensure_finite(what, &[mm])?;
    if mm <= 0.0 {
        return Err(VisionError::InvalidArgument(format!("{what} must be positive, not {mm} mm")));
    }
    Ok(())
}

/// The printed texture of an item.
fn texture(kind: &ItemKind) -> Result<Texture, VisionError> {
    match kind {
        ItemKind::Marker { dictionary, id, size_mm } => {
            check_size("a marker size", *size_mm)?;
            let dict = Dictionary::new(dictionary)?;
            let cells = i32::try_from(dict.bits() + 2).map_err(|_| VisionError::Render("marker too large".to_string()))?;
            let marker = dict.draw(*id, (cells * CELL_PX) as u32)?;
            let image = white_border(&marker, CELL_PX)?;
            let side = size_mm * f64::from(cells + 2) / f64::from(cells);
            Ok(Texture { image, width_mm: side, height_mm: side })
        }
        ItemKind::Qr { text, size_mm } => {
            check_size("a QR code size", *size_mm)?;
            let (code, modules) = qr_code_image(text)?;
            let mut big = Mat::default();
            let side = modules * QR_MODULE_PX;
            imgproc::resize(&code, &mut big, Size::new(side, side), 0.0, 0.0, imgproc::INTER_NEAREST)
                .map_err(VisionError::cv("scaling a QR code"))?;
            let image = white_border(&big, QR_QUIET_MODULES * QR_MODULE_PX)?;
            let total = size_mm * f64::from(modules + 2 * QR_QUIET_MODULES) / f64::from(modules);
            Ok(Texture { image, width_mm: total, height_mm: total })
        }
        ItemKind::Chessboard { inner_cols, inner_rows, square_mm } => {
            check_size("a chessboard square", *square_mm)?;
            if *inner_cols < 2 || *inner_rows < 2 || *inner_cols > 200 || *inner_rows > 200 {
                return Err(VisionError::InvalidArgument(format!(
                    "a chessboard needs 2 to 200 inner corners each way, not {inner_cols} × {inner_rows}"
                )));
            }
            // Both are at most 200, so the conversions are exact.
            let (cols, rows) = (*inner_cols as i32 + 1, *inner_rows as i32 + 1);
            let mut board = Mat::new_rows_cols_with_default((rows + 2) * CELL_PX, (cols + 2) * CELL_PX, core::CV_8UC1, Scalar::all(255.0))
                .map_err(VisionError::cv("drawing a chessboard"))?;
            for r in 0..rows {
                for c in 0..cols {
                    if (r + c) % 2 == 0 {
                        let rect = Rect::new((c + 1) * CELL_PX, (r + 1) * CELL_PX, CELL_PX, CELL_PX);
                        let mut square = board.roi_mut(rect).map_err(VisionError::cv("drawing a chessboard"))?;
                        square.set_to(&Scalar::all(0.0), &core::no_array()).map_err(VisionError::cv("drawing a chessboard"))?;
                    }
                }
            }
            Ok(Texture { image: board, width_mm: square_mm * f64::from(cols + 2), height_mm: square_mm * f64::from(rows + 2) })
        }
    }
}

/// A white margin of `px` pixels on every side.
fn white_border(image: &Mat, px: i32) -> Result<Mat, VisionError> {
    let mut out = Mat::default();
    core::copy_make_border(image, &mut out, px, px, px, px, core::BORDER_CONSTANT, Scalar::all(255.0))
        .map_err(VisionError::cv("adding a white margin"))?;
    Ok(out)
}

/// The QR code's modules, one pixel each, without a quiet zone, and how many modules wide it is.
pub(crate) fn qr_code_image(text: &str) -> Result<(Mat, i32), VisionError> {
    if text.is_empty() {
        return Err(VisionError::InvalidArgument("a QR code needs some text".to_string()));
    }
    let mut encoder = QRCodeEncoder::create_def().map_err(VisionError::cv("creating the QR encoder"))?;
    let mut code = Mat::default();
    encoder.encode(text, &mut code).map_err(VisionError::cv("encoding a QR code"))?;
    if code.empty() {
        return Err(VisionError::Render(format!("OpenCV could not encode `{text}` as a QR code")));
    }
    // OpenCV's encoder may add its own white border; crop to the dark modules so the quiet zone
    // is exactly the one added here, whatever the OpenCV version does.
    let mut dark = Mat::default();
    core::compare(&code, &Scalar::all(128.0), &mut dark, core::CMP_LT).map_err(VisionError::cv("cropping a QR code"))?;
    let mut points: Vector<core::Point> = Vector::new();
    core::find_non_zero(&dark, &mut points).map_err(VisionError::cv("cropping a QR code"))?;
    let bounds = imgproc::bounding_rect(&points).map_err(VisionError::cv("cropping a QR code"))?;
    if bounds.width != bounds.height || bounds.width < 21 {
        return Err(VisionError::Render(format!(
            "the encoded QR code is {} × {} modules, not a square of at least 21",
            bounds.width, bounds.height
        )));
    }
    let cropped = Mat::roi(&code, bounds).map_err(VisionError::cv("cropping a QR code"))?;
    let owned = cropped.try_clone().map_err(VisionError::cv("cropping a QR code"))?;
    Ok((owned, bounds.width))
}

/// A grey image: the caller's own when it already is one, or a converted copy.
pub(crate) enum Grey<'a> {
    Borrowed(&'a Mat),
    Owned(Mat),
}

impl std::ops::Deref for Grey<'_> {
    type Target = Mat;

    fn deref(&self) -> &Mat {
        match self {
            Grey::Borrowed(m) => m,
            Grey::Owned(m) => m,
        }
    }
}

/// One grey channel of an 8-bit image; 3 channels are read as BGR and 4 as BGRA (OpenCV's order).
/// A grey image is used as it is, without a copy (half a millisecond at 1920 × 1080).
pub(crate) fn to_grey(image: &Mat) -> Result<Grey<'_>, VisionError> {
    if image.empty() {
        return Err(VisionError::EmptyImage);
    }
    if image.depth() != core::CV_8U {
        return Err(VisionError::BadImage(format!("expected 8-bit pixels, got OpenCV depth {}", image.depth())));
    }
    match image.channels() {
        1 if image.is_continuous() => Ok(Grey::Borrowed(image)),
        1 => Ok(Grey::Owned(image.try_clone().map_err(VisionError::cv("copying an image"))?)),
        3 | 4 => {
            let code = if image.channels() == 3 { imgproc::COLOR_BGR2GRAY } else { imgproc::COLOR_BGRA2GRAY };
            let mut grey = Mat::default();
            imgproc::cvt_color(image, &mut grey, code, 0).map_err(VisionError::cv("converting to grey"))?;
            Ok(Grey::Owned(grey))
        }
        n => Err(VisionError::BadImage(format!("expected 1, 3 or 4 channels, got {n}"))),
    }
}

/// A driver image as an OpenCV Mat (a copy). Three channels are taken as BGR, four as BGRA.
pub fn image_to_mat(image: &Image) -> Result<Mat, VisionError> {
    if image.width == 0 || image.height == 0 {
        return Err(VisionError::EmptyImage);
    }
    let kind = match image.channels {
        1 => core::CV_8UC1,
        3 => core::CV_8UC3,
        4 => core::CV_8UC4,
        n => return Err(VisionError::BadImage(format!("expected 1, 3 or 4 channels, got {n}"))),
    };
    let expected = u64::from(image.width) * u64::from(image.height) * u64::from(image.channels);
    if image.data.len() as u64 != expected {
        return Err(VisionError::BadImage(format!(
            "a {}×{} image with {} channels needs {expected} bytes, got {}",
            image.width,
            image.height,
            image.channels,
            image.data.len()
        )));
    }
    let rows = i32::try_from(image.height).map_err(|_| VisionError::BadImage("the image is too tall".to_string()))?;
    let cols = i32::try_from(image.width).map_err(|_| VisionError::BadImage("the image is too wide".to_string()))?;
    let mut mat = Mat::new_rows_cols_with_default(rows, cols, kind, Scalar::all(0.0)).map_err(VisionError::cv("allocating an image"))?;
    mat.data_bytes_mut().map_err(VisionError::cv("copying an image"))?.copy_from_slice(&image.data);
    Ok(mat)
}

/// An 8-bit OpenCV Mat with 1, 3 or 4 channels as a driver image (a copy).
pub fn mat_to_image(mat: &impl MatTraitConst) -> Result<Image, VisionError> {
    if mat.empty() {
        return Err(VisionError::EmptyImage);
    }
    if mat.depth() != core::CV_8U || mat.dims() != 2 {
        return Err(VisionError::BadImage(format!("expected a 2-D 8-bit image, got OpenCV type {}", mat.typ())));
    }
    let channels = match mat.channels() {
        n @ (1 | 3 | 4) => n as u8,
        n => return Err(VisionError::BadImage(format!("expected 1, 3 or 4 channels, got {n}"))),
    };
    let data = if mat.is_continuous() {
        mat.data_bytes().map_err(VisionError::cv("copying an image"))?.to_vec()
    } else {
        mat.try_clone().map_err(VisionError::cv("copying an image"))?.data_bytes().map_err(VisionError::cv("copying an image"))?.to_vec()
    };
    Ok(Image { width: mat.cols() as u32, height: mat.rows() as u32, channels, data })
}
