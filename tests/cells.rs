//! `labflow simulate` and `labflow devices` from a cell file: the simulators start where the
//! file says, and `devices` reads each one's state through the real drivers, moving nothing.

use std::io::{BufRead, BufReader};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

const LABFLOW: &str = env!("CARGO_BIN_EXE_labflow");
const PROTOCOL: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/protocols/scanner_pick.lab");

/// Ports free on 127.0.0.1 now.
fn free_ports(n: usize) -> Vec<u16> {
    let listeners: Vec<std::net::TcpListener> = (0..n).map(|_| std::net::TcpListener::bind("127.0.0.1:0").expect("binds")).collect();
    listeners.iter().map(|l| l.local_addr().expect("an address").port()).collect()
}

/// Kills the simulators however the test ends.
struct Running(Child);

impl Drop for Running {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

/// The scanner cell's UR5e and 2F-85 simulated on free ports, `speed` times faster, and a cell
/// file that points at them; what the simulators printed.
struct Simulated {
    _running: Running,
    dir: std::path::PathBuf,
    cell: std::path::PathBuf,
    ports: Vec<u16>,
    said: Vec<String>,
}

impl Drop for Simulated {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.dir);
    }
}

fn simulated(name: &str, speed: &str) -> Simulated {
    let ports = free_ports(4);
    let dir = std::env::temp_dir().join(format!("labflow-{name}-{}", std::process::id()));
    std::fs::create_dir_all(&dir).expect("a folder");
    let cell = dir.join("cell.toml");
    std::fs::write(
        &cell,
        format!(
            "[devices.ur]\ndriver = \"ur\"\naddress = \"127.0.0.1\"\nports = {{ dashboard = {}, rtde = {}, primary = {} }}\n\
             gripper = {{ driver = \"robotiq\", address = \"127.0.0.1\", port = {} }}\n\n[devices.scam]\ndriver = \"simulated\"\n",
            ports[0], ports[1], ports[2], ports[3]
        ),
    )
    .expect("writes");
    let (running, said) = simulate(PROTOCOL, &cell, speed);
    Simulated { _running: running, dir, cell, ports, said }
}

/// `labflow simulate` on a cell file, `speed` times faster, until it says its simulators run:
/// the process, and what it said.
fn simulate(protocol: &str, cell: &std::path::Path, speed: &str) -> (Running, Vec<String>) {
    let mut child = Command::new(LABFLOW)
        .args(["simulate", protocol, "--cell"])
        .arg(cell)
        .args(["--speed", speed])
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("starts");
    let stdout = child.stdout.take().expect("its output");
    let running = Running(child);
    let (sender, lines) = std::sync::mpsc::channel();
    std::thread::spawn(move || {
        for line in BufReader::new(stdout).lines().map_while(Result::ok) {
            let _ = sender.send(line);
        }
    });
    let mut said = Vec::new();
    let deadline = Instant::now() + Duration::from_secs(20);
    while !said.iter().any(|l: &String| l.starts_with("simulating")) {
        let left = deadline.saturating_duration_since(Instant::now());
        said.push(lines.recv_timeout(left).unwrap_or_else(|_| panic!("the simulators say they run: {said:#?}")));
    }
    (running, said)
}

fn devices(cell: &std::path::Path) -> String {
    let devices = Command::new(LABFLOW).args(["devices", PROTOCOL, "--cell"]).arg(cell).output().expect("runs");
    let text = String::from_utf8_lossy(&devices.stdout).to_string();
    assert!(devices.status.success(), "{text}\n{}", String::from_utf8_lossy(&devices.stderr));
    text
}

