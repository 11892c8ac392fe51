//! Recording a run to an MCAP file that Foxglove (and Rerun) open as is: a [`Recorder`] is a
//! [`RunObserver`]; [`read`] summarizes a recording back (`labflow inspect`).
//!
//! Topics (protobuf messages use Foxglove's well-known schemas):
//! - `/steps`: every step attempt's start and end, a JSON channel of our own (schema
//!   `labflow.StepEvent`, encoding `jsonschema`): no well-known schema carries a step's id,
//!   kind, source line, attempt and outcome. Fields: `event` (`start` or `end`), `time` (seconds
//!   of the run's clock), `step`, `attempt`, `kind`, `line`, at the start `devices` (the devices
//!   the step uses as its own, as the timeline names them: a Gantt chart per device), and at the
//!   end `outcome` (`done`, `failed` with `failure` and `reason`, or `body-failed`) and `what`,
//!   the step in words with what it resolved (`place plate at reader (120.0, 40.0, 85.0) mm in
//!   world with r1`), and `subject`, the device or place its readings are counted by.
//! - `/results`: what each attempt of a step that acts on the cell or measures it found, as it
//!   ends, JSON (schema `labflow.Reading`): `time`, `step`, `occurrence`, `attempt`, `kind`,
//!   `subject` (the station, zone, scanner, arm, base or `station.action` it is counted by),
//!   `line`, and `result` (a localization's frames, a scan's detections, a measurement) or the
//!   `failure` the run handled and its `reason`. What `labflow replay` feeds a run.
//! - `/placements`: every pick and place as it ends, JSON (schema `labflow.Placement`, encoding
//!   `jsonschema`): `kind` (`pick` or `place`), `step`, `arm`, `item`, `station`, `start`, `end`
//!   and `duration` (seconds), the commanded tool pose at the grip or release in `world` (`x`,
//!   `y`, `z` in mm, `yaw` in degrees), `failure` and `reason` when it failed, and in a dry-run
//!   `truth`, what the simulator saw: `judged` (`placement`, `stored`, `loose` or `pick`), `at`
//!   (the station, storage or object), `error_x`, `error_y`, `error_z` (mm, tool minus the seat's
//!   true pose, in `world`), `position_error` (mm, in the seat's plane), `angle_error` (deg),
//!   `outcome` and `within_tolerance`.
//! - `/log`: `foxglove.Log`, one per log line, with the protocol's file and the step's line.
//! - `/tf`: `foxglove.FrameTransforms`. At the start, the transforms the lab fixes: `world` (or
//!   the frame an arm is mounted in) to each arm's base (`r1.base`) from the lab's mounts, each
//!   camera's frame on what carries it (`world` → `top_cam`, `r1.tool` → `wrist`), each marker
//!   set's markers (`world` → `ws.2`). After each motion, each arm's tool flange in its base
//!   (`r1.base` → `r1.tool`), where the device says it is. When a station is localized, `world`
//!   to its rough marker (`sealer.marker.rough`), and at its end to its instrument frame
//!   (`sealer.inst`) and its marker (`sealer.marker`).
//! - `/scene`: `foxglove.SceneUpdate` of the cell at the start: each arm's base (`arm/r1`, in
//!   `r1.base`) and tool (`tool/r1`, in `r1.tool`, so it moves with `/tf`), each fixed or carried
//!   camera, each station at its nominal pose with its nest (a plate's footprint at the
//!   handover), each storage. The shapes mark places; the lab declares no device geometry.
//! - `/localized/<station>/rough` (the rough marker pose), `.../fine` (the touches' fit of the
//!   instrument frame), `.../inst` and `.../marker` (the frames the localization ends with):
//!   `foxglove.PoseInFrame` in `world`.
//! - `/localization`: a JSON channel of our own (schema `labflow.Localization`), because
//!   `PoseInFrame` carries no uncertainty: per stage (`rough`, `fine`) the pose (`position_m`,
//!   `orientation` x y z w), the rough pose's `source` (`vl`, `cv`, `vl+cv`), `camera` and
//!   `reprojection_px`, the fit's `rms_residual_mm` and `contacts`, and how far the fine marker
//!   is from the rough one (`correction_mm`, `correction_deg`: what the rough pose missed by).
//! - `/localization/uncertainty`: `foxglove.SceneUpdate`, the same figures to look at: a sphere
//!   at the rough marker as wide as its miss, one at the fine marker as wide as the fit's residual.
//! - `/contacts`: `foxglove.SceneUpdate`, every touch contact (the probe tip's centre when it
//!   stopped) as a sphere of the tip's diameter, coloured by face.
//!
//! Camera frames are not recorded: the `Vision` drivers give the executor detections, not images.
//!
//! Once live ([`Recorder::go_live`], `--live`), the fixed transforms and the scene are sent
//! again at each step's end, so a viewer that joins late sees the cell.
//!
//! Lengths are metres (Foxglove's unit), converted from the lab's millimetres. The plan (JSON),
//! the protocol source and the cell file are attachments; the metadata record `labflow` says the
//! protocol, its file, what ran it, `start_unix_ns`, the `seed` and the simulated devices'
//! configuration (`sim`, JSON).
//!
//! Every time stamp is the run's clock: `start_unix_ns` (the wall clock when the recording
//! began) plus the event's seconds from the run's start, virtual in a dry-run; never the wall
//! clock of the moment a message is written. Each step attempt's end flushes the current chunk
//! to the file, so a recording cut off by a crash reads up to the last step that ended ([`read`]
//! reads such a file). A recorder never changes what the run does: a write that fails is
//! remembered and told by [`Recorder::finish`], never by failing the run.

use crate::exec::observe::{Handling, RunEvent, RunObserver, StepOutcome};
use foxglove::schemas::{
    log::Level, Color, CubePrimitive, CylinderPrimitive, FrameTransform, FrameTransforms, Log, Pose, PoseInFrame, Quaternion, SceneEntity,
    SceneUpdate, SpherePrimitive, TextPrimitive, Timestamp, Vector3,
};
use foxglove::{Channel, Context, McapAttachment, McapWriterHandle, PartialMetadata, RawChannel, Schema};
use labflow_check::model::{Lab, Tool};
use labflow_check::plan::Plan;
use nalgebra::{Isometry3, Point3};
use serde::Serialize;
use std::collections::{BTreeMap, HashMap};
use std::fs::File;
use std::io::BufWriter;
use std::path::Path;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};

/// The `format` a recording's `labflow` metadata says; readers check it.
pub const FORMAT: &str = "labflow-recording-1";

/// The step events' JSON schema.
const STEP_SCHEMA: &str = r#"{"title":"labflow.StepEvent","type":"object","properties":{"event":{"type":"string","enum":["start","end"]},"time":{"type":"number"},"step":{"type":"integer"},"attempt":{"type":"integer"},"kind":{"type":"string"},"line":{"type":"integer"},"outcome":{"type":"string","enum":["done","failed","body-failed"]},"failure":{"type":"string"},"reason":{"type":"string"},"what":{"type":"string"},"subject":{"type":"string"}},"required":["event","time","step","attempt","kind","line"]}"#;

