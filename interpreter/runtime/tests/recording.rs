//! What a recording shows of the cell (`record.rs`): an exact dry-run's tools, cameras, touch
//! contacts, rough and fine poses and scene against the lab's declarations in closed form; and a
//! run served live (`live.rs`) to a WebSocket client speaking Foxglove's protocol.

use labflow_check::loader::DiskFileSystem;
use labflow_check::plan::Plan;
use labflow_drivers::sim::SimConfig;
use labflow_runtime::dryrun::{dry_run, DryRunOptions};
use labflow_runtime::exec::observe::{Observer, RunObserver};
use labflow_runtime::record::{self, RecordSources, Recorder, Recording};
use nalgebra::{Isometry3, Point3};
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::{Duration, Instant};

fn plan(file: &str, params: &[(&str, &str)]) -> Plan {
    let path = format!("{}/../../protocols/{file}", env!("CARGO_MANIFEST_DIR"));
    let checked = labflow_check::check_file(Path::new(&path), &DiskFileSystem).expect("readable");
    let params: Vec<(String, String)> = params.iter().map(|(k, v)| (k.to_string(), v.to_string())).collect();
    checked.plan(None, &params).expect("plans")
}

fn temp_path(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("labflow-recording-{}", std::process::id()));
    std::fs::create_dir_all(&dir).expect("temp dir");
    let path = dir.join(name);
    let _ = std::fs::remove_file(&path);
    path
}

fn sources() -> RecordSources {
    RecordSources { command: "test".to_string(), start_unix_ns: 1_000_000_000, ..RecordSources::default() }
}

/// An exact dry-run of `plan` recorded to `name`, read back.
fn recorded_exact(plan: &Plan, name: &str) -> Recording {
    let path = temp_path(name);
    let recorder = Recorder::create(&path, plan, &sources()).expect("created");
    let mut options = DryRunOptions { sim: SimConfig::exact(1), ..DryRunOptions::default() };
    options.exec.observer = Some(Observer(recorder.clone()));
    let result = dry_run(plan, &options);
    assert!(result.run.failure.is_none(), "{:?}", result.run.failure);
    recorder.finish().expect("closed");
    record::read(&std::fs::read(&path).expect("recorded")).expect("an MCAP file")
}