#[test]
fn the_simulators_start_where_the_cell_file_says_and_devices_reads_them() {
    let sim = simulated("cells", "50");
    let (ports, said, cell) = (&sim.ports, &sim.said, &sim.cell);
    assert!(said.iter().any(|l| l.contains(&format!("dashboard {}, RTDE {}, primary {}", ports[0], ports[1], ports[2]))), "{said:#?}");
    assert!(said.iter().any(|l| l.contains(&format!("Robotiq 2F-85 on 127.0.0.1:{}", ports[3]))), "{said:#?}");

    let text = devices(cell);
    assert!(text.contains("ur (ur, 127.0.0.1): robot powered off, safety normal, program stopped, remote control true"), "{text}");
    // The simulated UR5e starts at the lab's `home`, 300 mm out and 400 mm up, pointing down,
    // with joint angles that put the flange there.
    assert!(text.contains("flange (300.00, 0.00, 400.00) mm, roll 180.00 pitch 0.00 yaw 0.00 deg"), "{text}");
    let joints = text.split("joints [").nth(1).and_then(|t| t.split(']').next()).expect("joints");
    let q: Vec<f64> = joints.split(", ").map(|j| j.parse::<f64>().expect("a number").to_radians()).collect();
    let q: [f64; 6] = q.try_into().expect("six joints");
    let flange = labflow_drivers::ur::kinematics::UR5E.forward(&q).translation.vector * 1000.0;
    // Printed to 0.1°: the flange within a couple of millimetres of home.
    assert!((flange - nalgebra::Vector3::new(300.0, 0.0, 400.0)).norm() < 3.0, "{flange}");
    assert!(text.contains("gripper (robotiq, 127.0.0.1:"), "{text}");
    assert!(text.contains("scam: simulated"), "{text}");
}

#[test]
fn a_cell_file_that_does_not_fit_the_lab_stops_before_anything_starts() {
    let dir = std::env::temp_dir().join(format!("labflow-cells-bad-{}", std::process::id()));
    std::fs::create_dir_all(&dir).expect("a folder");
    let cell = dir.join("cell.toml");
    std::fs::write(&cell, "[devices.ur]\ndriver = \"ur\"\naddress = \"127.0.0.1\"\n\n[devices.scamm]\ndriver = \"simulated\"\n")
        .expect("writes");
    for command in ["devices", "simulate"] {
        let out = Command::new(LABFLOW).args([command, PROTOCOL, "--cell"]).arg(&cell).output().expect("runs");
        let err = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(1), "{command}: {err}");
        assert!(err.contains("cell.toml:5:10: error: the lab has no device `scamm`; did you mean `scam`?"), "{err}");
        assert!(err.contains("error: the cell file says nothing of `scam`"), "{err}");
        assert!(String::from_utf8_lossy(&out.stdout).is_empty(), "nothing started");
    }
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn the_example_cell_files_fit_their_protocols() {
    for name in ["cmc", "qr_sort", "scanner_pick"] {
        let protocol = format!("{}/protocols/{name}.lab", env!("CARGO_MANIFEST_DIR"));
        let text = std::fs::read_to_string(format!("{}/protocols/cells/{name}.toml", env!("CARGO_MANIFEST_DIR"))).expect("the example");
        let checked = labflow_check::check_file(std::path::Path::new(&protocol), &labflow_check::loader::DiskFileSystem).expect("reads");
        // Relative to the cell file's folder; a GoFa's certificate is made by `labflow simulate`.
        let dir = std::path::PathBuf::from(concat!(env!("CARGO_MANIFEST_DIR"), "/protocols/cells"));
        let options = labflow_drivers::cellfile::ReadOptions { dir, need_certificates: false };
        let read = labflow_drivers::cellfile::read_with(&text, &checked.lab, &options);
        assert!(read.is_ok(), "{name}: {:?}", read.err());
    }
}

fn json(bytes: &[u8]) -> serde_json::Value {
    serde_json::from_slice(bytes).unwrap_or_else(|e| panic!("JSON ({e}): {}", String::from_utf8_lossy(bytes)))
}

/// Each step of a timeline: its id, kind and source line.
fn steps(report: &serde_json::Value) -> Vec<(u64, String, u64)> {
    let timeline = report["run"]["timeline"].as_array().expect("a timeline");
    timeline
        .iter()
        .map(|e| (e["step"].as_u64().unwrap_or(0), e["kind"].as_str().unwrap_or("").to_string(), e["line"].as_u64().unwrap_or(0)))
        .collect()
}

