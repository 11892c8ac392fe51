//! `labflow calibrate camera | homography | hand-eye`: the calibrations a cell needs, from the
//! data an operator collects, written to the files the lab declaration names. The `labflow`
//! command parses the command line and runs this in the vision worker
//! (`labflow-vision calibrate ...`, [`labflow_optics::wire::CalibrateCommand`]), which prints
//! the report and exits as the command does: 0 done, 1 a calibration the input does not
//! determine, 2 a bad argument or input file.

use crate::calibrate::{calibrate_files, CalibrationOptions, ChessboardSpec};
use crate::handeye::{calibrate_eye_in_hand, HandEyeMethod, HandEyeSample};
use crate::sorting::read_point_pairs_csv;
use crate::{Homography, VisionError};
use labflow_drivers::model::{Frame, Pose};
use labflow_drivers::pose::rotation_from_rpy;
use labflow_drivers::units::Degrees;
use labflow_optics::wire::CalibrateCommand;
use nalgebra::{Isometry3, Quaternion, Translation3, UnitQuaternion};
use serde::Deserialize;
use std::ffi::OsString;
use std::fmt::Write as _;
use std::io::Write as _;
use std::path::{Path, PathBuf};

/// Runs one calibration from the worker's arguments after `calibrate`, printing its report on
/// standard output or its error on standard error; returns the exit code.
pub fn run(args: &[OsString]) -> i32 {
    let command = match CalibrateCommand::from_args(args) {
        Ok(command) => command,
        Err(e) => {
            eprintln_quietly(&format!("error: {e}"));
            return 2;
        }
    };
    let result = match command {
        CalibrateCommand::Camera { images, board, square, free_k3, output } => match parse_board(&board) {
            Ok(board) => camera(&images, board, square, free_k3, &output),
            Err(e) => Err(Failure::Input(e)),
        },
        CalibrateCommand::Homography { pairs, output } => homography(&pairs, &output),
        CalibrateCommand::HandEye { samples, method, arm, output } => match parse_method(&method) {
            Ok(method) => hand_eye(&samples, method, &arm, output.as_deref()),
            Err(e) => Err(Failure::Input(e)),
        },
    };
    match result {
        Ok(report) => {
            let mut out = std::io::stdout().lock();
            match out.write_all(report.as_bytes()).and_then(|()| out.flush()) {
                // A closed pipe ends the output quietly, as every `labflow` command's does.
                Err(e) if e.kind() != std::io::ErrorKind::BrokenPipe => {
                    eprintln_quietly(&format!("error: cannot write to standard output: {e}"));
                    2
                }
                _ => 0,
            }
        }
        Err(Failure::Input(message)) => {
            eprintln_quietly(&format!("error: {message}"));
            2
        }
        Err(Failure::Calibration(message)) => {
            eprintln_quietly(&format!("error: {message}"));
            1
        }
    }
}

/// A line on standard error; nothing more can be done when that fails.
fn eprintln_quietly(line: &str) {
    let _ = writeln!(std::io::stderr().lock(), "{line}");
}

/// Why a calibration produced nothing.
#[derive(Debug)]
pub enum Failure {
    /// The input could not be read, or is not what the command takes (exit 2).
    Input(InputError),
    /// The input did not determine a result (exit 1).
    Calibration(VisionError),
}

/// What is wrong with a calibration's input: its arguments, or the files it reads and writes.
#[derive(Debug, thiserror::Error)]
pub enum InputError {
    #[error("--board takes COLSxROWS inner corners, e.g. 9x6, not `{0}`")]
    BoardSyntax(String),
    #[error("--board needs 3 to 200 inner corners each way, not `{0}`")]
    BoardSize(String),
    #[error("unknown hand-eye method `{0}`; use tsai, park, horaud, andreff or daniilidis")]
    UnknownMethod(String),
    #[error("cannot read {}: {source}", path.display())]
    Read { path: PathBuf, source: std::io::Error },
    #[error("cannot write {}: {source}", path.display())]
    Write { path: PathBuf, source: std::io::Error },
    /// A samples file that is not the JSON the command takes.
    #[error("{}: {source}", path.display())]
    Json { path: PathBuf, source: serde_json::Error },
    /// A pose of a sample (counted from 1) that cannot be a pose: `part` is `tool` or `marker`.
    #[error("sample {sample} {part}: {problem}")]
    Pose { sample: usize, part: &'static str, problem: PoseProblem },
    /// A file the vision crate could not read (an image, a point-pair file).
    #[error(transparent)]
    Vision(VisionError),
}

/// Why a pose in a samples file is refused.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum PoseProblem {
    /// A tool or a marker 100 m away is a typo (or metres where millimetres belong).
    #[error("a coordinate beyond 100,000 mm (x, y and z are millimetres)")]
    TooFar,
    #[error("give roll/pitch/yaw or qw/qx/qy/qz, not both")]
    TwoRotations,
    #[error("a quaternion needs all of qw, qx, qy, qz")]
    PartialQuaternion,
    #[error("the quaternion's norm is {norm:.6}, not 1")]
    NotUnit { norm: f64 },
}

