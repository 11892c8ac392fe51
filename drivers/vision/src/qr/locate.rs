//! Where the QR codes in a frame are: finder patterns (the three nested squares in a code's
//! corners) grouped into codes whose timing patterns the image confirms, each code's four outer
//! corners from a homography fitted to its finders' corners; and OpenCV's `detectMulti`, the
//! fallback locator. Nothing here decodes: `decode` reads what is inside the corners.

use super::{intersect, quad_area, quads_from_mat};
use crate::camera::CameraModel;
use crate::cv::CvError;
use crate::error::VisionError;
use crate::sorting::{Homography, PointPair};
use nalgebra::{Point2, Vector2};
use opencv::core::{self, Mat, Vec4i, Vector};
use opencv::imgproc;
use opencv::objdetect::{QRCodeDetector, QRCodeDetectorTraitConst};
use opencv::prelude::*;
use refine::{refine_by_edges, refine_corners};

mod refine;

/// The codes OpenCV's `QRCodeDetector::detectMulti` locates (40 to 130 ms on a 1920 × 1080
/// frame, and it misses small codes), as quadrilaterals of four corners.
pub(super) fn by_opencv(detector: &mut QRCodeDetector, grey: &Mat) -> Result<Vec<[Point2<f64>; 4]>, VisionError> {
    let mut points = Mat::default();
    let found = detector.detect_multi(grey, &mut points).map_err(VisionError::cv("detecting QR codes"))?;
    if found && !points.empty() {
        quads_from_mat(&points)
    } else {
        Ok(Vec::new())
    }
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

/// A code found by its finder patterns.
#[derive(Clone, Debug, PartialEq)]
pub(super) struct Located {
    /// The outer corners: top-left, top-right, bottom-right, bottom-left as printed.
    pub corners: [Point2<f64>; 4],
    /// The code's size in modules (17 + 4 × its version).
    pub modules: u32,
}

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
pub(super) fn by_finder_patterns(grey: &Mat, camera: Option<&CameraModel>) -> Result<(Vec<Located>, usize), VisionError> {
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
pub(super) struct Pixels<'a> {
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
    pub(super) fn at(&self, p: &Point2<f64>) -> Option<f64> {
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
        return if grid.shows_code(pixels) { Some(Located { corners: grid.corners()?, modules: grid.modules }) } else { None };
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
            return Some(Located { corners: quad, modules: n });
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