#[test]
fn run_on_the_simulated_controllers_takes_the_dry_runs_steps_to_the_same_outcome() {
    let sim = simulated("run", "20");
    let cell = &sim.cell;
    // Without `--yes` and with nobody at a terminal, nothing starts and nothing moves.
    let refused = Command::new(LABFLOW).args(["run", PROTOCOL, "--cell"]).arg(cell).stdin(Stdio::null()).output().expect("runs");
    let err = String::from_utf8_lossy(&refused.stderr);
    assert_eq!(refused.status.code(), Some(2), "{err}");
    assert!(err.contains("before the run: power on and release the brakes"), "{err}");
    assert!(err.contains("these will move: ur, ur's gripper"), "{err}");
    assert!(err.contains("run with --yes"), "{err}");
    assert!(devices(cell).contains("robot powered off"), "still powered off after a run that did not start");

    let run = Command::new(LABFLOW)
        .args(["run", PROTOCOL, "--cell"])
        .arg(cell)
        .args(["--yes", "--format", "json", "--param", "targets=1"])
        .output()
        .expect("runs");
    assert!(run.status.success(), "{}\n{}", String::from_utf8_lossy(&run.stdout), String::from_utf8_lossy(&run.stderr));
    let run = json(&run.stdout);
    assert_eq!(run["format"], "labflow-run/2");
    let dry = Command::new(LABFLOW).args(["dry-run", PROTOCOL, "--format", "json", "--param", "targets=1"]).output().expect("runs");
    let dry = json(&dry.stdout);
    // The same steps in the same order, to the same outcome: the object picked and held.
    assert_eq!(steps(&run), steps(&dry));
    assert_eq!(run["success"], true);
    assert_eq!(run["run"]["failure"], serde_json::Value::Null);
    assert_eq!(dry["success"], true);
    for report in [&run, &dry] {
        let picks = report["world"]["picks"].as_array().expect("picks");
        assert_eq!(picks.len(), 1, "{picks:?}");
        assert_eq!(picks[0]["held"], true);
    }
    // The controller ran and ended where the protocol left the arm: above the destination
    // (100 mm up), by the 50 mm a place retreats after letting go.
    let after = devices(cell);
    assert!(after.contains("robot running"), "{after}");
    assert!(after.contains("flange (0.00, -450.00, 150.00) mm"), "{after}");
}

#[test]
fn ctrl_c_stops_a_run_and_says_at_which_step_and_line() {
    let sim = simulated("interrupt", "20");
    let mut child = Command::new(LABFLOW)
        .args(["run", PROTOCOL, "--cell"])
        .arg(&sim.cell)
        .args(["--yes", "--param", "targets=3"])
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("starts");
    let stderr = child.stderr.take().expect("its errors");
    let mut running = Running(child);
    let (sender, lines) = std::sync::mpsc::channel();
    std::thread::spawn(move || {
        for line in BufReader::new(stderr).lines().map_while(Result::ok) {
            let _ = sender.send(line);
        }
    });
    // The first wait for the person's button press: interrupt it there.
    let deadline = Instant::now() + Duration::from_secs(30);
    let mut said = Vec::new();
    while !said.iter().any(|l: &String| l.starts_with("step 3 (wait for")) {
        let left = deadline.saturating_duration_since(Instant::now());
        said.push(lines.recv_timeout(left).unwrap_or_else(|_| panic!("the run reaches its first wait: {said:#?}")));
    }
    let pid = running.0.id().to_string();
    assert!(Command::new("kill").args(["-INT", &pid]).status().expect("kill runs").success());
    let deadline = Instant::now() + Duration::from_secs(20);
    let status = loop {
        if let Some(status) = running.0.try_wait().expect("waits") {
            break status;
        }
        assert!(Instant::now() < deadline, "the run stopped within 20 s of Ctrl-C");
        std::thread::sleep(Duration::from_millis(20));
    };
    let mut out = String::new();
    std::io::Read::read_to_string(&mut running.0.stdout.take().expect("its output"), &mut out).expect("reads");
    assert_eq!(status.code(), Some(1), "{out}");
    let line =
        std::fs::read_to_string(PROTOCOL).expect("reads").lines().position(|l| l.contains("wait for pls.button")).expect("present") + 1;
    assert!(out.contains(&format!("FAILED at step 3 (`wait for`, {PROTOCOL}:{line}): interrupted (Ctrl-C)")), "{out}");
    // The controller was told to stop: no program is running.
    assert!(devices(&sim.cell).contains("program stopped"));
}

