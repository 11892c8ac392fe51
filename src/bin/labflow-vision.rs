//! `labflow-vision`: the vision worker, the one executable that links OpenCV. `labflow` starts
//! it (`labflow-vision serve`, `labflow-vision calibrate ...`); see `labflow_vision::worker`.

fn main() {
    std::process::exit(labflow_vision::worker::main(std::env::args_os().collect()));
}
