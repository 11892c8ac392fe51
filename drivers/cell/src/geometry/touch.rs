//! Fine pose of a box-like instrument from touches on three mutually perpendicular faces.
//!
//! The instrument carries a fiducial marker. The marker gives a rough pose (a few millimetres); the
//! touch probe then measures points on three faces, and the planes through them give the fine pose.
//! Touch points are laid out in the marker frame because the rough pose is all the robot knows
//! before it touches anything.
//!
//! The instrument frame ("inst") has its origin at the corner where the three face planes meet and
//! axes parallel to the marker frame's axes. Keeping the axes parallel means `marker_from_inst` is a
//! pure translation that follows from the layout alone, and a handover offset written relative to
//! the instrument does not change meaning when the user adds or moves touch points.
//!
//! Probe-tip compensation: a touch reports the centre of the spherical tip, which is `tip_radius`
//! outside the real surface along the outward normal. Every fit below works on tip centres and
//! shifts each plane by `tip_radius` along its inward normal at the end.

use nalgebra::{Isometry3, Matrix2, Matrix3, Point3, Rotation3, Translation3, Unit, UnitQuaternion, Vector3};

use super::GeometryError;

/// The fewest points each face needs: three fix the top plane, two fix the second face's direction
/// within the top plane, one fixes the third face's offset.
const MIN_POINTS: [usize; 3] = [3, 2, 1];

/// The smallest sine of an angle accepted between directions that must not be parallel.
///
/// It is deliberately tiny: it only separates "no answer exists" from "an answer exists". How good
/// the answer is for a poorly spread layout is the job of `predict_placement`, not of this check.
const MIN_SINE: f64 = 1e-6;

/// The largest number of Levenberg–Marquardt iterations; the problem converges in a handful, and
/// the cap only guarantees that a pathological input cannot spin forever.
const MAX_ITERATIONS: usize = 100;

/// The iteration limit handed to nalgebra's iterative decompositions, so that they return `None`
/// instead of looping on a matrix they cannot converge on.
const DECOMPOSITION_ITERATIONS: usize = 1000;

/// How far beyond its touch points an instrument's faces extend, mm: the body a probe can touch
/// ([`TouchLayout::contact`]).
pub const FACE_MARGIN: f64 = 25.0;

/// Nominal touch points of an instrument, in the marker frame, grouped by face.
#[derive(Debug, Clone, PartialEq)]
pub struct TouchLayout {
    faces: [Vec<Point3<f64>>; 3],
    /// Outward unit normals of the nominal faces, marker frame.
    normals: [Unit<Vector3<f64>>; 3],
    /// Plane offsets along the outward normals: face k is `{x : normals[k]·x = offsets[k]}`.
    offsets: [f64; 3],
    /// Where the three nominal planes meet, marker frame.
    corner: Point3<f64>,
}

impl TouchLayout {
    /// A station's declared touch layout, if it declares a valid one.
    pub fn of_station(station: &crate::model::Station) -> Option<TouchLayout> {
        let touch = station.touch.as_ref()?;
        let faces: Vec<Vec<Point3<f64>>> =
            touch.faces.iter().map(|f| f.points.iter().map(|p| Point3::new(p[0], p[1], p[2])).collect()).collect();
        let faces: [Vec<Point3<f64>>; 3] = faces.try_into().ok()?;
        TouchLayout::new(faces).ok()
    }

    /// Where a station's marker is in its instrument frame: the inverse of its touch layout's
    /// corner, or the same frame when the station has no touch points.
    pub fn inst_from_marker(station: &crate::model::Station) -> Isometry3<f64> {
        match TouchLayout::of_station(station) {
            Some(layout) => layout.marker_from_inst().inverse(),
            None => Isometry3::identity(),
        }
    }