#[test]
fn qr_sort_runs_on_a_simulated_mg400_as_its_dry_run_does() {
    let ports = free_ports(3);
    let dir = std::env::temp_dir().join(format!("labflow-qr-run-{}", std::process::id()));
    std::fs::create_dir_all(&dir).expect("a folder");
    let cell = dir.join("cell.toml");
    std::fs::write(
        &cell,
        format!(
            "[devices.mg]\ndriver = \"mg400\"\naddress = \"127.0.0.1\"\nports = {{ dashboard = {}, motion = {}, feedback = {} }}\n\
             gripper = {{ driver = \"output\" }}\n\n[devices.eye]\ndriver = \"simulated\"\n",
            ports[0], ports[1], ports[2]
        ),
    )
    .expect("writes");
    let protocol = concat!(env!("CARGO_MANIFEST_DIR"), "/protocols/qr_sort.lab");
    let mut child = Command::new(LABFLOW)
        .args(["simulate", protocol, "--cell"])
        .arg(&cell)
        .args(["--speed", "20"])
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("starts");
    let stdout = child.stdout.take().expect("its output");
    let _running = Running(child);
    let mut lines = BufReader::new(stdout).lines();
    let first = lines.next().and_then(Result::ok).unwrap_or_default();
    assert!(
        first.contains(&format!("an MG400 controller on 127.0.0.1: dashboard {}, motion {}, feedback {}", ports[0], ports[1], ports[2])),
        "{first}"
    );
    let run =
        Command::new(LABFLOW).args(["run", protocol, "--cell"]).arg(&cell).args(["--yes", "--format", "json"]).output().expect("runs");
    assert!(run.status.success(), "{}\n{}", String::from_utf8_lossy(&run.stdout), String::from_utf8_lossy(&run.stderr));
    let err = String::from_utf8_lossy(&run.stderr);
    assert!(err.contains("before the run: enable the arm"), "{err}");
    assert!(err.contains("these will move: mg, mg's vacuum"), "{err}");
    let run = json(&run.stdout);
    let dry = json(&Command::new(LABFLOW).args(["dry-run", protocol, "--format", "json"]).output().expect("runs").stdout);
    assert_eq!(steps(&run), steps(&dry));
    assert_eq!(run["success"], true);
    // Every part sorted into its bin, as in the dry-run: the world followed the real arm.
    for report in [&run, &dry] {
        let sorted = report["world"]["sorted"].as_array().expect("sorted");
        assert_eq!(sorted.len(), 22, "{sorted:?}");
        assert!(sorted.iter().all(|s| s["correct"] == true), "{sorted:?}");
    }
    let _ = std::fs::remove_dir_all(&dir);
}

