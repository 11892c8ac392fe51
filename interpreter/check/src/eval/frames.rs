//! Frames: a path to a frame (`in mg.tool`, `in s.inst`), and a value put in one.

use super::*;

impl Eval<'_> {
    /// Resolves `world`, `r1.base`, `pipetting.inst`, `wrist`, or inside a station `inst`.
    pub fn frame(&mut self, path: &Path) -> Option<Frame> {
        let frame = self.frame_untracked(path);
        self.names.record_frame(path, frame.as_ref());
        frame
    }

    fn frame_untracked(&mut self, path: &Path) -> Option<Frame> {
        let first = path.segments.first()?;
        let rest = &path.segments[1..];
        if first.name == "world" && rest.is_empty() {
            return Some(Frame::World);
        }
        if rest.is_empty() {
            if let Some(station) = self.names.station() {
                match first.name.as_str() {
                    "inst" => return Some(Frame::Inst(station)),
                    "marker" => return Some(Frame::Marker(station)),
                    _ => {}
                }
            }
        }
        let typed = self.names.lookup(&first.name, first.span);
        let Some(typed) = typed else {
            let mut candidates = self.names.candidates();
            candidates.push("world".to_string());
            let mut d = Diagnostic::error("E0304", format!("unknown frame `{}`", path.display()), path.span, "no such frame");
            if let Some(near) = did_you_mean(&first.name, candidates.iter().map(String::as_str)) {
                d = d.with_hint(format!("did you mean `{near}`?"));
            } else {
                d = d.with_hint("frames are `world`, `ARM.base`, `ARM.tool`, a camera's name, `STATION.inst` and `STATION.marker`");
            }
            self.diagnostics.push(d);
            return None;
        };
        let entity = match (&typed.ty, &typed.value) {
            (Ty::Unknown, _) => return None,
            (_, Some(Value::Entity(kind, name))) => (*kind, name.clone()),
            // A station variable whose value is not known here (a loop the checker did not unroll).
            (Ty::Entity(_), None) => return None,
            _ => {
                self.diagnostics.push(Diagnostic::error(
                    "E0304",
                    format!("`{}` is a {}, not a frame", first.name, typed.ty),
                    first.span,
                    "not a frame",
                ));
                return None;
            }
        };
        let member = rest.first().map(|s| s.name.as_str());
        let frame = match (entity.0, member, rest.len()) {
            (Kind::Arm, Some("base"), 1) => Some(Frame::ArmBase(entity.1.clone())),
            (Kind::Arm, Some("tool"), 1) => Some(Frame::ArmTool(entity.1.clone())),
            (Kind::Station, Some("inst"), 1) => Some(Frame::Inst(entity.1.clone())),
            (Kind::Station, Some("marker"), 1) => Some(Frame::Marker(entity.1.clone())),
            (Kind::Camera, None, 0) => Some(Frame::Camera(entity.1.clone())),
            _ => None,
        };
        if frame.is_none() {
            let options = match entity.0 {
                Kind::Arm => format!("`{0}.base` or `{0}.tool`", entity.1),
                Kind::Station => format!("`{0}.inst` or `{0}.marker`", entity.1),
                Kind::Camera => format!("`{}`", entity.1),
                _ => "`world`, `ARM.base`, `ARM.tool`, a camera, `STATION.inst` or `STATION.marker`".to_string(),
            };
            self.diagnostics.push(
                Diagnostic::error("E0304", format!("`{}` is not a frame", path.display()), path.span, "not a frame")
                    .with_hint(format!("write {options}")),
            );
        }
        frame
    }

    pub(super) fn in_frame(&mut self, value: Typed, frame: Option<Frame>, value_span: Span, frame_span: Span) -> Typed {
        let Some(frame) = frame else {
            return Typed::unknown();
        };
        match value.ty {
            Ty::Unknown => Typed::unknown(),
            Ty::Pose(None) => {
                let v = match value.value {
                    Some(Value::Pose(mut p)) => {
                        p.frame = Some(frame.clone());
                        Some(Value::Pose(p))
                    }
                    _ => None,
                };
                Typed { ty: Ty::Pose(Some(frame)), value: v }
            }
            Ty::Point(None) => {
                let v = match value.value {
                    Some(Value::Point(p, _)) => Some(Value::Point(p, Some(frame.clone()))),
                    _ => None,
                };
                Typed { ty: Ty::Point(Some(frame)), value: v }
            }
            Ty::Pose(Some(old)) | Ty::Point(Some(old)) => self.push(
                Diagnostic::error("E0201", format!("this already is in frame `{old}`"), frame_span, "a second frame")
                    .with_label(value_span, format!("in `{old}`")),
            ),
            other => self.push(
                Diagnostic::error(
                    "E0201",
                    format!("only poses and points have a frame; this is a {other}"),
                    value_span,
                    format!("a {other}"),
                )
                .with_label(frame_span, "frame given here"),
            ),
        }
    }
}