    /// Validates and stores a layout: face 0 needs at least three points that are not all
    /// collinear, face 1 at least two that do not all line up with face 0's normal (which would
    /// make face 1 parallel to face 0), face 2 at least one. Every coordinate must be finite, and
    /// each face must have the other faces' points clearly on one side of it, because that side is
    /// what defines "inside". The nominal planes are fitted to all of each face's points (with
    /// 3 + 2 + 1 points, the six-point planes), so neither the verdict nor the planes depend on the
    /// order the points are listed in.
    pub fn new(faces: [Vec<Point3<f64>>; 3]) -> Result<TouchLayout, GeometryError> {
        check_points(&faces)?;
        let Planes { mut normals, mut offsets } = fitted_planes(&faces)?;
        let extent = extent(&faces);
        for k in 0..3 {
            // The other faces' points are on the instrument, so they are inside this face's plane;
            // their mean is the most robust single witness of which side that is.
            let others: Vec<Point3<f64>> = (0..3).filter(|&j| j != k).flat_map(|j| faces[j].iter().copied()).collect();
            let mean = others.iter().fold(Vector3::zeros(), |acc, p| acc + p.coords) / others.len() as f64;
            let side = normals[k].dot(&mean) - offsets[k];
            if side.abs() <= MIN_SINE * extent {
                return Err(GeometryError::Degenerate(format!(
                    "the other faces' points lie on the plane of face {k}, so it is unclear which side of face {k} is outside"
                )));
            }
            if side > 0.0 {
                normals[k] = -normals[k];
                offsets[k] = -offsets[k];
            }
        }
        let corner = intersect_planes(&normals, &offsets)?;
        Ok(TouchLayout { faces, normals, offsets, corner })
    }

    /// The nominal points per face, marker frame, in the order the user gave them.
    pub fn faces(&self) -> &[Vec<Point3<f64>>; 3] {
        &self.faces
    }

    /// Outward unit normal of each face in the marker frame, decided from the nominal geometry
    /// alone (pointing away from the other faces' points), so it never depends on the order the
    /// user listed the points in.
    pub fn nominal_normals(&self) -> [Unit<Vector3<f64>>; 3] {
        self.normals
    }

    /// The nominal corner as a transform: marker_from_inst (translation only).
    pub fn marker_from_inst(&self) -> Isometry3<f64> {
        Isometry3::from_parts(Translation3::from(self.corner.coords), UnitQuaternion::identity())
    }

    /// Where to probe each nominal point, given a rough pose of the marker in the world:
    /// the probe's tip centre starts `approach` mm outside the face along the outward normal
    /// (plus the tip radius) and moves along -normal. One target per nominal point, face by face.
    ///
    /// Each target aims at its nominal point moved onto the nominal face plane, so that a point the
    /// user placed slightly off the face is still approached square to it. The arguments are not
    /// validated; a non-finite pose or radius gives non-finite targets, which a motion planner
    /// rejects anyway.
    pub fn probe_targets(&self, world_from_marker: &Isometry3<f64>, tip_radius: f64, approach: f64) -> Vec<ProbeTarget> {
        let mut targets = Vec::with_capacity(self.faces.iter().map(Vec::len).sum());
        for face in 0..3 {
            let normal = world_from_marker.rotation * self.normals[face];
            for point in &self.faces[face] {
                let surface = world_from_marker * self.on_plane(face, point);
                targets.push(ProbeTarget {
                    face,
                    start: surface + normal.into_inner() * (tip_radius + approach),
                    direction: -normal,
                    nominal_contact: surface + normal.into_inner() * tip_radius,
                });
            }
        }
        targets
    }

    /// Where a probe whose tip centre moves from `start` along the unit `direction` (world) first
    /// touches the instrument whose marker truly is at `world_from_marker`: the distance it
    /// travelled and its tip centre there, or `None` when it meets no face within `travel`.
    ///
    /// The instrument is a body, not three endless planes: each face is the plane through its
    /// first nominal point with its nominal normal, a contact counts only on the side a face
    /// faces (moving into it), and only within the box of the touch points' extent widened by
    /// [`FACE_MARGIN`] on every side. The tip centre stops one tip radius before the face. The
    /// simulated probe touches instruments with this, and the prediction of a placement
    /// replays its touches with it.
    pub fn contact(
        &self,
        world_from_marker: &Isometry3<f64>,
        start: &Point3<f64>,
        direction: &Vector3<f64>,
        travel: f64,
        tip_radius: f64,
    ) -> Option<(f64, Point3<f64>)> {
        let all = self.faces.iter().flatten();
        let lo = all.clone().fold(Vector3::repeat(f64::INFINITY), |m, p| m.inf(&p.coords)) - Vector3::repeat(FACE_MARGIN);
        let hi = all.fold(Vector3::repeat(f64::NEG_INFINITY), |m, p| m.sup(&p.coords)) + Vector3::repeat(FACE_MARGIN);
        let marker_from_world = world_from_marker.inverse();
        let mut best: Option<(f64, Point3<f64>)> = None;
        for (face, points) in self.faces.iter().enumerate() {
            let Some(on_face) = points.first() else { continue };
            let n = world_from_marker.rotation * self.normals[face].into_inner();
            let p0 = world_from_marker * on_face;
            let approach = direction.dot(&n);
            if approach > -1e-6 {
                continue;
            }
            let s = ((p0 - start).dot(&n) + tip_radius) / approach;
            let contact = start + direction * s;
            let on_body = (marker_from_world * (contact - n * tip_radius)).coords;
            let within = (0..3).all(|k| on_body[k] >= lo[k] && on_body[k] <= hi[k]);
            if s >= 0.0 && s <= travel && within && best.as_ref().is_none_or(|b| s < b.0) {
                best = Some((s, contact));
            }
        }
        best
    }

