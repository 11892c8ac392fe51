//! Which frames are linked by known transforms, and where a statically known pose lies.
//!
//! Two frames are linked when a chain of declared transforms joins them: an arm's mount links its
//! base to the frame it is mounted in, an arm links its base to its tool, a camera links to the
//! frame it is on, a station's instrument and marker frames link to `world` through localization.
//! An arm can use a pose only in a frame linked to its base.

use crate::model::{Frame, Lab, Pose};
use nalgebra::{Isometry3, Point3};
use std::collections::HashMap;

pub struct FrameGraph {
    parent: HashMap<Frame, Frame>,
}

impl FrameGraph {
    pub fn new(lab: &Lab) -> FrameGraph {
        let mut graph = FrameGraph { parent: HashMap::new() };
        for arm in &lab.arms {
            graph.union(Frame::ArmBase(arm.name.clone()), Frame::ArmTool(arm.name.clone()));
            if let Some(mount) = &arm.mount {
                graph.union(Frame::ArmBase(arm.name.clone()), mount.frame.clone());
            }
        }
        for camera in &lab.cameras {
            if let Some(on) = &camera.on {
                graph.union(Frame::Camera(camera.name.clone()), on.clone());
            }
        }
        for station in &lab.stations {
            graph.union(Frame::Inst(station.name.clone()), Frame::Marker(station.name.clone()));
            // Localization measures the station from the cell: with the camera (a marker), or from
            // the docked base's nominal pose (`at`).
            if station.marker.is_some() || station.at.is_some() {
                graph.union(Frame::Inst(station.name.clone()), Frame::World);
            }
        }
        for set in &lab.markers {
            for (id, pose) in &set.markers {
                graph.union(Frame::Landmark(set.name.clone(), *id), pose.frame.clone());
            }
        }
        // A scanner's pose comes out in the frame of its markers.
        for scanner in &lab.scanners {
            if let Some(set) = lab.marker_set(&scanner.markers) {
                if let Some((_, first)) = set.markers.first() {
                    graph.union(Frame::Camera(scanner.camera.clone()), first.frame.clone());
                }
            }
        }
        graph
    }

    fn find(&self, frame: &Frame) -> Frame {
        let mut current = frame.clone();
        let mut steps = 0;
        while let Some(parent) = self.parent.get(&current) {
            if *parent == current || steps > 10_000 {
                break;
            }
            current = parent.clone();
            steps += 1;
        }
        current
    }

    fn union(&mut self, a: Frame, b: Frame) {
        let ra = self.find(&a);
        let rb = self.find(&b);
        if ra != rb {
            self.parent.insert(ra, rb);
        }
    }

    pub fn linked(&self, a: &Frame, b: &Frame) -> bool {
        a == b || self.find(a) == self.find(b)
    }
}

/// How a frame sits in `world`, when that is known before the run.
#[derive(Clone, Debug)]
pub struct Placement {
    pub world_from_frame: Isometry3<f64>,
    /// True when it rests on a nominal pose (a station's `at`) that localization will correct.
    pub nominal: bool,
}

pub fn placement(lab: &Lab, frame: &Frame) -> Option<Placement> {
    placement_depth(lab, frame, 0)
}

fn placement_depth(lab: &Lab, frame: &Frame, depth: usize) -> Option<Placement> {
    if depth > 8 {
        return None;
    }
    let via = |pose: &Pose, nominal: bool| -> Option<Placement> {
        let parent = placement_depth(lab, &pose.frame, depth + 1)?;
        Some(Placement { world_from_frame: parent.world_from_frame * pose.isometry(), nominal: nominal || parent.nominal })
    };
    match frame {
        Frame::World => Some(Placement { world_from_frame: Isometry3::identity(), nominal: false }),
        Frame::ArmBase(arm) => via(lab.arm(arm)?.mount.as_ref()?, false),
        Frame::Landmark(set, id) => {
            let set = lab.marker_set(set)?;
            let pose = set.markers.iter().find(|(i, _)| i == id).map(|(_, p)| p)?;
            via(pose, false)
        }
        Frame::Camera(camera) => {
            let camera = lab.camera(camera)?;
            let on = camera.on.as_ref()?;
            let parent = placement_depth(lab, on, depth + 1)?;
            let mount = camera.mount.as_ref().map(Pose::isometry).unwrap_or_else(Isometry3::identity);
            Some(Placement { world_from_frame: parent.world_from_frame * mount, nominal: parent.nominal })
        }
        Frame::Inst(station) => via(lab.station(station)?.at.as_ref()?, true),
        Frame::ArmTool(_) | Frame::Marker(_) => None,
    }
}

/// Where a statically known pose lies relative to an arm's work envelope.
#[derive(Clone, Debug, PartialEq)]
pub struct ReachCheck {
    /// Distance from the arm's base origin to the target, mm.
    pub distance: f64,
    pub reach: f64,
    pub min_reach: f64,
    pub nominal: bool,
}

impl ReachCheck {
    pub fn outside(&self) -> bool {
        self.distance > self.reach || self.distance < self.min_reach
    }

    /// Inside, but within 5 % of the reach from its outer edge.
    pub fn near_edge(&self) -> bool {
        !self.outside() && self.distance > 0.95 * self.reach
    }
}

/// `None` when the pose or the arm's base is not known before the run.
pub fn reach(lab: &Lab, arm: &str, position: Point3<f64>, frame: &Frame) -> Option<ReachCheck> {
    let arm_model = lab.arm(arm)?;
    if arm_model.reach <= 0.0 {
        return None;
    }
    let target = placement(lab, frame)?;
    let base = placement(lab, &Frame::ArmBase(arm.to_string()))?;
    let in_base = base.world_from_frame.inverse() * target.world_from_frame * position;
    Some(ReachCheck { distance: in_base.coords.norm(), reach: arm_model.reach, min_reach: arm_model.min_reach, nominal: target.nominal })
}