#[test]
fn an_exact_run_records_tools_cameras_contacts_and_each_localizations_rough_and_fine_pose() {
    let plan = plan("cmc.lab", &[("cycles", "1")]);
    let recording = recorded_exact(&plan, "cmc.mcap");
    let lab = &plan.lab;

    // Each camera fixed to what carries it, by its mount (the wrist camera on r1's tool).
    for camera in lab.cameras.iter().filter(|c| c.on.is_some()) {
        let tf = recording.transforms.iter().find(|t| t.child == camera.name).expect("the camera's frame");
        assert_eq!(Some(tf.parent.clone()), camera.on.as_ref().map(|f| f.to_string()));
        let mount = camera.mount.as_ref().map(|m| m.isometry()).unwrap_or_else(Isometry3::identity);
        assert!((tf.isometry().translation.vector - mount.translation.vector).norm() < 1e-9, "{tf:?}");
        assert!(tf.isometry().rotation.angle_to(&mount.rotation) < 1e-9, "{tf:?}");
    }
    assert!(recording.transforms.iter().any(|t| t.child == "wrist" && t.parent == "r1.tool"));
    // Each arm's tool, in its base, as it moves, in the run's order.
    for arm in &lab.arms {
        let tool: Vec<_> = recording.transforms.iter().filter(|t| t.child == format!("{}.tool", arm.name)).collect();
        assert!(tool.len() > 3, "{}: {tool:?}", arm.name);
        assert!(tool.iter().all(|t| t.parent == format!("{}.base", arm.name)));
        assert!(tool.windows(2).all(|w| w[0].time <= w[1].time));
    }

    // Every station localized by `vl + cv + touch`: a rough pose from the wrist camera, then
    // the fit of the touches. With nothing disturbed and no noise, the rough pose is already
    // the fine one and the contacts lie exactly on the faces: the fit's residual is zero.
    let stations: Vec<&str> = recording.localizations.iter().map(|l| l.child.trim_end_matches(".inst")).collect();
    assert!(stations.len() >= 3, "{stations:?}");
    for station in &stations {
        let model = lab.stations.iter().find(|s| s.name == *station).expect("a station");
        let records: Vec<_> = recording.localization_records.iter().filter(|r| r.station == *station).collect();
        let rough = records.iter().find(|r| r.stage == "rough").expect("a rough pose");
        let fine = records.iter().find(|r| r.stage == "fine").expect("a fine pose");
        assert_eq!((rough.source.as_deref(), rough.camera.as_deref()), (Some("vl+cv"), Some("wrist")));
        assert!(rough.reprojection_px.is_some() && rough.time <= fine.time);
        let points: Vec<[f64; 3]> = model.touch.as_ref().expect("touch points").faces.iter().flat_map(|f| f.points.clone()).collect();
        assert_eq!(fine.contacts, Some(points.len()));
        assert!(fine.rms_residual_mm.expect("a residual") < 1e-6, "{fine:?}");
        assert!(fine.correction_mm.expect("a correction") < 1e-6 && fine.correction_deg.expect("an angle") < 1e-6, "{fine:?}");
        // The fine pose is the station's nominal one (closed form: the lab's `at`, in metres).
        let at = model.at.as_ref().expect("a nominal pose").isometry();
        for (got, want) in fine.position_m.iter().zip(at.translation.vector.iter()) {
            assert!((got - want / 1000.0).abs() < 1e-9, "{fine:?} against {at:?}");
        }
        // Each contact is the probe tip's centre, one tip radius (10 mm tip: 5 mm) off a
        // declared touch point (given in the marker frame), in `world`.
        let marker = recording.transforms.iter().rev().find(|t| t.child == format!("{station}.marker")).expect("the marker").isometry();
        let prefix = format!("contact/{station}/");
        let contacts: Vec<_> = recording.contacts.iter().filter(|(id, _)| id.starts_with(&prefix)).collect();
        assert_eq!(contacts.len(), points.len());
        for (id, [x, y, z]) in contacts {
            let local = marker.inverse() * Point3::new(x * 1000.0, y * 1000.0, z * 1000.0);
            let off = points.iter().map(|p| (local - Point3::from(*p)).norm()).fold(f64::INFINITY, f64::min);
            assert!((off - 5.0).abs() < 1e-6, "{id}: {off} mm off its touch point");
        }
    }
    let topics: Vec<(&str, &str)> = recording.channels.iter().map(|c| (c.topic.as_str(), c.schema.as_str())).collect();
    for topic in [
        ("/scene", "foxglove.SceneUpdate"),
        ("/contacts", "foxglove.SceneUpdate"),
        ("/localization", "labflow.Localization"),
        ("/localization/uncertainty", "foxglove.SceneUpdate"),
        ("/localized/sealer/rough", "foxglove.PoseInFrame"),
        ("/localized/sealer/fine", "foxglove.PoseInFrame"),
    ] {
        assert!(topics.contains(&topic), "{topic:?} in {topics:?}");
    }
    // The scene: each arm at its base, each station a block 25 mm under its nominal pose.
    for arm in &lab.arms {
        let (id, frame) = (format!("arm/{}", arm.name), format!("{}.base", arm.name));
        assert!(recording.scene.iter().any(|(i, f, _)| *i == id && *f == frame), "{id} in {frame}");
    }
    for station in lab.stations.iter().filter(|s| s.at.is_some()) {
        let at = station.at.as_ref().expect("a pose");
        let id = format!("station/{}", station.name);
        let (_, frame, position) = recording.scene.iter().find(|(i, _, _)| *i == id).expect("in the scene");
        assert_eq!(*frame, at.frame.to_string());
        let want = at.isometry() * Point3::new(0.0, 0.0, -25.0);
        assert!(position.iter().zip(want.coords.iter()).all(|(got, want)| (got - want / 1000.0).abs() < 1e-9), "{position:?}");
    }
}

#[test]
fn the_scanner_cells_tool_ends_where_the_protocol_sent_it() {
    let plan = plan("scanner_pick.lab", &[("targets", "1")]);
    let recording = recorded_exact(&plan, "scanner.mcap");
    let near = |a: [f64; 3], b: [f64; 3]| a.iter().zip(b).all(|(a, b)| (a - b).abs() < 1e-6);
    let tf = |child: &'static str| recording.transforms.iter().filter(move |t| t.child == child);
    // A landmark where the lab puts it: (200, 550) mm, turned 90 degrees about z.
    let marker = tf("ws.2").next().expect("a landmark");
    assert!(near(marker.translation, [0.2, 0.55, 0.0]), "{marker:?}");
    let half = std::f64::consts::FRAC_1_SQRT_2;
    assert!(marker.rotation.iter().zip([0.0, 0.0, half, half]).all(|(a, b)| (a - b).abs() < 1e-9), "{marker:?}");
    // The tool: first at `home` (300, 0, 400) mm, last 50 mm above the destination
    // (0, -450, 100) mm, where a place retreats to; turned half a turn about x.
    let tool: Vec<_> = tf("ur.tool").collect();
    assert!(tool.len() >= 7, "home, above, at and above the pick and the place: {tool:?}");
    let (first, last) = (tool[0], tool[tool.len() - 1]);
    assert!(near(first.translation, [0.3, 0.0, 0.4]), "{first:?}");
    assert!(near(last.translation, [0.0, -0.45, 0.15]), "{last:?}");
    for t in [first, last] {
        assert!((t.rotation[0].abs() - 1.0).abs() < 1e-6, "roll 180 deg: {t:?}");
    }
    let end = recording.steps.iter().filter_map(|s| s.end).fold(0.0, f64::max);
    assert!(first.time > 0.0 && last.time <= end + 1e-9, "{first:?} {last:?} within the run's 0..{end} s");
    assert!(recording.contacts.is_empty() && recording.localization_records.is_empty(), "the scanner cell touches nothing");
    let ids: Vec<&str> = recording.scene.iter().map(|(id, _, _)| id.as_str()).collect();
    assert!(ids.contains(&"arm/ur") && ids.contains(&"tool/ur"), "{ids:?}");
}

