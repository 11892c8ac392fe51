//! Synthetic protocols of any length, for benchmarks and tests: the mobile CMC cell visited
//! station by station for as many cycles as it takes, written out the way a long generated
//! script would be. Every generated protocol checks clean. [`random`] makes random programs over
//! random cells; the runtime crate's `soundness` judges each against a dry-run: the differential
//! soundness test.

pub mod random;

const CELL: &str = r#"use std::labware::microplate_96
use std::arms::gofa_crb15000
use std::bases::mir250
use std::instruments::{pipetting_station, plate_sealer, plate_reader}

lab simo_lab {
  base simo: mir250 { arms: [r1, r2] }
  arm r1: gofa_crb15000 { mount: pose(y: 250 mm) in world, tool: probe { tip: 10 mm, stem: 30 mm }, camera: wrist }
  arm r2: gofa_crb15000 { mount: pose(y: -250 mm) in world, gripper: fingers { open: 130 mm } }
  camera wrist { }
  storage rack { at: pose(x: 300 mm, y: -450 mm, z: 150 mm) in world, holds: 5 of microplate_96 }
  station pipetting: pipetting_station {
    dock: "pipetting", at: pose(x: 600 mm) in world
    marker: aruco(id: 11, size: 30 mm, dict: "4x4_50")
    touch in marker {
      top: (10, 10, 0) mm, (90, 10, 0) mm, (50, 80, 0) mm
      front: (10, -5, -20) mm, (90, -5, -20) mm
      side: (105, 40, -20) mm
    }
    handover: pose(x: -60 mm, y: -140 mm, z: 12 mm) in inst
  }
  station sealer: plate_sealer {
    dock: "sealer", at: pose(x: 600 mm) in world
    marker: aruco(id: 12, size: 30 mm, dict: "4x4_50")
    touch in marker {
      top: (10, 10, 0) mm, (100, 10, 0) mm, (55, 70, 0) mm
      front: (10, -5, -25) mm, (100, -5, -25) mm
      side: (115, 35, -25) mm
    }
    handover: pose(x: -80 mm, y: -120 mm, z: 20 mm) in inst
  }
  // Two arms, each off its mount by up to 0.5 mm per axis, cannot meet a reader's 1 mm
  // (W0308): this synthetic reader's nest is taken to be as wide as the sealer's, so that every
  // generated protocol checks clean.
  station reader: plate_reader {
    dock: "reader", at: pose(x: 600 mm) in world
    marker: aruco(id: 13, size: 30 mm, dict: "4x4_50")
    touch in marker {
      top: (10, 10, 0) mm, (95, 10, 0) mm, (50, 90, 0) mm
      front: (10, -5, -20) mm, (95, -5, -20) mm
      side: (110, 45, -20) mm
    }
    handover: pose(x: -70 mm, y: -150 mm, z: 15 mm) in inst
    tolerance: 1.5 mm, 0.5 deg
  }
}
"#;

/// A protocol of at least `lines` lines.
pub fn long_protocol(lines: usize) -> String {
    let mut text = String::from(CELL);
    text.push_str("\nprotocol long_run(settle: duration = 2 s) {\n  repeat 1 {\n");
    let mut cycle = 0;
    let mut count = text.lines().count();
    while count < lines {
        cycle += 1;
        let mut chunk = format!("    // cycle {cycle}\n    pick plate: microplate_96 from rack with r2 on failure retry 1\n");
        for station in ["pipetting", "sealer", "reader"] {
            chunk.push_str(&format!(
                "    goto {station}\n    localize {station} using cv + touch with r1 on failure retry 2\n    {station}.receive\n    \
                 place plate at {station}.handover + offset(z: 2 mm) with r2\n    wait settle + 500 ms\n    {station}.run\n    \
                 {station}.give\n    pick plate from {station}.handover with r2\n    log \"{station} done in cycle\", {cycle}\n"
            ));
        }
        chunk.push_str("    place plate at rack with r2\n");
        count += chunk.lines().count();
        text.push_str(&chunk);
    }
    text.push_str("  } recover {\n    log \"stopped\"\n  }\n}\n");
    text
}