/// The readings' JSON schema (`crate::exec::feed::Reading`).
const READING_SCHEMA: &str = r#"{"title":"labflow.Reading","type":"object","properties":{"time":{"type":"number"},"step":{"type":"integer"},"occurrence":{"type":"integer"},"attempt":{"type":"integer"},"kind":{"type":"string"},"subject":{"type":"string"},"line":{"type":"integer"},"result":{"type":"object","properties":{"what":{"type":"string","enum":["localized","scanned","measured"]}},"required":["what"]},"failure":{"type":"string"},"reason":{"type":"string"}},"required":["time","step","occurrence","attempt","kind","subject","line"]}"#;

/// The placements' JSON schema.
const PLACEMENT_SCHEMA: &str = r#"{"title":"labflow.Placement","type":"object","properties":{"kind":{"type":"string","enum":["pick","place"]},"step":{"type":"integer"},"arm":{"type":"string"},"item":{"type":"string"},"station":{"type":"string"},"start":{"type":"number"},"end":{"type":"number"},"duration":{"type":"number"},"x":{"type":"number"},"y":{"type":"number"},"z":{"type":"number"},"yaw":{"type":"number"},"failure":{"type":"string"},"reason":{"type":"string"},"truth":{"type":"object","properties":{"judged":{"type":"string","enum":["placement","stored","loose","pick"]},"at":{"type":"string"},"error_x":{"type":"number"},"error_y":{"type":"number"},"error_z":{"type":"number"},"position_error":{"type":"number"},"angle_error":{"type":"number"},"outcome":{"type":"string"},"within_tolerance":{"type":"boolean"}},"required":["judged"]}},"required":["kind","step","arm","start","end","duration","x","y","z","yaw"]}"#;

/// What a recording keeps beside the events.
#[derive(Clone, Debug, Default)]
pub struct RecordSources {
    /// `dry-run` or `run`.
    pub command: String,
    /// The protocol file's text.
    pub protocol_text: Option<String>,
    /// The cell file's name and text (a real run).
    pub cell: Option<(String, String)>,
    /// The wall clock when the run began, nanoseconds from the Unix epoch: the epoch of every
    /// time stamp in the file.
    pub start_unix_ns: u64,
    /// The run's seed (its simulated devices and `random()` in script functions).
    pub seed: Option<u64>,
    /// The simulated devices' configuration (`labflow_drivers::sim::SimConfig`), JSON: what a
    /// replay builds its simulated cell from.
    pub sim: Option<String>,
}

#[derive(Debug, thiserror::Error)]
#[error("recording {path}: {reason}")]
pub struct RecordError {
    pub path: String,
    pub reason: String,
}

/// A localization's records' JSON schema.
const LOCALIZATION_SCHEMA: &str = r#"{"title":"labflow.Localization","type":"object","properties":{"stage":{"type":"string","enum":["rough","fine"]},"time":{"type":"number"},"step":{"type":"integer"},"station":{"type":"string"},"source":{"type":"string","enum":["vl","cv","vl+cv"]},"camera":{"type":"string"},"reprojection_px":{"type":"number"},"rms_residual_mm":{"type":"number"},"contacts":{"type":"integer"},"correction_mm":{"type":"number"},"correction_deg":{"type":"number"},"position_m":{"type":"array","items":{"type":"number"}},"orientation":{"type":"array","items":{"type":"number"}}},"required":["stage","time","step","station","position_m","orientation"]}"#;

struct Channels {
    steps: Arc<RawChannel>,
    results: Arc<RawChannel>,
    placements: Arc<RawChannel>,
    localization: Arc<RawChannel>,
    log: Channel<Log>,
    tf: Channel<FrameTransforms>,
    scene: Channel<SceneUpdate>,
    contacts: Channel<SceneUpdate>,
    uncertainty: Channel<SceneUpdate>,
    poses: HashMap<String, Channel<PoseInFrame>>,
}

/// Writes a run's events to an MCAP file; give it to the run as [`crate::exec::ExecOptions::observer`].
pub struct Recorder {
    path: String,
    source: String,
    context: Arc<Context>,
    start_ns: u64,
    handle: Mutex<Option<McapWriterHandle<BufWriter<File>>>>,
    channels: Mutex<Channels>,
    /// Each step's kind and line, from its start, for its end's record.
    steps: Mutex<HashMap<u32, (&'static str, usize)>>,
    /// Each station's last rough marker pose, for the fine fit's correction.
    rough: Mutex<HashMap<String, Isometry3<f64>>>,
    /// Contacts recorded so far (each one's scene entity is numbered).
    contacts: Mutex<usize>,
    /// Each probing arm's tip diameter, metres (the contacts' spheres).
    tips: HashMap<String, f64>,
    /// The transforms fixed for the run and the scene, sent again at each step's end while a
    /// live viewer may have joined late ([`Recorder::go_live`]).
    fixed: (Vec<FrameTransform>, SceneUpdate),
    live: AtomicBool,
    error: Mutex<Option<String>>,
}

impl Recorder {
    /// Creates the file (never overwriting one), writes the metadata, the attachments, the
    /// transforms fixed for the run and the scene of the cell, and flushes them.
    pub fn create(path: &Path, plan: &Plan, sources: &RecordSources) -> Result<Arc<Recorder>, RecordError> {
        Recorder::open(Some(path), plan, sources)
    }

    /// A recorder that writes no file: its messages go only to a live view ([`Recorder::go_live`]).
    pub fn unrecorded(plan: &Plan, sources: &RecordSources) -> Result<Arc<Recorder>, RecordError> {
        Recorder::open(None, plan, sources)
    }