    /// The nominal point moved along its face's normal onto the nominal plane. The probe travels
    /// along the normal, so this is where it meets the face even if the user's point is a little
    /// off the plane; for the points that define the plane it is the point itself.
    fn on_plane(&self, face: usize, point: &Point3<f64>) -> Point3<f64> {
        let normal = self.normals[face].into_inner();
        point - normal * (normal.dot(&point.coords) - self.offsets[face])
    }
}

/// One probing move, in the world frame.
#[derive(Debug, Clone, PartialEq)]
pub struct ProbeTarget {
    /// The face this touch belongs to.
    pub face: usize,
    /// Where the tip centre starts, outside the face.
    pub start: Point3<f64>,
    /// The direction of travel: the face's inward normal.
    pub direction: Unit<Vector3<f64>>,
    /// The tip centre at the nominal contact, world.
    pub nominal_contact: Point3<f64>,
}

/// Measured tip centres in the world, grouped by face (any order within a face).
#[derive(Debug, Clone, PartialEq)]
pub struct Touches {
    /// Tip centres of face 0, 1 and 2.
    pub faces: [Vec<Point3<f64>>; 3],
}

/// The result of a fine localization: the station's pose in the world, in its two frames, and how
/// well the touches fit it.
#[derive(Debug, Clone, PartialEq)]
pub struct FinePose {
    /// The instrument frame (corner, marker-parallel axes) in the world.
    pub world_from_inst: crate::Pose,
    /// The marker frame in the world, refined by the touches: `world_from_inst` times the layout's
    /// inst_from_marker (a translation), kept beside it because the executor needs both.
    pub world_from_marker: crate::Pose,
    /// RMS distance of the (tip-compensated) points from their fitted planes, mm. It covers every
    /// point given, so for the six-point method it is zero on the six points it uses and shows how
    /// well any further points agree.
    pub rms_residual: f64,
}

/// The six-point method exactly as DESIGN.md says: plane 1 from the first three points of face 0
/// (n1 = (p2-p1)×(p3-p2)); face 1's plane made perpendicular to plane 1 by adding the projection of
/// one of its two points onto plane 1 along n1; face 2's plane from its point and its projections
/// onto planes 1 and 2; origin = intersection of the three planes; rotation orthonormalized by SVD
/// (Kabsch / R = U·Vᵀ, with the determinant fixed to +1) of the measured normals against the nominal
/// normals. Uses the first 3/2/1 points of each face. Probe-tip compensation: the points are tip
/// CENTRES; each real face lies `tip_radius` further along -outward normal (i.e. surface = centre
/// - r·n_out). The orientation (sign) of each measured normal is decided by the rough pose: flip it
///   if it points against `world_from_marker_rough.rotation * nominal_normal`.
pub fn fine_pose_six_point(
    layout: &TouchLayout,
    touches: &Touches,
    tip_radius: f64,
    world_from_marker_rough: &Isometry3<f64>,
) -> Result<FinePose, GeometryError> {
    check_arguments(tip_radius, world_from_marker_rough)?;
    check_points(&touches.faces)?;
    let Planes { mut normals, mut offsets } = six_point_planes(&touches.faces)?;
    for k in 0..3 {
        let expected = world_from_marker_rough.rotation * layout.normals[k];
        if normals[k].dot(&expected) < 0.0 {
            normals[k] = -normals[k];
            offsets[k] = -offsets[k];
        }
        // The planes so far pass through tip centres; the surface is one radius further in.
        offsets[k] -= tip_radius;
    }
    let corner = intersect_planes(&normals, &offsets)?;
    let rotation = kabsch(&normals, &layout.normals)?;
    Ok(assemble(layout, touches, tip_radius, corner, rotation))
}