/// A dry-run served live, watched by a client of Foxglove's WebSocket protocol: it is told the
/// channels, subscribes to them and receives their messages while the run plays, paced.
#[test]
fn a_live_run_serves_its_channels_and_messages_over_foxglove_websocket() {
    use futures::{SinkExt, StreamExt};
    use tokio_tungstenite::tungstenite::{client::IntoClientRequest, http::HeaderValue, Message};
    let plan = plan("scanner_pick.lab", &[("targets", "1")]);
    let recorder = Recorder::unrecorded(&plan, &sources()).expect("a recorder");
    let server = labflow_runtime::live::serve(&recorder, 0).expect("serves");
    let url = server.url();
    assert!(url.starts_with("ws://127.0.0.1:"), "{url}");

    // The run starts once a viewer is connected, and plays at 20 times real time.
    let observer: Arc<dyn RunObserver> = Arc::new(labflow_runtime::live::Paced::new(recorder.clone(), 20.0));
    let viewers = Arc::new(std::sync::atomic::AtomicBool::new(false));
    let started = viewers.clone();
    let run = std::thread::spawn(move || {
        let deadline = Instant::now() + Duration::from_secs(30);
        while !started.load(std::sync::atomic::Ordering::SeqCst) && Instant::now() < deadline {
            std::thread::sleep(Duration::from_millis(10));
        }
        let mut options = DryRunOptions { sim: SimConfig::exact(1), ..DryRunOptions::default() };
        options.exec.observer = Some(Observer(observer));
        let begun = Instant::now();
        let result = dry_run(&plan, &options);
        (result, begun.elapsed())
    });
    let runtime = tokio::runtime::Builder::new_current_thread().enable_all().build().expect("a runtime");
    let (topics, received) = runtime.block_on(async {
        tokio::time::timeout(Duration::from_secs(60), async {
            let mut request = url.as_str().into_client_request().expect("a request");
            request.headers_mut().insert("sec-websocket-protocol", HeaderValue::from_static("foxglove.sdk.v1"));
            let (mut socket, response) = tokio_tungstenite::connect_async(request).await.expect("connects");
            assert_eq!(response.headers().get("sec-websocket-protocol").and_then(|v| v.to_str().ok()), Some("foxglove.sdk.v1"));
            let mut topics = std::collections::BTreeMap::new();
            let mut received = std::collections::BTreeSet::new();
            while let Some(message) = socket.next().await {
                match message.expect("a message") {
                    Message::Text(text) => {
                        let value: serde_json::Value = serde_json::from_str(&text).expect("json");
                        if value["op"] == "advertise" {
                            let mut subscriptions = Vec::new();
                            for channel in value["channels"].as_array().expect("channels") {
                                let id = channel["id"].as_u64().expect("an id");
                                topics.insert(id, channel["topic"].as_str().expect("a topic").to_string());
                                subscriptions.push(serde_json::json!({"id": id, "channelId": id}));
                            }
                            let subscribe = serde_json::json!({"op": "subscribe", "subscriptions": subscriptions});
                            socket.send(Message::text(subscribe.to_string())).await.expect("subscribes");
                            viewers.store(true, std::sync::atomic::Ordering::SeqCst);
                        }
                    }
                    // Message data: opcode 1, the subscription's id (u32), the log time (u64),
                    // the payload.
                    Message::Binary(data) if data.first() == Some(&1) && data.len() >= 13 => {
                        let id = u32::from_le_bytes([data[1], data[2], data[3], data[4]]);
                        if let Some(topic) = topics.get(&u64::from(id)) {
                            received.insert(topic.clone());
                        }
                        if ["/tf", "/steps", "/scene"].iter().all(|t| received.contains(*t)) {
                            break;
                        }
                    }
                    _ => {}
                }
            }
            (topics, received)
        })
        .await
        .expect("the viewer gets the run's messages in time")
    });
    let advertised: Vec<&str> = topics.values().map(String::as_str).collect();
    for topic in ["/steps", "/log", "/tf", "/scene"] {
        assert!(advertised.contains(&topic), "{topic} in {advertised:?}");
    }
    assert!(["/tf", "/steps", "/scene"].iter().all(|t| received.contains(*t)), "{received:?}");
    let (result, took) = run.join().expect("the run ends");
    assert!(result.run.failure.is_none(), "{:?}", result.run.failure);
    // Paced: the run's virtual seconds took a twentieth of them on the wall clock, not none.
    let virtual_end = result.run.duration;
    assert!(virtual_end > 1.0 && took.as_secs_f64() >= virtual_end / 20.0 * 0.9, "{virtual_end} s of run in {took:?}");
    server.stop();
}