/// The CMC cell on its protocol simulators: a MiR and two GoFa controllers, one of whose RAPID
/// servers runs the touch searches. The simulators' world and the run's simulated camera are
/// drawn from the same seed, so the marker the camera sees and the faces the probe meets agree.
#[test]
fn cmc_runs_on_a_simulated_mir_and_two_gofas_as_its_dry_run_does() {
    let ports = free_ports(3);
    let dir = std::env::temp_dir().join(format!("labflow-cmc-run-{}", std::process::id()));
    std::fs::create_dir_all(&dir).expect("a folder");
    std::fs::write(dir.join("simulators.password"), "labflow\n").expect("writes");
    let cell = dir.join("cell.toml");
    let simulated: String =
        ["wrist", "pipetting", "sealer", "reader"].iter().map(|d| format!("\n[devices.{d}]\ndriver = \"simulated\"\n")).collect();
    std::fs::write(
        &cell,
        format!(
            "[devices.simo]\ndriver = \"mir\"\naddress = \"127.0.0.1\"\nport = {}\npassword_file = \"simulators.password\"\n\n\
             [devices.r1]\ndriver = \"gofa\"\naddress = \"127.0.0.1\"\nport = {}\npassword_file = \"simulators.password\"\ncertificate = \"r1.pem\"\n\n\
             [devices.r2]\ndriver = \"gofa\"\naddress = \"127.0.0.1\"\nport = {}\npassword_file = \"simulators.password\"\ncertificate = \"r2.pem\"\n\
             gripper = {{ driver = \"simulated\" }}\n{simulated}",
            ports[0], ports[1], ports[2]
        ),
    )
    .expect("writes");
    let protocol = concat!(env!("CARGO_MANIFEST_DIR"), "/protocols/cmc.lab");
    let (running, said) = simulate(protocol, &cell, "50");
    assert!(
        said.iter().any(|l| l.starts_with(&format!("r1: a GoFa OmniCore's RWS on https://127.0.0.1:{}", ports[1]))
            && l.ends_with("its probe meets the instruments of seed 1 where `simo` is docked")),
        "{said:#?}"
    );
    // The simulator made each controller's certificate, its key beside it for the owner only.
    for name in ["r1", "r2"] {
        let pem = std::fs::read_to_string(dir.join(format!("{name}.pem"))).expect("a certificate");
        assert!(pem.starts_with("-----BEGIN CERTIFICATE-----"), "{pem}");
        let key = std::fs::metadata(dir.join(format!("{name}.pem.key"))).expect("its key");
        #[cfg(unix)]
        assert_eq!(std::os::unix::fs::PermissionsExt::mode(&key.permissions()) & 0o777, 0o600);
    }
    let state = Command::new(LABFLOW).args(["devices", protocol, "--cell"]).arg(&cell).output().expect("runs");
    let text = String::from_utf8_lossy(&state.stdout).to_string();
    assert!(state.status.success(), "{text}");
    assert!(text.contains(&format!("r1 (gofa, https://127.0.0.1:{}): opmode AUTO, motoroff, RAPID stopped", ports[1])), "{text}");

    let args = ["--param", "cycles=1"];
    let run = Command::new(LABFLOW)
        .args(["run", protocol, "--cell"])
        .arg(&cell)
        .args(["--yes", "--simulated-speed", "50", "--format", "json"])
        .args(args)
        .output()
        .expect("runs");
    let err = String::from_utf8_lossy(&run.stderr).to_string();
    assert!(run.status.success(), "{}\n{err}", String::from_utf8_lossy(&run.stdout));
    assert!(err.contains("before the run: switch the motors on"), "{err}");
    assert!(err.contains("before the run: reset RAPID to main and start it"), "{err}");
    assert!(err.contains("these will move: r1, r2, simo"), "{err}");
    let run = json(&run.stdout);
    let dry = json(&Command::new(LABFLOW).args(["dry-run", protocol, "--format", "json"]).args(args).output().expect("runs").stdout);
    assert_eq!(steps(&run), steps(&dry));
    assert_eq!(run["success"], true);
    assert_eq!(run["run"]["retries"], 0, "no localization failed and was tried again");
    // The plate seated at each instrument in turn: the handovers computed from the GoFa's own
    // touches are where the run's world has the instruments.
    for report in [&run, &dry] {
        let placements = report["world"]["placements"].as_array().expect("placements");
        let stations: Vec<&str> = placements.iter().map(|p| p["station"].as_str().unwrap_or("")).collect();
        assert_eq!(stations, ["pipetting", "sealer", "reader"], "{placements:#?}");
        assert!(placements.iter().all(|p| p["outcome"] == "seated"), "{placements:#?}");
    }
    let after = Command::new(LABFLOW).args(["devices", protocol, "--cell"]).arg(&cell).output().expect("runs");
    let after = String::from_utf8_lossy(&after.stdout).to_string();
    assert!(after.contains("opmode AUTO, motoron, RAPID running"), "{after}");
    drop(running);

    // A certificate without its key beside it is a controller's: the simulator will not serve it.
    std::fs::remove_file(dir.join("r1.pem.key")).expect("removes");
    let refused = Command::new(LABFLOW).args(["simulate", protocol, "--cell"]).arg(&cell).args(["--speed", "50"]).output().expect("ends");
    assert_eq!(refused.status.code(), Some(2));
    let err = String::from_utf8_lossy(&refused.stderr);
    assert!(err.contains("r1.pem holds a certificate without its key beside it"), "{err}");
    let _ = std::fs::remove_dir_all(&dir);
}