/// Least-squares fit of three mutually perpendicular planes to any number (≥ 3/2/1, ≥ 6 in all)
/// of points: minimise Σ (n_k·p − d_k)² over the rotation (3 dof) and the three offsets, e.g.
/// Gauss-Newton/Levenberg–Marquardt on an axis-angle increment with the offsets solved in closed
/// form, starting from the six-point solution; tip compensation and sign convention as above.
/// With exactly 3+2+1 points it must agree with the six-point method (to 1e-6 mm).
///
/// The start is the six-point construction generalised to all points: face 0's normal is the
/// direction of least spread of its points, face 1's normal the direction of least spread within
/// the plane perpendicular to it, face 2's normal their cross product. With 3+2+1 points that is
/// exactly the six-point solution; with more it does not hinge on whichever points came first.
pub fn fine_pose_least_squares(
    layout: &TouchLayout,
    touches: &Touches,
    tip_radius: f64,
    world_from_marker_rough: &Isometry3<f64>,
) -> Result<FinePose, GeometryError> {
    check_arguments(tip_radius, world_from_marker_rough)?;
    check_points(&touches.faces)?;
    let centroids = touches.faces.each_ref().map(|face| centroid(face));
    let scatters = [0, 1, 2].map(|k| scatter(&touches.faces[k], &centroids[k]));

    let mut normals = initial_normals(&scatters)?;
    for (k, normal) in normals.iter_mut().enumerate() {
        if normal.dot(&(world_from_marker_rough.rotation * layout.normals[k])) < 0.0 {
            *normal = -*normal;
        }
    }
    let mut rotation = kabsch(&normals, &layout.normals)?;

    // With the rotation fixed, each offset's least-squares value is the mean of n_k·p over the
    // face, which leaves Σ_k n_kᵀ C_k n_k (C_k the scatter matrix of face k) to minimise over the
    // rotation alone. With n_k(ω) ≈ n_k + ω×n_k, a point's residual n_k·u (u = p − centroid) has the
    // gradient n_k×u, so the Gauss-Newton system sums to [n_k]× C_k [n_k]×ᵀ and [n_k]× C_k n_k.
    let cost = |rotation: &UnitQuaternion<f64>| -> f64 {
        (0..3)
            .map(|k| {
                let n = rotation * layout.normals[k].into_inner();
                n.dot(&(scatters[k] * n))
            })
            .sum()
    };
    let mut current = cost(&rotation);
    let mut lambda = 0.0;
    for _ in 0..MAX_ITERATIONS {
        let mut gradient = Vector3::zeros();
        let mut hessian = Matrix3::zeros();
        for (scatter, nominal) in scatters.iter().zip(&layout.normals) {
            let n = rotation * nominal.into_inner();
            let cross = n.cross_matrix();
            gradient += cross * (scatter * n);
            hessian += cross * scatter * cross.transpose();
        }
        let damped = hessian + Matrix3::from_diagonal(&hessian.diagonal()) * lambda;
        let Some(cholesky) = damped.cholesky() else {
            return Err(GeometryError::Degenerate("the touch points do not pin down the rotation (singular normal equations)".into()));
        };
        let step = cholesky.solve(&(-gradient));
        let candidate = UnitQuaternion::new(step) * rotation;
        let next = cost(&candidate);
        if next <= current {
            rotation = candidate;
            current = next;
            lambda *= 0.1;
            if step.norm() < 1e-14 {
                break;
            }
        } else {
            // A rejected step means rounding noise near the minimum or a start far from it; more
            // damping helps the second case and, once it is large, ends the first.
            lambda = if lambda == 0.0 { 1e-3 } else { lambda * 10.0 };
            if lambda > 1e8 {
                break;
            }
        }
    }

    let mut offsets = [0.0; 3];
    let mut final_normals = layout.normals;
    for k in 0..3 {
        final_normals[k] = rotation * layout.normals[k];
        offsets[k] = final_normals[k].dot(&centroids[k].coords) - tip_radius;
    }
    let corner = intersect_planes(&final_normals, &offsets)?;
    Ok(assemble(layout, touches, tip_radius, corner, rotation))
}