    fn open(path: Option<&Path>, plan: &Plan, sources: &RecordSources) -> Result<Arc<Recorder>, RecordError> {
        let shown = path.map(|p| p.display().to_string()).unwrap_or_else(|| "(live only)".to_string());
        let fail = |reason: String| RecordError { path: shown.clone(), reason };
        let context = Context::new();
        let handle = match path {
            Some(path) => Some(context.mcap_writer().create_new_buffered_file(path).map_err(|e| fail(e.to_string()))?),
            None => None,
        };
        let steps = context
            .channel_builder("/steps")
            .message_encoding("json")
            .schema(Schema::new("labflow.StepEvent", "jsonschema", STEP_SCHEMA.as_bytes().to_vec()))
            .build_raw()
            .map_err(|e| fail(e.to_string()))?;
        let results = context
            .channel_builder("/results")
            .message_encoding("json")
            .schema(Schema::new("labflow.Reading", "jsonschema", READING_SCHEMA.as_bytes().to_vec()))
            .build_raw()
            .map_err(|e| fail(e.to_string()))?;
        let placements = context
            .channel_builder("/placements")
            .message_encoding("json")
            .schema(Schema::new("labflow.Placement", "jsonschema", PLACEMENT_SCHEMA.as_bytes().to_vec()))
            .build_raw()
            .map_err(|e| fail(e.to_string()))?;
        let localization = context
            .channel_builder("/localization")
            .message_encoding("json")
            .schema(Schema::new("labflow.Localization", "jsonschema", LOCALIZATION_SCHEMA.as_bytes().to_vec()))
            .build_raw()
            .map_err(|e| fail(e.to_string()))?;
        let channels = Channels {
            steps,
            results,
            placements,
            localization,
            log: context.channel_builder("/log").build(),
            tf: context.channel_builder("/tf").build(),
            scene: context.channel_builder("/scene").build(),
            contacts: context.channel_builder("/contacts").build(),
            uncertainty: context.channel_builder("/localization/uncertainty").build(),
            poses: HashMap::new(),
        };
        let start_ns = sources.start_unix_ns;
        let metadata = BTreeMap::from([
            ("format".to_string(), FORMAT.to_string()),
            ("protocol".to_string(), plan.protocol.clone()),
            ("source".to_string(), plan.source.clone()),
            ("command".to_string(), sources.command.clone()),
            ("start_unix_ns".to_string(), start_ns.to_string()),
            ("labflow".to_string(), env!("CARGO_PKG_VERSION").to_string()),
        ]);
        let mut metadata = metadata;
        if let Some(seed) = sources.seed {
            metadata.insert("seed".to_string(), seed.to_string());
        }
        if let Some(sim) = &sources.sim {
            metadata.insert("sim".to_string(), sim.clone());
        }
        if let Some(handle) = &handle {
            handle.write_metadata("labflow", metadata).map_err(|e| fail(e.to_string()))?;
        }
        let plan_json = serde_json::to_vec_pretty(plan).map_err(|e| fail(e.to_string()))?;
        let mut attachments = vec![("plan.json".to_string(), "application/json", plan_json)];
        if let Some(text) = &sources.protocol_text {
            attachments.push((plan.source.clone(), "text/plain", text.clone().into_bytes()));
        }
        if let Some((name, text)) = &sources.cell {
            attachments.push((name.clone(), "text/plain", text.clone().into_bytes()));
        }
        for (name, media_type, data) in attachments {
            let attachment =
                McapAttachment { log_time: start_ns, create_time: start_ns, name, media_type: media_type.to_string(), data: data.into() };
            if let Some(handle) = &handle {
                handle.attach(&attachment).map_err(|e| fail(e.to_string()))?;
            }
        }
        let fixed = fixed_transforms(&plan.lab, start_ns);
        if !fixed.is_empty() {
            channels.tf.log_with_time(&FrameTransforms { transforms: fixed.clone() }, start_ns);
        }
        let scene = scene(&plan.lab, start_ns);
        channels.scene.log_with_time(&scene, start_ns);
        if let Some(handle) = &handle {
            handle.flush().map_err(|e| fail(e.to_string()))?;
        }
        let tips = plan
            .lab
            .arms
            .iter()
            .filter_map(|arm| match &arm.tool {
                Some(Tool::Probe { tip, .. }) => Some((arm.name.clone(), tip.get() / 1000.0)),
                _ => None,
            })
            .collect();
        Ok(Arc::new(Recorder {
            path: shown,
            source: plan.source.clone(),
            context,
            start_ns,
            handle: Mutex::new(handle),
            channels: Mutex::new(channels),
            steps: Mutex::new(HashMap::new()),
            rough: Mutex::new(HashMap::new()),
            contacts: Mutex::new(0),
            tips,
            fixed: (fixed, scene),
            live: AtomicBool::new(false),
            error: Mutex::new(None),
        }))
    }

    /// The context every message is logged to: a live server started on it
    /// ([`crate::live::serve`]) sends each message the file gets.
    pub fn context(&self) -> &Arc<Context> {
        &self.context
    }

    /// From now on the transforms fixed for the run and the scene are sent again at each step's
    /// end, so a viewer that joins late sees the cell.
    pub fn go_live(&self) {
        self.live.store(true, Ordering::Relaxed);
    }

    fn resend_fixed(&self, channels: &Channels, ns: u64) {
        let (transforms, scene) = &self.fixed;
        if !transforms.is_empty() {
            let transforms = transforms.iter().cloned().map(|mut t| {
                t.timestamp = Some(timestamp(ns));
                t
            });
            channels.tf.log_with_time(&FrameTransforms { transforms: transforms.collect() }, ns);
        }
        let mut scene = scene.clone();
        for entity in &mut scene.entities {
            entity.timestamp = Some(timestamp(ns));
        }
        channels.scene.log_with_time(&scene, ns);
    }

    fn localization_record(&self, channels: &Channels, record: &LocalizationRecord) {
        match serde_json::to_vec(record) {
            Ok(bytes) => channels.localization.log_with_meta(&bytes, PartialMetadata { log_time: Some(self.nanos(record.time)) }),
            Err(e) => self.remember(e.to_string()),
        }
    }

    fn pose_in_world(&self, channels: &mut Channels, topic: String, ns: u64, pose: &Isometry3<f64>) {
        let channel = channels.poses.entry(topic.clone()).or_insert_with(|| self.context.channel_builder(topic).build());
        let message = PoseInFrame { timestamp: Some(timestamp(ns)), frame_id: "world".to_string(), pose: Some(pose_of(pose)) };
        channel.log_with_time(&message, ns);
    }

    /// Closes the file (its summary and footer); says whether any write failed.
    pub fn finish(&self) -> Result<(), RecordError> {
        let handle = self.handle.lock().ok().and_then(|mut h| h.take());
        if let Some(handle) = handle {
            if let Err(e) = handle.close() {
                self.remember(e.to_string());
            }
        }
        let error = self.error.lock().ok().and_then(|e| e.clone());
        match error {
            Some(reason) => Err(RecordError { path: self.path.clone(), reason }),
            None => Ok(()),
        }
    }

    /// The file's path.
    pub fn path(&self) -> &str {
        &self.path
    }

    fn remember(&self, reason: String) {
        if let Ok(mut error) = self.error.lock() {
            error.get_or_insert(reason);
        }
    }

    fn nanos(&self, time: f64) -> u64 {
        self.start_ns.saturating_add(run_nanos(time))
    }

    fn step_event(&self, channels: &Channels, event: &StepEvent) {
        match serde_json::to_vec(event) {
            Ok(bytes) => channels.steps.log_with_meta(&bytes, PartialMetadata { log_time: Some(self.nanos(event.time)) }),
            Err(e) => self.remember(e.to_string()),
        }
    }