impl From<VisionError> for Failure {
    fn from(error: VisionError) -> Failure {
        match error {
            VisionError::Io { .. } | VisionError::Parse { .. } | VisionError::BadImage(..) | VisionError::EmptyImage => {
                Failure::Input(InputError::Vision(error))
            }
            other => Failure::Calibration(other),
        }
    }
}

impl From<InputError> for Failure {
    fn from(error: InputError) -> Failure {
        Failure::Input(error)
    }
}

/// `9x6` (inner corners across and down).
pub fn parse_board(text: &str) -> Result<(u32, u32), InputError> {
    let (a, b) = text.split_once(['x', 'X', '×']).ok_or_else(|| InputError::BoardSyntax(text.to_string()))?;
    match (a.trim().parse::<u32>(), b.trim().parse::<u32>()) {
        (Ok(c), Ok(r)) if (3..=200).contains(&c) && (3..=200).contains(&r) => Ok((c, r)),
        (Ok(_), Ok(_)) => Err(InputError::BoardSize(text.to_string())),
        _ => Err(InputError::BoardSyntax(text.to_string())),
    }
}

/// Intrinsics from chessboard images; writes the calibration file. Returns the report.
pub fn camera(images: &[PathBuf], board: (u32, u32), square_mm: f64, free_k3: bool, output: &Path) -> Result<String, Failure> {
    let options = CalibrationOptions {
        board: ChessboardSpec { inner_cols: board.0, inner_rows: board.1, square_mm },
        fix_k3: !free_k3,
        ..CalibrationOptions::default()
    };
    let calibration = calibrate_files(images, &options)?;
    calibration.save(output)?;
    let m = &calibration.model;
    let mut out = String::new();
    let _ = writeln!(out, "board {} × {} inner corners, {square_mm} mm squares", board.0, board.1);
    let mut per_view = calibration.per_view_rms_px.iter();
    for (path, found) in images.iter().zip(&calibration.found) {
        match (found, found.then(|| per_view.next()).flatten()) {
            (true, Some(rms)) => {
                let _ = writeln!(out, "  {}: {rms:.3} px", path.display());
            }
            _ => {
                let _ = writeln!(out, "  {}: no board found (left out)", path.display());
            }
        }
    }
    let _ = writeln!(out, "image {} × {}", m.width, m.height);
    let _ = writeln!(out, "fx {:.3}  fy {:.3}  cx {:.3}  cy {:.3} px", m.fx, m.fy, m.cx, m.cy);
    let _ = writeln!(out, "k1 {:.6}  k2 {:.6}  p1 {:.6}  p2 {:.6}  k3 {:.6}", m.k1, m.k2, m.p1, m.p2, m.k3);
    let _ = writeln!(out, "RMS reprojection error {:.4} px over {} views", calibration.rms_px, calibration.views_used());
    let _ = writeln!(out, "wrote {}", output.display());
    Ok(out)
}

/// The pixel → table homography from point pairs; writes it with full precision.
pub fn homography(pairs_file: &Path, output: &Path) -> Result<String, Failure> {
    let pairs = read_point_pairs_csv(pairs_file)?;
    let h = Homography::from_pairs(&pairs)?;
    let residuals = h.residuals(&pairs)?;
    let summary = h.summary(&pairs)?;
    h.save(output, Some(&summary))?;
    let mut out = String::new();
    let how = if pairs.len() == 4 { "exact from 4 pairs" } else { "least squares" };
    let _ = writeln!(out, "{} point pairs, {how}", pairs.len());
    let _ = writeln!(out, "  {:>10} {:>10}   {:>10} {:>10}   residual", "u px", "v px", "x mm", "y mm");
    for (pair, r) in pairs.iter().zip(&residuals) {
        let _ =
            writeln!(out, "  {:>10.2} {:>10.2}   {:>10.3} {:>10.3}   {r:.4} mm", pair.pixel.x, pair.pixel.y, pair.robot.x, pair.robot.y);
    }
    let _ = writeln!(out, "RMS {:.4} mm, largest {:.4} mm", summary.rms_mm, summary.max_mm);
    let _ = writeln!(out, "wrote {}", output.display());
    Ok(out)
}