/// The handover pose in the world: world_from_inst * inst_from_handover.
pub fn handover_in_world(world_from_inst: &Isometry3<f64>, inst_from_handover: &Isometry3<f64>) -> Isometry3<f64> {
    world_from_inst * inst_from_handover
}

/// Position error (mm) and angle error (rad) between two poses.
///
/// The angle is that of the relative rotation, computed with `atan2` so that it stays accurate for
/// tiny angles, where an `acos` of the quaternion's scalar part would lose half the digits.
pub fn pose_error(a: &Isometry3<f64>, b: &Isometry3<f64>) -> (f64, f64) {
    let position = (a.translation.vector - b.translation.vector).norm();
    let angle = a.rotation.angle_to(&b.rotation);
    (position, angle)
}

/// The tip centres a probe would report touching the instrument whose true pose is
/// `world_from_marker_true`, at the layout's nominal points (noise-free).
pub fn ideal_touches(layout: &TouchLayout, world_from_marker_true: &Isometry3<f64>, tip_radius: f64) -> Touches {
    let faces = [0, 1, 2].map(|face| {
        let normal = (world_from_marker_true.rotation * layout.normals[face]).into_inner();
        layout.faces[face].iter().map(|point| world_from_marker_true * layout.on_plane(face, point) + normal * tip_radius).collect()
    });
    Touches { faces }
}

/// Rejects a negative or non-finite tip radius and a rough pose that is not finite, because either
/// would silently poison every plane.
fn check_arguments(tip_radius: f64, rough: &Isometry3<f64>) -> Result<(), GeometryError> {
    if !(tip_radius.is_finite() && tip_radius >= 0.0) {
        return Err(GeometryError::InvalidArgument(format!(
            "the tip radius must be a finite non-negative number of millimetres, not {tip_radius}"
        )));
    }
    let finite = rough.translation.vector.iter().chain(rough.rotation.coords.iter()).all(|v| v.is_finite());
    if !finite {
        return Err(GeometryError::InvalidArgument("the rough pose contains a coordinate that is not a finite number".into()));
    }
    Ok(())
}

/// Checks the per-face counts and that every coordinate is finite. NaN must be caught here: every
/// later degeneracy test is a comparison, and a comparison with NaN is silently false.
fn check_points(faces: &[Vec<Point3<f64>>; 3]) -> Result<(), GeometryError> {
    for (face, points) in faces.iter().enumerate() {
        if points.len() < MIN_POINTS[face] {
            return Err(GeometryError::TooFewPoints { face, needed: MIN_POINTS[face], got: points.len() });
        }
        if let Some(index) = points.iter().position(|p| !p.coords.iter().all(|v| v.is_finite())) {
            return Err(GeometryError::Degenerate(format!("point {index} of face {face} has a coordinate that is not a finite number")));
        }
    }
    Ok(())
}

/// Three planes `normals[k]·x = offsets[k]`.
struct Planes {
    normals: [Unit<Vector3<f64>>; 3],
    offsets: [f64; 3],
}

/// The three planes of the six-point construction through the given points (no tip compensation,
/// normals not yet oriented).
///
/// Face 1's plane contains its two points and the projection of the first onto plane 1 along n1,
/// so its normal is (q2 − q1) × n1; that product is used directly because it is the same plane and
/// stays defined when the point happens to lie on plane 1 already. Likewise face 2's plane through
/// its point and that point's projections along n1 and n2 has the normal n1 × n2.
fn six_point_planes(faces: &[Vec<Point3<f64>>; 3]) -> Result<Planes, GeometryError> {
    let (p1, p2, p3) = (faces[0][0], faces[0][1], faces[0][2]);
    let (a, b) = (p2 - p1, p3 - p2);
    let n1 = a.cross(&b);
    if n1.norm() <= MIN_SINE * a.norm() * b.norm() {
        return Err(GeometryError::Degenerate("the first three points of face 0 are collinear or coincide".into()));
    }
    let n1 = Unit::new_normalize(n1);

    let (q1, q2) = (faces[1][0], faces[1][1]);
    let along = q2 - q1;
    let n2 = along.cross(&n1);
    if n2.norm() <= MIN_SINE * along.norm() {
        return Err(GeometryError::Degenerate(
            "the first two points of face 1 coincide or line up with face 0's normal, so face 1 would be parallel to face 0".into(),
        ));
    }
    let n2 = Unit::new_normalize(n2);
    let n3 = Unit::new_normalize(n1.cross(&n2));
    let s = faces[2][0];
    Ok(Planes { normals: [n1, n2, n3], offsets: [n1.dot(&p1.coords), n2.dot(&q1.coords), n3.dot(&s.coords)] })
}