    fn flush(&self) {
        let result = match self.handle.lock() {
            Ok(handle) => handle.as_ref().map(|h| h.flush()),
            Err(_) => None,
        };
        if let Some(Err(e)) = result {
            self.remember(e.to_string());
        }
    }
}

impl Drop for Recorder {
    fn drop(&mut self) {
        let _ = self.finish();
    }
}

impl RunObserver for Recorder {
    fn event(&self, event: &RunEvent) {
        let Ok(mut channels) = self.channels.lock() else { return };
        match event {
            RunEvent::StepStarted { time, step, attempt, kind, line, devices } => {
                if let Ok(mut steps) = self.steps.lock() {
                    steps.insert(*step, (kind, *line));
                }
                let event = StepEvent {
                    event: "start",
                    time: *time,
                    step: *step,
                    attempt: *attempt,
                    kind,
                    line: *line,
                    devices: devices.clone(),
                    ..StepEvent::default()
                };
                self.step_event(&channels, &event);
            }
            RunEvent::StepEnded { time, step, attempt, outcome, what, subject } => {
                let (kind, line) = self.steps.lock().ok().and_then(|s| s.get(step).copied()).unwrap_or(("", 0));
                let mut event = StepEvent {
                    event: "end",
                    time: *time,
                    step: *step,
                    attempt: *attempt,
                    kind,
                    line,
                    what: Some(what.clone()),
                    subject: Some(subject.clone()),
                    ..StepEvent::default()
                };
                event.outcome = Some(outcome.name());
                if let StepOutcome::Failed { failure, reason } = outcome {
                    event.failure = Some(failure.clone());
                    event.reason = Some(reason.clone());
                }
                self.step_event(&channels, &event);
                if self.live.load(Ordering::Relaxed) {
                    self.resend_fixed(&channels, self.nanos(*time));
                }
                drop(channels);
                self.flush();
            }
            RunEvent::Log { time, step, text } => {
                let ns = self.nanos(*time);
                let line = self.steps.lock().ok().and_then(|s| s.get(step).map(|(_, line)| *line)).unwrap_or(0);
                let log = Log {
                    timestamp: Some(timestamp(ns)),
                    level: Level::Info as i32,
                    message: text.clone(),
                    name: format!("step {step}"),
                    file: self.source.clone(),
                    line: u32::try_from(line).unwrap_or(u32::MAX),
                };
                channels.log.log_with_time(&log, ns);
            }
            RunEvent::Localized { time, station, world_from_inst, world_from_marker, .. } => {
                let ns = self.nanos(*time);
                let (inst, marker) = (format!("{station}.inst"), format!("{station}.marker"));
                let transforms = vec![transform(ns, "world", &inst, world_from_inst), transform(ns, "world", &marker, world_from_marker)];
                channels.tf.log_with_time(&FrameTransforms { transforms }, ns);
                for (what, pose) in [("inst", world_from_inst), ("marker", world_from_marker)] {
                    self.pose_in_world(&mut channels, format!("/localized/{station}/{what}"), ns, pose);
                }
            }
            RunEvent::ToolMoved { time, arm, base_from_tool, .. } => {
                let ns = self.nanos(*time);
                let transforms = vec![transform(ns, &format!("{arm}.base"), &format!("{arm}.tool"), base_from_tool)];
                channels.tf.log_with_time(&FrameTransforms { transforms }, ns);
            }
            RunEvent::RoughPose { time, step, station, source, world_from_marker, camera, reprojection_px } => {
                let ns = self.nanos(*time);
                if let Ok(mut rough) = self.rough.lock() {
                    rough.insert(station.clone(), *world_from_marker);
                }
                let transforms = vec![transform(ns, "world", &format!("{station}.marker.rough"), world_from_marker)];
                channels.tf.log_with_time(&FrameTransforms { transforms }, ns);
                self.pose_in_world(&mut channels, format!("/localized/{station}/rough"), ns, world_from_marker);
                let (position_m, orientation) = pose_arrays(world_from_marker);
                let record = LocalizationRecord {
                    stage: "rough",
                    time: *time,
                    step: *step,
                    station: station.clone(),
                    source: Some(*source),
                    camera: camera.clone(),
                    reprojection_px: *reprojection_px,
                    position_m,
                    orientation,
                    ..LocalizationRecord::default()
                };
                self.localization_record(&channels, &record);
            }
            RunEvent::Contact { time, station, arm, face, world_point, .. } => {
                let ns = self.nanos(*time);
                let number = match self.contacts.lock() {
                    Ok(mut n) => {
                        *n += 1;
                        *n
                    }
                    Err(_) => 0,
                };
                let size = self.tips.get(arm).copied().unwrap_or(0.002).max(0.001);
                let update =
                    SceneUpdate { deletions: Vec::new(), entities: vec![contact_entity(ns, number, station, *face, world_point, size)] };
                channels.contacts.log_with_time(&update, ns);
            }
            RunEvent::FineFit { time, step, station, world_from_inst, world_from_marker, rms_residual_mm, contacts } => {
                let ns = self.nanos(*time);
                self.pose_in_world(&mut channels, format!("/localized/{station}/fine"), ns, world_from_inst);
                let rough = self.rough.lock().ok().and_then(|r| r.get(station).copied());
                let correction = rough.map(|rough| {
                    let delta = rough.inverse() * world_from_marker;
                    (delta.translation.vector.norm(), delta.rotation.angle().to_degrees())
                });
                let (position_m, orientation) = pose_arrays(world_from_inst);
                let record = LocalizationRecord {
                    stage: "fine",
                    time: *time,
                    step: *step,
                    station: station.clone(),
                    rms_residual_mm: Some(*rms_residual_mm),
                    contacts: Some(*contacts),
                    correction_mm: correction.map(|c| c.0),
                    correction_deg: correction.map(|c| c.1),
                    position_m,
                    orientation,
                    ..LocalizationRecord::default()
                };
                self.localization_record(&channels, &record);
                let update = SceneUpdate {
                    deletions: Vec::new(),
                    entities: uncertainty_entities(ns, station, rough.as_ref(), world_from_marker, *rms_residual_mm),
                };
                channels.uncertainty.log_with_time(&update, ns);
            }
            RunEvent::Reading(reading) => match serde_json::to_vec(reading) {
                Ok(bytes) => channels.results.log_with_meta(&bytes, PartialMetadata { log_time: Some(self.nanos(reading.time)) }),
                Err(e) => self.remember(e.to_string()),
            },
            RunEvent::Handled(handling) => match serde_json::to_vec(&PlacementEvent::of(handling)) {
                Ok(bytes) => channels.placements.log_with_meta(&bytes, PartialMetadata { log_time: Some(self.nanos(handling.end)) }),
                Err(e) => self.remember(e.to_string()),
            },
        }
    }
}

/// One record of `/placements` (a number that is none, a loose plate's error, is left out).
#[derive(Debug, Default, Serialize, serde::Deserialize)]
struct PlacementEvent {
    kind: String,
    step: u32,
    arm: String,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    item: Option<String>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    station: Option<String>,
    start: f64,
    end: f64,
    duration: f64,
    x: f64,
    y: f64,
    z: f64,
    yaw: f64,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    failure: Option<String>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    reason: Option<String>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    truth: Option<RecordedTruth>,
}

impl PlacementEvent {
    fn of(h: &Handling) -> PlacementEvent {
        let number = |v: f64| v.is_finite().then_some(v);
        let [x, y, z, yaw] = h.target;
        PlacementEvent {
            kind: h.kind.to_string(),
            step: h.step,
            arm: h.arm.clone(),
            item: h.item.clone(),
            station: h.station.clone(),
            start: h.start,
            end: h.end,
            duration: h.end - h.start,
            x,
            y,
            z,
            yaw,
            failure: h.failure.as_ref().map(|(f, _)| f.clone()),
            reason: h.failure.as_ref().map(|(_, r)| r.clone()),
            truth: h.truth.as_ref().map(|t| RecordedTruth {
                judged: t.judged.to_string(),
                at: t.at.clone(),
                error_x: number(t.error[0]),
                error_y: number(t.error[1]),
                error_z: number(t.error[2]),
                position_error: number(t.position_error),
                angle_error: number(t.angle_error),
                outcome: t.outcome.clone(),
                within_tolerance: t.within_tolerance,
            }),
        }
    }
}

/// One record of `/localization`.
#[derive(Debug, Default, Serialize)]
struct LocalizationRecord {
    stage: &'static str,
    time: f64,
    step: u32,
    station: String,
    #[serde(skip_serializing_if = "Option::is_none")]
    source: Option<&'static str>,
    #[serde(skip_serializing_if = "Option::is_none")]
    camera: Option<String>,
    #[serde(skip_serializing_if = "Option::is_none")]
    reprojection_px: Option<f64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    rms_residual_mm: Option<f64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    contacts: Option<usize>,
    /// How far the fine marker pose is from the rough one: what the rough estimate missed by.
    #[serde(skip_serializing_if = "Option::is_none")]
    correction_mm: Option<f64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    correction_deg: Option<f64>,
    /// The pose (the rough marker's, or the fine instrument frame's) in `world`: metres, and
    /// x, y, z, w.
    position_m: [f64; 3],
    orientation: [f64; 4],
}

fn pose_arrays(iso: &Isometry3<f64>) -> ([f64; 3], [f64; 4]) {
    let t = iso.translation.vector / 1000.0;
    let q = iso.rotation.coords;
    ([t.x, t.y, t.z], [q.x, q.y, q.z, q.w])
}

/// The transforms the lab fixes for the whole run: each arm's mount (`world` or the frame it is
/// mounted in → `r1.base`), each camera's mount on what carries it (`world` → `top_cam`,
/// `r1.tool` → `wrist_cam`), and each marker set's markers in their frames (`world` →
/// `table.3`).
fn fixed_transforms(lab: &Lab, ns: u64) -> Vec<FrameTransform> {
    let mounts = lab.arms.iter().filter_map(|arm| {
        let mount = arm.mount.as_ref()?;
        Some(transform(ns, &mount.frame.to_string(), &format!("{}.base", arm.name), &mount.isometry()))
    });
    let cameras = lab.cameras.iter().filter_map(|camera| {
        let on = camera.on.as_ref()?;
        let mount = camera.mount.as_ref().map(|m| m.isometry()).unwrap_or_else(Isometry3::identity);
        Some(transform(ns, &on.to_string(), &camera.name, &mount))
    });
    let markers = lab.markers.iter().flat_map(|set| {
        set.markers.iter().map(move |(id, pose)| transform(ns, &pose.frame.to_string(), &format!("{}.{id}", set.name), &pose.isometry()))
    });
    mounts.chain(cameras).chain(markers).collect()
}

fn color(r: f64, g: f64, b: f64, a: f64) -> Option<Color> {
    Some(Color { r, g, b, a })
}

fn vector(x: f64, y: f64, z: f64) -> Option<Vector3> {
    Some(Vector3 { x, y, z })
}

fn label(text: &str, z: f64) -> TextPrimitive {
    TextPrimitive {
        pose: Some(pose_of(&Isometry3::translation(0.0, 0.0, z * 1000.0))),
        billboard: true,
        font_size: 14.0,
        scale_invariant: true,
        color: color(1.0, 1.0, 1.0, 1.0),
        text: text.to_string(),
    }
}

/// The scene of the cell at the start (`/scene`), each entity in the frame it is declared in:
/// each arm as a column at its base (`r1.base`) and a block at its tool flange (`r1.tool`, so
/// it moves with the tool's transform), each camera as a small block in its own frame, each
/// station as a block at its nominal pose with its nest (a plate's footprint at the handover),
/// each storage as a plate's footprint at its pose. Shapes mark places, not the devices'
/// geometry, which the lab does not declare.
fn scene(lab: &Lab, ns: u64) -> SceneUpdate {
    // A plate's footprint: the first labware that declares one, else an SLAS plate's.
    let (length, width) =
        lab.labware.iter().find_map(|l| l.footprint.map(|(a, b)| (a.get() / 1000.0, b.get() / 1000.0))).unwrap_or((0.12776, 0.08548));
    let entity = |frame: String, id: String, locked: bool| SceneEntity {
        timestamp: Some(timestamp(ns)),
        frame_id: frame,
        id,
        frame_locked: locked,
        ..SceneEntity::default()
    };
    let mut entities = Vec::new();
    for arm in &lab.arms {
        let mut base = entity(format!("{}.base", arm.name), format!("arm/{}", arm.name), true);
        base.cylinders.push(CylinderPrimitive {
            pose: Some(pose_of(&Isometry3::translation(0.0, 0.0, -50.0))),
            size: vector(0.12, 0.12, 0.1),
            bottom_scale: 1.0,
            top_scale: 1.0,
            color: color(0.9, 0.5, 0.1, 0.9),
        });
        base.texts.push(label(&arm.name, 0.05));
        entities.push(base);
        let mut tool = entity(format!("{}.tool", arm.name), format!("tool/{}", arm.name), true);
        tool.cubes.push(CubePrimitive {
            pose: Some(pose_of(&Isometry3::translation(0.0, 0.0, -20.0))),
            size: vector(0.04, 0.04, 0.04),
            color: color(0.9, 0.7, 0.2, 0.9),
        });
        entities.push(tool);
    }
    for camera in lab.cameras.iter().filter(|c| c.on.is_some()) {
        let mut e = entity(camera.name.clone(), format!("camera/{}", camera.name), true);
        e.cubes.push(CubePrimitive {
            pose: Some(pose_of(&Isometry3::identity())),
            size: vector(0.03, 0.03, 0.05),
            color: color(0.2, 0.6, 1.0, 0.9),
        });
        e.texts.push(label(&camera.name, 0.04));
        entities.push(e);
    }
    for station in &lab.stations {
        let Some(at) = &station.at else { continue };
        let world_from_inst = at.isometry();
        let mut e = entity(at.frame.to_string(), format!("station/{}", station.name), false);
        e.cubes.push(CubePrimitive {
            pose: Some(pose_of(&(world_from_inst * Isometry3::translation(0.0, 0.0, -25.0)))),
            size: vector(0.3, 0.3, 0.05),
            color: color(0.5, 0.5, 0.55, 0.6),
        });
        if let Some(handover) = &station.handover {
            e.cubes.push(CubePrimitive {
                pose: Some(pose_of(&(world_from_inst * handover.isometry()))),
                size: vector(length, width, 0.005),
                color: color(0.1, 0.8, 0.3, 0.8),
            });
        }
        let mut text = label(&station.name, 0.08);
        text.pose = Some(pose_of(&(world_from_inst * Isometry3::translation(0.0, 0.0, 80.0))));
        e.texts.push(text);
        entities.push(e);
    }
    for storage in &lab.storage {
        let mut e = entity(storage.at.frame.to_string(), format!("storage/{}", storage.name), false);
        let at = storage.at.isometry();
        e.cubes.push(CubePrimitive { pose: Some(pose_of(&at)), size: vector(length, width, 0.01), color: color(0.3, 0.4, 0.9, 0.8) });
        let mut text = label(&storage.name, 0.05);
        text.pose = Some(pose_of(&(at * Isometry3::translation(0.0, 0.0, 50.0))));
        e.texts.push(text);
        entities.push(e);
    }
    SceneUpdate { deletions: Vec::new(), entities }
}

/// A touch contact as a sphere the probe tip's size, in `world`.
fn contact_entity(ns: u64, number: usize, station: &str, face: usize, point: &Point3<f64>, size: f64) -> SceneEntity {
    let colors = [color(1.0, 0.2, 0.2, 1.0), color(0.2, 1.0, 0.2, 1.0), color(0.3, 0.5, 1.0, 1.0)];
    SceneEntity {
        timestamp: Some(timestamp(ns)),
        frame_id: "world".to_string(),
        id: format!("contact/{station}/{number}"),
        spheres: vec![SpherePrimitive {
            pose: Some(pose_of(&Isometry3::translation(point.x, point.y, point.z))),
            size: vector(size, size, size),
            color: colors.get(face).cloned().flatten(),
        }],
        ..SceneEntity::default()
    }
}

/// What a localization's uncertainty looks like: a translucent sphere at the rough marker whose
/// radius is what the rough pose missed by (the distance to the fine one), and one at the fine
/// marker whose radius is the fit's RMS residual (at least 0.5 mm, so it shows).
fn uncertainty_entities(ns: u64, station: &str, rough: Option<&Isometry3<f64>>, fine: &Isometry3<f64>, rms_mm: f64) -> Vec<SceneEntity> {
    let sphere = |at: &Isometry3<f64>, radius_mm: f64, color: Option<Color>| SpherePrimitive {
        pose: Some(pose_of(&Isometry3::from_parts(at.translation, nalgebra::UnitQuaternion::identity()))),
        size: vector(radius_mm / 500.0, radius_mm / 500.0, radius_mm / 500.0),
        color,
    };
    let mut spheres = vec![sphere(fine, rms_mm.max(0.5), color(0.2, 1.0, 0.4, 0.5))];
    let mut texts = vec![label(&format!("{station}: fit RMS {rms_mm:.3} mm"), 0.03)];
    if let Some(rough) = rough {
        let missed = (rough.translation.vector - fine.translation.vector).norm();
        spheres.push(sphere(rough, missed.max(0.5), color(1.0, 0.6, 0.1, 0.25)));
        texts.push(label(&format!("rough missed by {missed:.1} mm"), 0.05));
    }
    for text in &mut texts {
        let z = text.pose.as_ref().and_then(|p| p.position.as_ref()).map(|p| p.z).unwrap_or(0.0);
        text.pose = Some(pose_of(&Isometry3::translation(fine.translation.x, fine.translation.y, fine.translation.z + z * 1000.0)));
    }
    vec![SceneEntity {
        timestamp: Some(timestamp(ns)),
        frame_id: "world".to_string(),
        id: format!("uncertainty/{station}"),
        spheres,
        texts,
        ..SceneEntity::default()
    }]
}

/// One record of `/steps`.
#[derive(Debug, Default, Serialize)]
struct StepEvent {
    event: &'static str,
    time: f64,
    step: u32,
    attempt: u64,
    kind: &'static str,
    line: usize,
    #[serde(skip_serializing_if = "Vec::is_empty")]
    devices: Vec<String>,
    #[serde(skip_serializing_if = "Option::is_none")]
    outcome: Option<&'static str>,
    #[serde(skip_serializing_if = "Option::is_none")]
    failure: Option<String>,
    #[serde(skip_serializing_if = "Option::is_none")]
    reason: Option<String>,
    #[serde(skip_serializing_if = "Option::is_none")]
    what: Option<String>,
    #[serde(skip_serializing_if = "Option::is_none")]
    subject: Option<String>,
}

/// A run's seconds as whole nanoseconds (0 for a time before the start or not a number).
pub fn run_nanos(time: f64) -> u64 {
    if time.is_finite() && time > 0.0 {
        (time * 1e9).round() as u64
    } else {
        0
    }
}

fn timestamp(ns: u64) -> Timestamp {
    let sec = u32::try_from(ns / 1_000_000_000).unwrap_or(u32::MAX);
    Timestamp::new(sec, (ns % 1_000_000_000) as u32)
}

/// A lab isometry (millimetres) as a Foxglove pose (metres).
fn pose_of(iso: &Isometry3<f64>) -> Pose {
    let t = iso.translation.vector / 1000.0;
    let q = iso.rotation.coords;
    Pose { position: Some(Vector3 { x: t.x, y: t.y, z: t.z }), orientation: Some(Quaternion { x: q.x, y: q.y, z: q.z, w: q.w }) }
}

fn transform(ns: u64, parent: &str, child: &str, iso: &Isometry3<f64>) -> FrameTransform {
    let pose = pose_of(iso);
    FrameTransform {
        timestamp: Some(timestamp(ns)),
        parent_frame_id: parent.to_string(),
        child_frame_id: child.to_string(),
        translation: pose.position,
        rotation: pose.orientation,
    }
}

/// A recording read back: what `labflow inspect` prints.
#[derive(Clone, Debug, Default, Serialize)]
pub struct Recording {
    /// The `labflow` metadata record (`protocol`, `source`, `command`, `start_unix_ns`, ...).
    pub metadata: BTreeMap<String, String>,
    /// Each attachment's name, media type and size in bytes.
    pub attachments: Vec<(String, String, usize)>,
    /// Each channel's topic, schema name and message count, in the order they appeared.
    pub channels: Vec<RecordedChannel>,
    /// Every step attempt, in the order they began.
    pub steps: Vec<RecordedStep>,
    pub logs: Vec<RecordedLog>,
    /// Every transform of `/tf`, in order.
    pub transforms: Vec<RecordedTransform>,
    /// The stations localized, with the time and the transform to their instrument frame.
    pub localizations: Vec<RecordedTransform>,
    /// Every pick and place, in the order they ended.
    pub placements: Vec<RecordedPlacement>,
    /// Each localization's rough and fine records (`/localization`), in order.
    pub localization_records: Vec<RecordedLocalization>,
    /// Every touch contact (`/contacts`): its entity id and its point in `world`, metres.
    pub contacts: Vec<(String, [f64; 3])>,
    /// The scene's entities (`/scene`) as first sent: id, frame, and the position of its first
    /// shape in that frame, metres.
    pub scene: Vec<(String, String, [f64; 3])>,
    /// Seconds from the start to the last message.
    pub duration: f64,
    /// Whether the file ended as a closed recording does (its footer read); a recording cut off
    /// by a crash reads up to its last complete chunk.
    pub complete: bool,
    /// Why the reading stopped before the end, if it did.
    pub cut: Option<String>,
    /// Every message's topic and log time (nanoseconds from the Unix epoch), in file order.
    #[serde(skip)]
    pub messages: Vec<(String, u64)>,
    /// What each step that acts or measures found (`/results`), in the order they ended.
    #[serde(skip)]
    pub readings: Vec<crate::exec::feed::Reading>,
    /// The plan that ran, as its attachment has it (JSON).
    #[serde(skip)]
    pub plan_json: Option<String>,
}

#[derive(Clone, Debug, Default, Serialize)]
pub struct RecordedChannel {
    pub topic: String,
    pub schema: String,
    pub schema_encoding: String,
    pub message_encoding: String,
    pub messages: usize,
}

#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct RecordedStep {
    pub step: u32,
    pub attempt: u64,
    pub kind: String,
    pub line: usize,
    /// The devices it used as its own (none recorded by a recording older than the field).
    pub devices: Vec<String>,
    /// Seconds of the run's clock.
    pub start: f64,
    /// When it ended, unless the recording stops first.
    pub end: Option<f64>,
    /// Which step attempt to end this was in the file (0 the first to end): the order the
    /// executor told the ends in.
    pub end_order: Option<usize>,
    /// `done`, `failed` or `body-failed`.
    pub outcome: Option<String>,
    pub failure: Option<String>,
    pub reason: Option<String>,
    /// The step in words with what it resolved, and the device or place it is counted by
    /// (none in a recording older than the fields).
    pub what: Option<String>,
    pub subject: Option<String>,
}

