//! Cameras, and what sees through them: marker sets, hand-held scanners and their buttons.

use super::contents::{Contents, FieldValue};
use super::{LabBuilder, ARUCO_DICTIONARIES};
use crate::model::{self, DeviceKind, Frame, Pose};
use crate::symbols::Entity;
use labflow_cell::units::Millimetres;
use labflow_grammar::ast::{Decl, KeyKind};
use labflow_grammar::{did_you_mean, Diagnostic, Span};
use std::collections::HashMap;

impl LabBuilder<'_> {
    pub(super) fn camera(&mut self, decl: &Decl, c: &Contents) -> model::Camera {
        let name = &decl.name.name;
        let resolution = match c.fields.get("resolution") {
            Some((FieldValue::Resolution(w, h), _)) => Some((*w, *h)),
            _ => None,
        };
        let mount = c.pose("mount");
        let on = c.frame("on").or_else(|| mount.as_ref().map(|m| m.frame.clone()));
        if let (Some(on), Some(mount)) = (&on, &mount) {
            if *on != mount.frame {
                self.error(
                    "E0301",
                    format!("camera `{name}` is on `{on}` but its mount pose is in `{}`", mount.frame),
                    c.span("mount").unwrap_or(decl.name.span),
                    format!("expected a pose in `{on}`"),
                );
            }
        }
        let connection = self.connection(DeviceKind::Camera, decl, c, "device");
        model::Camera { name: name.clone(), on, mount, intrinsics: c.text("intrinsics"), resolution, connection }
    }

    /// A camera named by an arm's `camera:` field sits on that arm's tool, unless it says otherwise.
    pub(super) fn link_cameras(&mut self, lab: &mut model::Lab, claims: &HashMap<String, (String, Span)>) {
        for camera in &mut lab.cameras {
            let Some((arm, span)) = claims.get(&camera.name) else { continue };
            let tool = Frame::ArmTool(arm.clone());
            match &camera.on {
                None => camera.on = Some(tool),
                Some(on) if *on == tool => {}
                Some(on) => self.diagnostics.push(
                    Diagnostic::error(
                        "E0112",
                        format!("arm `{arm}` carries camera `{}`, but the camera says it is on `{on}`", camera.name),
                        *span,
                        "carried here",
                    )
                    .with_hint(format!("declare the camera `on: {arm}.tool`, or remove it from the arm")),
                ),
            }
        }
    }

    pub(super) fn marker_set(&mut self, entity: &Entity, c: &Contents) -> model::MarkerSet {
        let family = c.text("family").unwrap_or_else(|| "aruco".to_string());
        let dict = c.text("dict").unwrap_or_default();
        if family != "aruco" && family != "apriltag" {
            self.error(
                "E0205",
                format!("unknown marker family \"{family}\""),
                c.span("family").unwrap_or(entity.decl.name.span),
                "expected \"aruco\" or \"apriltag\"",
            );
        } else if family == "aruco" && !dict.is_empty() && !ARUCO_DICTIONARIES.contains(&dict.as_str()) {
            let mut d = Diagnostic::error(
                "E0205",
                format!("unknown ArUco dictionary \"{dict}\""),
                c.span("dict").unwrap_or(entity.decl.name.span),
                "no such dictionary",
            );
            if let Some(near) = did_you_mean(&dict, ARUCO_DICTIONARIES.iter().copied()) {
                d = d.with_hint(format!("did you mean \"{near}\"?"));
            }
            self.diagnostics.push(d);
        }
        let mut markers: Vec<(u32, Pose)> = Vec::new();
        for (key, span, pose) in &c.entries {
            if let Some((_, first)) = markers.first() {
                if first.frame != pose.frame {
                    self.error(
                        "E0201",
                        format!(
                            "every marker of `{}` must be in one frame: this one is in `{}`, the first in `{}`",
                            entity.name, pose.frame, first.frame
                        ),
                        *span,
                        "another frame",
                    );
                }
            }
            if let KeyKind::Number(id) = key {
                match id.parse::<u32>() {
                    Ok(id) => markers.push((id, pose.clone())),
                    Err(_) => self.error("E0205", format!("marker id {id} is too large"), *span, "too large"),
                }
            }
        }
        model::MarkerSet { name: entity.name.clone(), family, dict, size: c.quantity::<Millimetres>("size").unwrap_or_default(), markers }
    }
}

impl LabBuilder<'_> {
    /// A scanner, once it names its camera and markers (a missing one is reported as missing).
    pub(super) fn scanner(&mut self, name: &str, c: &Contents) -> Option<model::Scanner> {
        let fuse = match c.text("fuse") {
            None => model::Fuse::default(),
            Some(text) => model::Fuse::from_name(&text).unwrap_or_else(|| {
                if let Some(span) = c.span("fuse") {
                    let mut d = Diagnostic::error(
                        "E0205",
                        format!("a scanner fuses \"nearest\" or \"all\", not \"{text}\""),
                        span,
                        "no such choice",
                    )
                    .with_hint("\"nearest\" takes the nearest marker's pose; \"all\" averages every marker in view");
                    if let Some(near) = did_you_mean(&text, model::Fuse::NAMES) {
                        d = d.with_hint(format!("did you mean \"{near}\"?"));
                    }
                    self.diagnostics.push(d);
                }
                model::Fuse::default()
            }),
        };
        let (Some(camera), Some(markers)) = (c.reference("camera"), c.reference("markers")) else { return None };
        Some(model::Scanner {
            name: name.to_string(),
            camera,
            markers,
            tip: c.pose("tip"),
            button: c.count("button").map(|b| b.to_string()),
            fuse,
        })
    }
}

pub(super) fn button(name: &str, c: &Contents) -> model::Button {
    model::Button { name: name.to_string(), input: c.count("input").and_then(|n| u32::try_from(n).ok()) }
}