/// The scanner cell with its hand-held camera a folder of stored frames: frames of landmark 0
/// rendered from a known pose, so where the scanner's tip was is known in closed form, and the
/// run must measure it there and send the UR to it.
#[test]
fn a_folder_camera_feeds_the_real_detection_and_the_arm_goes_where_its_frames_say() {
    use labflow_vision::opencv::core::Vector;
    use labflow_vision::opencv::imgcodecs;
    use labflow_vision::{CameraModel, ItemKind, RenderOptions, Renderer, Scene, SceneItem};
    use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};

    let sim = simulated("folder-camera", "20");
    let dir = &sim.dir;
    let protocol = dir.join("scanner_pick.lab");
    std::fs::copy(PROTOCOL, &protocol).expect("copies");
    std::fs::create_dir_all(dir.join("calib")).expect("a folder");
    std::fs::create_dir_all(dir.join("frames")).expect("a folder");
    let model = CameraModel::pinhole(1920, 1080, 1400.0, 1400.0, 959.5, 539.5);
    // Landmark 0 seen 250 mm ahead, a little off the axis and tilted: the scanner held over the
    // table near it.
    let face = UnitQuaternion::from_axis_angle(&Vector3::x_axis(), std::f64::consts::PI);
    let tilt = UnitQuaternion::from_euler_angles(0.08, -0.05, 0.3);
    let camera_from_marker = Isometry3::from_parts(Translation3::new(30.0, 20.0, 250.0), face * tilt);
    let renderer = Renderer::new(&model).expect("a renderer");
    for i in 1..=3u64 {
        let scene = Scene {
            items: vec![SceneItem {
                camera_from_item: camera_from_marker,
                kind: ItemKind::Marker { dictionary: "4x4_50".into(), id: 0, size_mm: 70.0 },
            }],
        };
        let frame = renderer.render(&scene, &RenderOptions { noise_sigma: 1.0, seed: i, ..RenderOptions::default() }).expect("renders");
        let path = dir.join(format!("frames/frame{i}.png"));
        assert!(imgcodecs::imwrite(path.to_str().expect("UTF-8"), &frame, &Vector::new()).expect("imwrite"));
    }
    let ports = &sim.ports;
    let cell = dir.join("camera.toml");
    let ur = format!(
        "[devices.ur]\ndriver = \"ur\"\naddress = \"127.0.0.1\"\nports = {{ dashboard = {}, rtde = {}, primary = {} }}\n\
         gripper = {{ driver = \"robotiq\", address = \"127.0.0.1\", port = {} }}\n",
        ports[0], ports[1], ports[2], ports[3]
    );
    std::fs::write(&cell, format!("{ur}\n[devices.scam]\ndriver = \"folder\"\npath = \"frames\"\nat_end = \"loop\"\n")).expect("writes");

    // Without its calibration a real camera cannot say where anything is: nothing moves.
    let uncalibrated = Command::new(LABFLOW).args(["run"]).arg(&protocol).arg("--cell").arg(&cell).arg("--yes").output().expect("runs");
    let err = String::from_utf8_lossy(&uncalibrated.stderr);
    assert_eq!(uncalibrated.status.code(), Some(1), "{err}");
    assert!(err.contains("error: camera scam: its calibration") && err.contains("does not exist yet"), "{err}");
    assert!(err.contains("1 camera(s) could not be opened; nothing moved"), "{err}");

    model.save(dir.join("calib/scanner.toml")).expect("saves");
    let state = Command::new(LABFLOW).args(["devices"]).arg(&protocol).arg("--cell").arg(&cell).output().expect("runs");
    let text = String::from_utf8_lossy(&state.stdout);
    assert!(text.contains(&format!("scam (folder, {}): 3 stored images of 1920 × 1080, looped", dir.join("frames").display())), "{text}");

    let run = Command::new(LABFLOW)
        .args(["run"])
        .arg(&protocol)
        .arg("--cell")
        .arg(&cell)
        .args(["--yes", "--format", "json", "--param", "targets=1"])
        .output()
        .expect("runs");
    assert!(run.status.success(), "{}\n{}", String::from_utf8_lossy(&run.stdout), String::from_utf8_lossy(&run.stderr));
    let run = json(&run.stdout);
    // The tip, 120 mm ahead of the camera, in the frame of landmark 0 (x 650, y -300 on the
    // table, axes the world's).
    let world_from_marker = Isometry3::translation(650.0, -300.0, 0.0);
    let expected = world_from_marker * camera_from_marker.inverse() * nalgebra::Point3::new(0.0, 0.0, 120.0);
    let text = run["run"]["logs"][0]["text"].as_str().expect("the target logged").to_string();
    let number = |axis: &str| -> f64 {
        let after = text.split(&format!("{axis}: ")).nth(1).expect("the axis");
        after.split(' ').next().and_then(|n| n.parse().ok()).expect("a number")
    };
    let measured = nalgebra::Point3::new(number("x"), number("y"), number("z"));
    assert!((measured - expected).norm() < 1.0, "measured {measured}, expected {expected}: {text}");
    // The real gripper closed on the object there, and the run went on to the destination.
    assert_eq!(run["success"], true);
    let after = Command::new(LABFLOW).args(["devices"]).arg(&protocol).arg("--cell").arg(&cell).output().expect("runs");
    let after = String::from_utf8_lossy(&after.stdout);
    assert!(after.contains("flange (0.00, -450.00, 150.00) mm"), "{after}");
}