/// A pick or a place as `/placements` recorded it.
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct RecordedPlacement {
    /// `pick` or `place`.
    pub kind: String,
    pub step: u32,
    pub arm: String,
    pub item: Option<String>,
    pub station: Option<String>,
    /// Seconds of the run's clock.
    pub start: f64,
    pub end: f64,
    pub duration: f64,
    /// The commanded tool pose at the grip or release in `world`: x, y, z (mm) and yaw (deg).
    pub target: [f64; 4],
    pub failure: Option<String>,
    pub reason: Option<String>,
    /// What the simulator saw (a dry-run).
    pub truth: Option<RecordedTruth>,
}

/// The simulator's truth of a pick or place (see the `/placements` topic).
#[derive(Clone, Debug, Default, PartialEq, Serialize, serde::Deserialize)]
pub struct RecordedTruth {
    pub judged: String,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub at: Option<String>,
    /// Tool minus the seat's true pose, in `world`, mm.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub error_x: Option<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub error_y: Option<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub error_z: Option<f64>,
    /// In the seat's plane, mm.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub position_error: Option<f64>,
    /// Degrees.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub angle_error: Option<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub outcome: Option<String>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub within_tolerance: Option<bool>,
}

#[derive(Clone, Debug, Default, Serialize)]
pub struct RecordedLog {
    pub time: f64,
    pub name: String,
    pub line: u32,
    pub text: String,
}