/// The three mutually perpendicular planes of [`initial_normals`] through each face's centroid.
fn fitted_planes(faces: &[Vec<Point3<f64>>; 3]) -> Result<Planes, GeometryError> {
    let centroids = faces.each_ref().map(|face| centroid(face));
    let scatters = [0, 1, 2].map(|k| scatter(&faces[k], &centroids[k]));
    let normals = initial_normals(&scatters)?;
    let offsets = [0, 1, 2].map(|k| normals[k].dot(&centroids[k].coords));
    Ok(Planes { normals, offsets })
}

/// The largest distance of any point from the centroid of all points: the layout's length scale.
fn extent(faces: &[Vec<Point3<f64>>; 3]) -> f64 {
    let all: Vec<Point3<f64>> = faces.iter().flatten().copied().collect();
    let centre = centroid(&all);
    all.iter().map(|p| (p - centre).norm()).fold(0.0, f64::max)
}

fn centroid(points: &[Point3<f64>]) -> Point3<f64> {
    let sum = points.iter().fold(Vector3::zeros(), |acc, p| acc + p.coords);
    Point3::from(sum / points.len().max(1) as f64)
}

/// Σ (p − c)(p − c)ᵀ over the points.
fn scatter(points: &[Point3<f64>], centre: &Point3<f64>) -> Matrix3<f64> {
    points.iter().fold(Matrix3::zeros(), |acc, p| {
        let u = p - centre;
        acc + u * u.transpose()
    })
}

/// The starting normals of the least-squares fit (see `fine_pose_least_squares`), unoriented.
fn initial_normals(scatters: &[Matrix3<f64>; 3]) -> Result<[Unit<Vector3<f64>>; 3], GeometryError> {
    let eigen = scatters[0]
        .try_symmetric_eigen(f64::EPSILON, DECOMPOSITION_ITERATIONS)
        .ok_or_else(|| GeometryError::Degenerate("the spread of face 0's points could not be decomposed".into()))?;
    let mut order = [0, 1, 2];
    order.sort_by(|&i, &j| eigen.eigenvalues[i].total_cmp(&eigen.eigenvalues[j]));
    let (middle, largest) = (eigen.eigenvalues[order[1]], eigen.eigenvalues[order[2]]);
    // The middle eigenvalue is the spread across the best-fit line; without it the points are
    // collinear (or coincide) and any plane through the line fits them.
    if largest <= 0.0 || middle <= MIN_SINE * MIN_SINE * largest {
        return Err(GeometryError::Degenerate("the points of face 0 are collinear or coincide".into()));
    }
    let n1 = Unit::new_normalize(eigen.eigenvectors.column(order[0]).into_owned());

    // Face 1's normal lies in the plane perpendicular to n1; in that plane it is the direction
    // across which face 1's points spread least.
    let e1 = Unit::new_normalize(n1.cross(&any_perpendicular(&n1)));
    let e2 = Unit::new_normalize(n1.cross(&e1));
    let c = &scatters[1];
    let projected = Matrix2::new(
        e1.dot(&(c * e1.into_inner())),
        e1.dot(&(c * e2.into_inner())),
        e2.dot(&(c * e1.into_inner())),
        e2.dot(&(c * e2.into_inner())),
    );
    let eigen2 = projected
        .try_symmetric_eigen(f64::EPSILON, DECOMPOSITION_ITERATIONS)
        .ok_or_else(|| GeometryError::Degenerate("the spread of face 1's points could not be decomposed".into()))?;
    let (low, high) = if eigen2.eigenvalues[0] <= eigen2.eigenvalues[1] { (0, 1) } else { (1, 0) };
    let (spread_low, spread_high) = (eigen2.eigenvalues[low], eigen2.eigenvalues[high]);
    if spread_high <= MIN_SINE * MIN_SINE * c.trace() || spread_high <= 0.0 {
        return Err(GeometryError::Degenerate(
            "the points of face 1 coincide or line up with face 0's normal, so face 1 would be parallel to face 0".into(),
        ));
    }
    if spread_high - spread_low <= MIN_SINE * spread_high {
        return Err(GeometryError::Degenerate("the points of face 1 spread equally in every direction, so its normal is undefined".into()));
    }
    let v = eigen2.eigenvectors.column(low);
    let n2 = Unit::new_normalize(e1.into_inner() * v[0] + e2.into_inner() * v[1]);
    let n3 = Unit::new_normalize(n1.cross(&n2));
    Ok([n1, n2, n3])
}