/// A pose in a samples file: mm, and either roll/pitch/yaw in degrees (R = Rz·Ry·Rx, the
/// convention of `labflow_cell::pose`, as in the language) or a unit quaternion. It is this file's
/// format only: it becomes an isometry as soon as it is read.
#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct PoseJson {
    x: f64,
    y: f64,
    z: f64,
    roll: Option<f64>,
    pitch: Option<f64>,
    yaw: Option<f64>,
    qw: Option<f64>,
    qx: Option<f64>,
    qy: Option<f64>,
    qz: Option<f64>,
}

impl PoseJson {
    fn isometry(&self) -> Result<Isometry3<f64>, PoseProblem> {
        if [self.x, self.y, self.z].iter().any(|v| v.abs() > 100_000.0) {
            return Err(PoseProblem::TooFar);
        }
        let translation = Translation3::new(self.x, self.y, self.z);
        let euler = [self.roll, self.pitch, self.yaw];
        let quaternion = [self.qw, self.qx, self.qy, self.qz];
        let rotation = match (euler.iter().any(Option::is_some), quaternion.iter().any(Option::is_some)) {
            (true, true) => return Err(PoseProblem::TwoRotations),
            (_, false) => {
                let [roll, pitch, yaw] = euler.map(|a| Degrees::new(a.unwrap_or(0.0)));
                rotation_from_rpy(roll, pitch, yaw)
            }
            (false, true) => {
                let [Some(w), Some(x), Some(y), Some(z)] = quaternion else {
                    return Err(PoseProblem::PartialQuaternion);
                };
                let q = Quaternion::new(w, x, y, z);
                if (q.norm() - 1.0).abs() > 1e-3 {
                    return Err(PoseProblem::NotUnit { norm: q.norm() });
                }
                UnitQuaternion::from_quaternion(q)
            }
        };
        Ok(Isometry3::from_parts(translation, rotation))
    }
}

/// One sample: where the tool flange was (in the arm's base frame) and where the camera saw the
/// marker (in its optical frame).
#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct SampleJson {
    tool: PoseJson,
    marker: PoseJson,
}

#[derive(Deserialize)]
#[serde(untagged)]
enum SamplesJson {
    List(Vec<SampleJson>),
    Object { samples: Vec<SampleJson> },
}

pub fn parse_method(text: &str) -> Result<HandEyeMethod, InputError> {
    Ok(match text.to_ascii_lowercase().as_str() {
        "tsai" => HandEyeMethod::Tsai,
        "park" => HandEyeMethod::Park,
        "horaud" => HandEyeMethod::Horaud,
        "andreff" => HandEyeMethod::Andreff,
        "daniilidis" => HandEyeMethod::Daniilidis,
        other => return Err(InputError::UnknownMethod(other.to_string())),
    })
}