#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct RecordedTransform {
    pub time: f64,
    pub parent: String,
    pub child: String,
    /// Metres.
    pub translation: [f64; 3],
    /// x, y, z, w.
    pub rotation: [f64; 4],
}

impl RecordedTransform {
    /// The transform as a lab isometry (millimetres).
    pub fn isometry(&self) -> Isometry3<f64> {
        let [x, y, z] = self.translation;
        let [qx, qy, qz, qw] = self.rotation;
        let rotation = nalgebra::UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(qw, qx, qy, qz));
        Isometry3::from_parts(nalgebra::Translation3::new(x * 1000.0, y * 1000.0, z * 1000.0), rotation)
    }
}

/// A record of `/localization` read back.
#[derive(Clone, Debug, Default, PartialEq, Serialize, serde::Deserialize)]
pub struct RecordedLocalization {
    /// `rough` or `fine`.
    pub stage: String,
    pub time: f64,
    pub step: u32,
    pub station: String,
    pub source: Option<String>,
    pub camera: Option<String>,
    pub reprojection_px: Option<f64>,
    pub rms_residual_mm: Option<f64>,
    pub contacts: Option<usize>,
    pub correction_mm: Option<f64>,
    pub correction_deg: Option<f64>,
    pub position_m: [f64; 3],
    pub orientation: [f64; 4],
}