#[test]
fn a_runs_recording_shows_the_cell_and_the_arm_where_the_protocol_sent_it() {
    use labflow_runtime::record;
    let sim = simulated("run-record", "20");
    let path = sim.dir.join("run.mcap");
    let run = Command::new(LABFLOW)
        .args(["run", PROTOCOL, "--cell"])
        .arg(&sim.cell)
        .args(["--yes", "--format", "json", "--param", "targets=1", "--record"])
        .arg(&path)
        .output()
        .expect("runs");
    assert!(run.status.success(), "{}\n{}", String::from_utf8_lossy(&run.stdout), String::from_utf8_lossy(&run.stderr));
    let recording = record::read(&std::fs::read(&path).expect("recorded")).expect("an MCAP file");
    assert!(recording.complete);
    let topics: Vec<(&str, &str)> = recording.channels.iter().map(|c| (c.topic.as_str(), c.schema.as_str())).collect();
    for expected in
        [("/steps", "labflow.StepEvent"), ("/tf", "foxglove.FrameTransforms"), ("/scene", "foxglove.SceneUpdate"), ("/log", "foxglove.Log")]
    {
        assert!(topics.contains(&expected), "{expected:?} in {topics:?}");
    }
    let near = |a: [f64; 3], b: [f64; 3]| a.iter().zip(b).all(|(a, b)| (a - b).abs() < 1e-6);
    // The lab mounts the UR at the world's origin; its markers stand where the lab says.
    let tf = |child: &'static str| recording.transforms.iter().filter(move |t| t.child == child);
    let base = tf("ur.base").next().expect("the arm's mount");
    assert_eq!((base.parent.as_str(), base.time), ("world", 0.0));
    assert!(near(base.translation, [0.0, 0.0, 0.0]) && (base.rotation[3].abs() - 1.0).abs() < 1e-9, "{base:?}");
    let marker = tf("ws.2").next().expect("a landmark");
    assert!(near(marker.translation, [0.2, 0.55, 0.0]), "{marker:?}");
    // z turned by 90 degrees: (0, 0, sin 45°, cos 45°).
    let half = std::f64::consts::FRAC_1_SQRT_2;
    assert!(marker.rotation.iter().zip([0.0, 0.0, half, half]).all(|(a, b)| (a - b).abs() < 1e-9), "{marker:?}");
    // The tool as the controller reported it after each motion: first at `home`, last 50 mm
    // above the destination, where a place retreats to; turned half a turn about x.
    let tool: Vec<_> = tf("ur.tool").collect();
    assert!(tool.len() >= 6, "home, and above, at and above the pick and the place: {tool:?}");
    assert!(tool.iter().all(|t| t.parent == "ur.base"));
    assert!(tool.windows(2).all(|w| w[0].time <= w[1].time), "in the run's order");
    let (first, last) = (tool[0], tool[tool.len() - 1]);
    assert!(near(first.translation, [0.3, 0.0, 0.4]), "{first:?}");
    assert!(near(last.translation, [0.0, -0.45, 0.15]), "{last:?}");
    for t in [first, last] {
        assert!((t.rotation[0].abs() - 1.0).abs() < 1e-6, "roll 180 deg: {t:?}");
    }
    // The run's clock: every tool pose lies within the run's steps.
    let end = recording.steps.iter().filter_map(|s| s.end).fold(0.0, f64::max);
    assert!(first.time > 0.0 && last.time <= end + 1e-9, "{first:?} {last:?} within 0..{end}");
    // The scene: the arm at its base, and nothing the scanner cell does not have.
    let ids: Vec<&str> = recording.scene.iter().map(|(id, _, _)| id.as_str()).collect();
    assert!(recording.scene.iter().any(|(id, frame, _)| id == "arm/ur" && frame == "ur.base"), "{ids:?}");
    assert!(recording.scene.iter().any(|(id, frame, _)| id == "tool/ur" && frame == "ur.tool"), "{ids:?}");
    assert!(recording.contacts.is_empty() && recording.localization_records.is_empty(), "the scanner cell touches nothing");
    // Replayed on the simulated cell with the controllers' readings (the scanner's pose, the
    // picks), the run takes every decision it took on them.
    assert!(recording.readings.iter().any(|r| r.kind == "measure"), "{:?}", recording.readings);
    let replay = Command::new(LABFLOW).arg("replay").arg(&path).args(["--format", "json"]).output().expect("replays");
    let json: serde_json::Value = serde_json::from_slice(&replay.stdout).expect("json");
    assert_eq!(
        replay.status.code(),
        Some(0),
        "{}",
        String::from_utf8_lossy(&Command::new(LABFLOW).arg("replay").arg(&path).output().expect("replays").stdout)
    );
    assert_eq!(json["differences"].as_array().map(Vec::len), Some(0));
    assert_eq!(json["feed"]["used"].as_u64(), Some(recording.readings.len() as u64), "{json:#}");
}