/// A unit vector not parallel to `v`: the coordinate axis along which `v` is shortest.
fn any_perpendicular(v: &Vector3<f64>) -> Vector3<f64> {
    let a = v.abs();
    if a.x <= a.y && a.x <= a.z {
        Vector3::x()
    } else if a.y <= a.z {
        Vector3::y()
    } else {
        Vector3::z()
    }
}

/// The point where the planes `normals[k]·x = offsets[k]` meet.
fn intersect_planes(normals: &[Unit<Vector3<f64>>; 3], offsets: &[f64; 3]) -> Result<Point3<f64>, GeometryError> {
    let system = Matrix3::from_rows(&[normals[0].transpose(), normals[1].transpose(), normals[2].transpose()]);
    let rhs = Vector3::new(offsets[0], offsets[1], offsets[2]);
    let solution = system.lu().solve(&rhs).ok_or_else(|| GeometryError::Degenerate("the three planes do not meet in one point".into()))?;
    if !solution.iter().all(|v| v.is_finite()) {
        return Err(GeometryError::Degenerate("the three planes do not meet in one point".into()));
    }
    Ok(Point3::from(solution))
}

/// The proper rotation R that best maps the nominal normals onto the measured ones: with
/// H = Σ measured·nominalᵀ = U·S·Vᵀ, R = U·diag(1, 1, det(U·Vᵀ))·Vᵀ. The determinant fix keeps a
/// mirror image out when the rough pose flipped an odd number of normals.
fn kabsch(measured: &[Unit<Vector3<f64>>; 3], nominal: &[Unit<Vector3<f64>>; 3]) -> Result<UnitQuaternion<f64>, GeometryError> {
    let h = (0..3).fold(Matrix3::zeros(), |acc, k| acc + measured[k].into_inner() * nominal[k].transpose());
    let svd = h
        .try_svd(true, true, f64::EPSILON, DECOMPOSITION_ITERATIONS)
        .ok_or_else(|| GeometryError::Degenerate("the normals could not be orthonormalized (SVD did not converge)".into()))?;
    let (Some(u), Some(v_t)) = (svd.u, svd.v_t) else {
        return Err(GeometryError::Degenerate("the normals could not be orthonormalized (SVD gave no factors)".into()));
    };
    // nalgebra orders the singular values of a 3×3 SVD from largest to smallest, so the last
    // column is the one whose sign costs the least to flip.
    let mut fix = Matrix3::identity();
    if (u * v_t).determinant() < 0.0 {
        fix[(2, 2)] = -1.0;
    }
    let r = u * fix * v_t;
    if !r.iter().all(|v| v.is_finite()) {
        return Err(GeometryError::Degenerate("the normals could not be orthonormalized".into()));
    }
    Ok(UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(r)))
}