#[derive(serde::Deserialize)]
struct StepEventIn {
    event: String,
    time: f64,
    step: u32,
    attempt: u64,
    kind: String,
    line: usize,
    #[serde(default)]
    devices: Vec<String>,
    outcome: Option<String>,
    failure: Option<String>,
    reason: Option<String>,
    #[serde(default)]
    what: Option<String>,
    #[serde(default)]
    subject: Option<String>,
}

/// Reads a recording, closed or cut off: everything up to the first record that does not read.
pub fn read(bytes: &[u8]) -> Result<Recording, String> {
    use foxglove::Decode;
    use mcap::records::Record;
    let reader = mcap::read::ChunkFlattener::new_with_options(bytes, mcap::read::Options::IgnoreEndMagic.into())
        .map_err(|e| format!("not an MCAP file: {e}"))?;
    let mut recording = Recording::default();
    let mut schemas: HashMap<u16, (String, String)> = HashMap::new();
    let mut topics: HashMap<u16, usize> = HashMap::new();
    let mut start_ns = 0u64;
    let mut last_ns = 0u64;
    let mut ends = 0usize;
    for record in reader {
        let record = match record {
            Ok(record) => record,
            Err(e) => {
                recording.cut = Some(e.to_string());
                break;
            }
        };
        match record {
            Record::Metadata(m) if m.name == "labflow" => {
                start_ns = m.metadata.get("start_unix_ns").and_then(|s| s.parse().ok()).unwrap_or(0);
                recording.metadata = m.metadata;
            }
            Record::Attachment { header, data, .. } => {
                if header.name == "plan.json" {
                    recording.plan_json = Some(String::from_utf8_lossy(&data).into_owned());
                }
                recording.attachments.push((header.name, header.media_type, data.len()));
            }
            Record::Schema { header, .. } => {
                schemas.insert(header.id, (header.name, header.encoding));
            }
            Record::Channel(c) => {
                let (schema, schema_encoding) = schemas.get(&c.schema_id).cloned().unwrap_or_default();
                topics.insert(c.id, recording.channels.len());
                recording.channels.push(RecordedChannel {
                    topic: c.topic,
                    schema,
                    schema_encoding,
                    message_encoding: c.message_encoding,
                    messages: 0,
                });
            }
            Record::Message { header, data } => {
                let Some(&index) = topics.get(&header.channel_id) else { continue };
                let channel = &mut recording.channels[index];
                channel.messages += 1;
                recording.messages.push((channel.topic.clone(), header.log_time));
                last_ns = last_ns.max(header.log_time);
                let seconds = |ns: u64| ns.saturating_sub(start_ns) as f64 / 1e9;
                let time = seconds(header.log_time);
                match channel.schema.as_str() {
                    "labflow.StepEvent" => {
                        let Ok(event) = serde_json::from_slice::<StepEventIn>(&data) else { continue };
                        if event.event == "start" {
                            recording.steps.push(RecordedStep {
                                step: event.step,
                                attempt: event.attempt,
                                kind: event.kind,
                                line: event.line,
                                devices: event.devices,
                                start: event.time,
                                ..RecordedStep::default()
                            });
                        } else if let Some(open) =
                            recording.steps.iter_mut().rev().find(|s| s.step == event.step && s.attempt == event.attempt && s.end.is_none())
                        {
                            open.end = Some(event.time);
                            open.end_order = Some(ends);
                            ends += 1;
                            open.outcome = event.outcome;
                            open.failure = event.failure;
                            open.reason = event.reason;
                            open.what = event.what;
                            open.subject = event.subject;
                        }
                    }
                    "labflow.Reading" => {
                        if let Ok(reading) = serde_json::from_slice::<crate::exec::feed::Reading>(&data) {
                            recording.readings.push(reading);
                        }
                    }
                    "labflow.Placement" => {
                        let Ok(p) = serde_json::from_slice::<PlacementEvent>(&data) else { continue };
                        recording.placements.push(RecordedPlacement {
                            kind: p.kind,
                            step: p.step,
                            arm: p.arm,
                            item: p.item,
                            station: p.station,
                            start: p.start,
                            end: p.end,
                            duration: p.duration,
                            target: [p.x, p.y, p.z, p.yaw],
                            failure: p.failure,
                            reason: p.reason,
                            truth: p.truth,
                        });
                    }
                    "labflow.Localization" => {
                        if let Ok(record) = serde_json::from_slice::<RecordedLocalization>(&data) {
                            recording.localization_records.push(record);
                        }
                    }
                    "foxglove.SceneUpdate" => {
                        let Ok(update) = SceneUpdate::decode(&data[..]) else { continue };
                        for entity in update.entities {
                            let first = entity
                                .spheres
                                .first()
                                .and_then(|s| s.pose)
                                .or_else(|| entity.cubes.first().and_then(|c| c.pose))
                                .or_else(|| entity.cylinders.first().and_then(|c| c.pose))
                                .and_then(|p| p.position)
                                .map(|p| [p.x, p.y, p.z])
                                .unwrap_or_default();
                            if channel.topic == "/contacts" {
                                recording.contacts.push((entity.id, first));
                            } else if channel.topic == "/scene" && !recording.scene.iter().any(|(id, _, _)| *id == entity.id) {
                                recording.scene.push((entity.id, entity.frame_id, first));
                            }
                        }
                    }
                    "foxglove.Log" => {
                        if let Ok(log) = Log::decode(&data[..]) {
                            recording.logs.push(RecordedLog { time, name: log.name, line: log.line, text: log.message });
                        }
                    }
                    "foxglove.FrameTransforms" => {
                        if let Ok(tf) = FrameTransforms::decode(&data[..]) {
                            for t in tf.transforms {
                                let (p, q) = (t.translation.unwrap_or_default(), t.rotation.unwrap_or_default());
                                let recorded = RecordedTransform {
                                    time: t
                                        .timestamp
                                        .map(|ts| seconds(u64::from(ts.sec()) * 1_000_000_000 + u64::from(ts.nsec())))
                                        .unwrap_or(time),
                                    parent: t.parent_frame_id,
                                    child: t.child_frame_id,
                                    translation: [p.x, p.y, p.z],
                                    rotation: [q.x, q.y, q.z, q.w],
                                };
                                if recorded.child.ends_with(".inst") {
                                    recording.localizations.push(recorded.clone());
                                }
                                recording.transforms.push(recorded);
                            }
                        }
                    }
                    _ => {}
                }
            }
            Record::Footer(_) => recording.complete = true,
            _ => {}
        }
    }
    recording.duration = last_ns.saturating_sub(start_ns) as f64 / 1e9;
    Ok(recording)
}