/// The step runs a journal says are done, each with how many times.
fn journal_done(path: &std::path::Path) -> std::collections::BTreeMap<(u32, u64), usize> {
    let mut done = std::collections::BTreeMap::new();
    for record in labflow_runtime::journal::read(path).expect("a journal").records {
        if let labflow_runtime::journal::Record::Done { step, occurrence, .. } = record {
            *done.entry((step, occurrence)).or_insert(0) += 1;
        }
    }
    done
}

#[test]
fn a_run_killed_mid_way_resumes_on_the_controllers_without_repeating_a_step() {
    let sim = simulated("resume", "20");
    let args = |journal: &std::path::Path| {
        let mut args: Vec<std::ffi::OsString> = ["run", PROTOCOL, "--cell"].map(Into::into).to_vec();
        args.push(sim.cell.clone().into());
        args.extend(["--yes", "--no-record", "--format", "json", "--param", "targets=2", "--journal"].map(Into::into));
        args.push(journal.into());
        args
    };
    // An uninterrupted run: the step runs it does.
    let full_journal = sim.dir.join("full.journal");
    let started = Instant::now();
    let full = Command::new(LABFLOW).args(args(&full_journal)).output().expect("runs");
    let took = started.elapsed();
    assert!(full.status.success(), "{}", String::from_utf8_lossy(&full.stderr));
    let full_done = journal_done(&full_journal);
    assert!(full_done.values().all(|n| *n == 1) && full_done.len() > 10, "{full_done:?}");

    // Killed with SIGKILL at moments through the run, each resumed.
    for (point, fraction) in [(0, 0.35), (1, 0.7)] {
        let journal = sim.dir.join(format!("killed-{point}.journal"));
        let mut child =
            Running(Command::new(LABFLOW).args(args(&journal)).stdout(Stdio::null()).stderr(Stdio::null()).spawn().expect("starts"));
        std::thread::sleep(took.mul_f64(fraction));
        let killed = child.0.try_wait().expect("waits").is_none();
        let _ = child.0.kill();
        let _ = child.0.wait();
        let before = journal_done(&journal).len();
        let resumed = Command::new(LABFLOW).args(["resume"]).arg(&journal).output().expect("resumes");
        let err = String::from_utf8_lossy(&resumed.stderr).to_string();
        assert!(resumed.status.success(), "point {point}: {err}");
        if killed {
            assert!(err.contains(&format!("{before} step run(s) done before are not repeated")), "point {point}: {err}");
            let report = json(&resumed.stdout);
            assert_eq!(report["success"], true, "point {point}: {err}");
        }
        let done = journal_done(&journal);
        let repeated: Vec<_> = done.iter().filter(|(_, n)| **n > 1).collect();
        assert!(repeated.is_empty(), "point {point}: done twice: {repeated:?}\n{err}");
        let logs = if killed { json(&resumed.stdout)["run"]["logs"].to_string() } else { String::new() };
        assert_eq!(done.keys().collect::<Vec<_>>(), full_done.keys().collect::<Vec<_>>(), "point {point}: {err}\n{logs}");
        // Wherever it was killed, the arm ends where the protocol leaves it.
        assert!(devices(&sim.cell).contains("flange (0.00, -450.00, 150.00) mm"), "point {point}");
    }
}