/// The eye-in-hand transform from robot poses and marker observations (AX = XB).
pub fn hand_eye(samples_file: &Path, method: HandEyeMethod, arm: &str, output: Option<&Path>) -> Result<String, Failure> {
    let text = std::fs::read_to_string(samples_file).map_err(|source| InputError::Read { path: samples_file.to_path_buf(), source })?;
    let parsed: SamplesJson =
        serde_json::from_str(&text).map_err(|source| InputError::Json { path: samples_file.to_path_buf(), source })?;
    let list = match parsed {
        SamplesJson::List(list) | SamplesJson::Object { samples: list } => list,
    };
    let mut samples = Vec::with_capacity(list.len());
    for (i, s) in list.iter().enumerate() {
        let pose =
            |pose: &PoseJson, part: &'static str| pose.isometry().map_err(|problem| InputError::Pose { sample: i + 1, part, problem });
        let base_from_tool = pose(&s.tool, "tool")?;
        let camera_from_marker = pose(&s.marker, "marker")?;
        samples.push(HandEyeSample { base_from_tool, camera_from_marker });
    }
    let result = calibrate_eye_in_hand(&samples, method)?;
    let mount = Pose::from_isometry(&result.tool_from_camera, Frame::ArmTool(arm.to_string()));
    let mut out = String::new();
    let _ = writeln!(out, "{} samples, method {method:?}", samples.len());
    for (i, r) in result.residuals.iter().enumerate() {
        let _ = writeln!(out, "  sample {:>3}: {:.3} mm, {:.3} deg", i + 1, r.translation_mm, r.rotation_deg);
    }
    let _ = writeln!(out, "RMS {:.3} mm, largest rotation {:.3} deg", result.rms_translation_mm, result.max_rotation_deg);
    let line = format!(
        "mount: pose(x: {:.3}, y: {:.3}, z: {:.3}, roll: {:.4}, pitch: {:.4}, yaw: {:.4}) in {arm}.tool",
        mount.x, mount.y, mount.z, mount.roll, mount.pitch, mount.yaw
    );
    let _ = writeln!(out, "the camera on the tool, for its declaration:\n  {line}");
    if let Some(path) = output {
        let t = result.tool_from_camera.translation.vector;
        let q = result.tool_from_camera.rotation;
        let json = serde_json::json!({
            "tool_from_camera": {
                "x": t.x, "y": t.y, "z": t.z,
                "qw": q.w, "qx": q.i, "qy": q.j, "qz": q.k,
                "roll": mount.roll, "pitch": mount.pitch, "yaw": mount.yaw,
            },
            "method": format!("{method:?}").to_lowercase(),
            "rms_translation_mm": result.rms_translation_mm,
            "max_rotation_deg": result.max_rotation_deg,
            "residuals": result.residuals.iter().map(|r| serde_json::json!({ "translation_mm": r.translation_mm, "rotation_deg": r.rotation_deg })).collect::<Vec<_>>(),
        });
        let text = serde_json::to_string_pretty(&json).unwrap_or_default();
        std::fs::write(path, text + "\n").map_err(|source| InputError::Write { path: path.to_path_buf(), source })?;
        let _ = writeln!(out, "wrote {}", path.display());
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn pose_json(text: &str) -> PoseJson {
        serde_json::from_str(text).unwrap_or_else(|e| panic!("{text}: {e}"))
    }

    #[test]
    fn bad_arguments_are_typed_and_say_what_to_write() {
        assert_eq!(parse_board("9x6").ok(), Some((9, 6)));
        assert!(matches!(parse_board("nine"), Err(InputError::BoardSyntax(t)) if t == "nine"));
        let Err(error) = parse_board("2x2") else { panic!("a 2 × 2 board is too small") };
        assert_eq!(error.to_string(), "--board needs 3 to 200 inner corners each way, not `2x2`");
        let Err(error) = parse_method("zhang") else { panic!("there is no such method") };
        assert_eq!(error.to_string(), "unknown hand-eye method `zhang`; use tsai, park, horaud, andreff or daniilidis");
    }

    #[test]
    fn a_sample_pose_in_degrees_is_the_convention_of_the_language() {
        // Yaw 90°: the pose's x axis along the parent's y.
        let pose = pose_json(r#"{"x": 1, "y": 2, "z": 3, "yaw": 90}"#).isometry().unwrap_or_else(|e| panic!("{e}"));
        assert!((pose.rotation * nalgebra::Vector3::x() - nalgebra::Vector3::y()).norm() < 1e-15);
        assert_eq!(pose.translation.vector, nalgebra::Vector3::new(1.0, 2.0, 3.0));
        // The same rotation as a quaternion, (cos 45°, 0, 0, sin 45°).
        let h = std::f64::consts::FRAC_1_SQRT_2;
        let q = pose_json(&format!(r#"{{"x": 1, "y": 2, "z": 3, "qw": {h}, "qz": {h}, "qx": 0, "qy": 0}}"#)).isometry();
        assert!(q.is_ok_and(|q| q.rotation.angle_to(&pose.rotation) < 1e-15));
    }

    #[test]
    fn a_sample_pose_that_cannot_be_one_is_a_typed_problem() {
        let problem = |text: &str| pose_json(text).isometry().err();
        assert_eq!(problem(r#"{"x": 2e5, "y": 0, "z": 0}"#), Some(PoseProblem::TooFar));
        assert_eq!(problem(r#"{"x": 0, "y": 0, "z": 0, "roll": 1, "qw": 1}"#), Some(PoseProblem::TwoRotations));
        assert_eq!(problem(r#"{"x": 0, "y": 0, "z": 0, "qw": 1, "qx": 0}"#), Some(PoseProblem::PartialQuaternion));
        assert_eq!(problem(r#"{"x": 0, "y": 0, "z": 0, "qw": 2, "qx": 0, "qy": 0, "qz": 0}"#), Some(PoseProblem::NotUnit { norm: 2.0 }));
        let error = InputError::Pose { sample: 3, part: "marker", problem: PoseProblem::NotUnit { norm: 2.0 } };
        assert_eq!(error.to_string(), "sample 3 marker: the quaternion's norm is 2.000000, not 1");
    }
}