/// A pick and the place that followed it with the same arm: one row of a report's
/// `placements.csv`. A place with no pick before it (the arm held the item from the start) or a
/// pick with no place after it (the run stopped, or the item was let go by a `release`) is a
/// transfer with one side.
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct Transfer {
    pub arm: String,
    pub item: Option<String>,
    pub pick: Option<RecordedPlacement>,
    pub place: Option<RecordedPlacement>,
}

impl Transfer {
    /// From the start of the pick (or the place) to the end of the place (or the pick), s.
    pub fn duration(&self) -> f64 {
        let start = self.pick.as_ref().or(self.place.as_ref()).map(|p| p.start).unwrap_or(0.0);
        let end = self.place.as_ref().or(self.pick.as_ref()).map(|p| p.end).unwrap_or(0.0);
        end - start
    }
}

impl Recording {
    /// The picks and places paired into transfers, in the order each transfer began: each arm's
    /// place goes with the last pick that arm made before it and that no place took yet. A
    /// failed pick holds nothing and is a transfer of its own.
    pub fn transfers(&self) -> Vec<Transfer> {
        let mut out: Vec<Transfer> = Vec::new();
        // Per arm, the transfer whose pick awaits its place.
        let mut open: HashMap<String, usize> = HashMap::new();
        for p in &self.placements {
            match p.kind.as_str() {
                "pick" => {
                    let index = out.len();
                    out.push(Transfer { arm: p.arm.clone(), item: p.item.clone(), pick: Some(p.clone()), place: None });
                    if p.failure.is_none() {
                        open.insert(p.arm.clone(), index);
                    } else {
                        open.remove(&p.arm);
                    }
                }
                _ => match open.remove(&p.arm).and_then(|i| out.get_mut(i)) {
                    Some(transfer) => {
                        if transfer.item.is_none() {
                            transfer.item = p.item.clone();
                        }
                        transfer.place = Some(p.clone());
                    }
                    None => out.push(Transfer { arm: p.arm.clone(), item: p.item.clone(), pick: None, place: Some(p.clone()) }),
                },
            }
        }
        out
    }

    /// Every device the steps used, in the order each first appears.
    pub fn devices(&self) -> Vec<String> {
        let mut out: Vec<String> = Vec::new();
        for device in self.steps.iter().flat_map(|s| s.devices.iter()) {
            if !out.contains(device) {
                out.push(device.clone());
            }
        }
        out
    }
}