/// Builds the fine pose from the corner and rotation, and the residual of every touch point.
fn assemble(layout: &TouchLayout, touches: &Touches, tip_radius: f64, corner: Point3<f64>, rotation: UnitQuaternion<f64>) -> FinePose {
    let world_from_inst = Isometry3::from_parts(Translation3::from(corner.coords), rotation);
    let world_from_marker = world_from_inst * layout.marker_from_inst().inverse();
    let mut sum = 0.0;
    let mut count = 0usize;
    for k in 0..3 {
        let normal = rotation * layout.normals[k];
        let offset = normal.dot(&corner.coords);
        for p in &touches.faces[k] {
            let residual = normal.dot(&p.coords) - tip_radius - offset;
            sum += residual * residual;
            count += 1;
        }
    }
    FinePose { world_from_inst, world_from_marker, rms_residual: (sum / count.max(1) as f64).sqrt() }
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use crate::units::Degrees;

    /// The example layout of DESIGN.md (3 + 2 + 1 points), for the geometry's unit tests.
    pub(crate) fn example() -> TouchLayout {
        TouchLayout::new([
            vec![Point3::new(10.0, 10.0, 0.0), Point3::new(50.0, 10.0, 0.0), Point3::new(30.0, 50.0, 0.0)],
            vec![Point3::new(10.0, -5.0, -15.0), Point3::new(50.0, -5.0, -15.0)],
            vec![Point3::new(65.0, 20.0, -15.0)],
        ])
        .unwrap()
    }

    #[test]
    fn example_layout_has_the_documented_corner_and_normals() {
        let layout = example();
        assert!((layout.marker_from_inst().translation.vector - Vector3::new(65.0, -5.0, 0.0)).norm() < 1e-12);
        assert_eq!(layout.marker_from_inst().rotation, UnitQuaternion::identity());
        let n = layout.nominal_normals();
        assert!((n[0].into_inner() - Vector3::z()).norm() < 1e-12);
        assert!((n[1].into_inner() + Vector3::y()).norm() < 1e-12);
        assert!((n[2].into_inner() - Vector3::x()).norm() < 1e-12);
    }

    #[test]
    fn kabsch_recovers_a_rotation_and_never_returns_a_mirror() {
        let truth = crate::pose::rotation_from_rpy(Degrees::new(17.0), Degrees::new(-11.0), Degrees::new(63.0));
        let nominal = [Vector3::x_axis(), Vector3::y_axis(), Vector3::z_axis()];
        let measured = nominal.map(|n| truth * n);
        let r = kabsch(&measured, &nominal).unwrap();
        assert!(r.angle_to(&truth) < 1e-12);
        // Flipping one normal makes the best orthogonal fit a mirror; the result must stay proper.
        let mirrored = [measured[0], measured[1], -measured[2]];
        let r = kabsch(&mirrored, &nominal).unwrap();
        assert!((r.to_rotation_matrix().matrix().determinant() - 1.0).abs() < 1e-12);
    }

    #[test]
    fn probe_targets_start_outside_and_move_inward() {
        let layout = example();
        let rough = Isometry3::translation(100.0, 0.0, 0.0);
        let targets = layout.probe_targets(&rough, 5.0, 10.0);
        assert_eq!(targets.len(), 6);
        assert_eq!(targets.iter().map(|t| t.face).collect::<Vec<_>>(), vec![0, 0, 0, 1, 1, 2]);
        // The first top point (10, 10, 0) is at (110, 10, 0) in the world; its tip centre at contact
        // is one radius above, and the approach starts ten millimetres higher still.
        assert!((targets[0].nominal_contact - Point3::new(110.0, 10.0, 5.0)).norm() < 1e-12);
        assert!((targets[0].start - Point3::new(110.0, 10.0, 15.0)).norm() < 1e-12);
        assert!((targets[0].direction.into_inner() + Vector3::z()).norm() < 1e-12);
        // The side point (65, 20, -15) is approached from +x.
        assert!((targets[5].start - Point3::new(180.0, 20.0, -15.0)).norm() < 1e-12);
        assert!((targets[5].direction.into_inner() + Vector3::x()).norm() < 1e-12);
    }

    #[test]
    fn nan_touch_is_a_typed_error() {
        let layout = example();
        let mut touches = ideal_touches(&layout, &Isometry3::identity(), 5.0);
        touches.faces[1][1].y = f64::NAN;
        for result in [
            fine_pose_six_point(&layout, &touches, 5.0, &Isometry3::identity()),
            fine_pose_least_squares(&layout, &touches, 5.0, &Isometry3::identity()),
        ] {
            assert!(matches!(result, Err(GeometryError::Degenerate(_))), "{result:?}");
        }
        let touches = ideal_touches(&layout, &Isometry3::identity(), 5.0);
        assert!(matches!(fine_pose_least_squares(&layout, &touches, -1.0, &Isometry3::identity()), Err(GeometryError::InvalidArgument(_))));
    }
}
