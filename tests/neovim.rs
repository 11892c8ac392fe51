//! End to end with a real editor: headless Neovim and its built-in LSP client open the CMC
//! protocol with an error inserted, and the diagnostic must arrive at the right line; then
//! go-to-definition on an arm's model must open the standard library at the model's name.
//! `make test` installs Neovim when it is missing.

use std::process::Command;
use std::time::{Duration, Instant};

#[test]
fn neovim_shows_the_diagnostic_at_the_right_line() {
    let Ok(version) = Command::new("nvim").arg("--version").output() else {
        // The suite's set-up installs Neovim; a machine without it cannot run this test at all.
        panic!("nvim is not installed: run `make test`, which installs it, or `apt-get install neovim`");
    };
    assert!(version.status.success());
    let dir = std::env::temp_dir().join(format!("labflow-nvim-{}", std::process::id()));
    std::fs::create_dir_all(&dir).expect("temp dir");
    let text = std::fs::read_to_string("protocols/cmc.lab").expect("readable");
    // Place before anything was picked: E0401 on that line.
    let needle = "pick plate: microplate_96 from rack with r2 on failure retry 1";
    let broken = text.replacen(needle, "place plate at rack with r2", 1);
    let expected_line = broken[..broken.find("place plate at rack with r2").expect("present")].matches('\n').count() + 1;
    // The cursor on the model of `arm r1: gofa_crb15000` (line one-based, column zero-based).
    let model_at = broken.find("r1: gofa_crb15000").expect("present") + 4;
    let model_line = broken[..model_at].matches('\n').count() + 1;
    let model_column = model_at - broken[..model_at].rfind('\n').map_or(0, |i| i + 1);
    let file = dir.join("cmc.lab");
    std::fs::write(&file, &broken).expect("writable");
    let result = dir.join("diagnostics.txt");
    let mut child = Command::new("nvim")
        .args(["--headless", "--clean", "-n", "-u", "NONE", "-c", "luafile tests/neovim/lsp.lua"])
        .env("LABFLOW_BIN", env!("CARGO_BIN_EXE_labflow"))
        .env("LABFLOW_FILE", &file)
        .env("LABFLOW_RESULT", &result)
        .env("LABFLOW_DEFINITION_AT", format!("{model_line}:{model_column}"))
        .env("XDG_STATE_HOME", &dir)
        .env("XDG_DATA_HOME", &dir)
        .spawn()
        .expect("nvim starts");
    let started = Instant::now();
    loop {
        if child.try_wait().expect("waits").is_some() {
            break;
        }
        if started.elapsed() > Duration::from_secs(60) {
            let _ = child.kill();
            panic!("Neovim did not finish within 60 s");
        }
        std::thread::sleep(Duration::from_millis(50));
    }
    let report = std::fs::read_to_string(&result).expect("Neovim wrote its diagnostics");
    let _ = std::fs::remove_dir_all(&dir);
    // The place at the edited line is the first problem, and it arrives at that line.
    let first = report.lines().next().unwrap_or("");
    assert!(first.starts_with(&format!("{expected_line} E0401 ")), "expected E0401 at line {expected_line}: {report}");
    // The model's declaration in the shipped `arms.lab`: `arm_model ` is 10 characters.
    let arms = std::fs::read_to_string("stdlib/arms.lab").expect("readable");
    let decl_line = arms[..arms.find("arm_model gofa_crb15000").expect("declared")].matches('\n').count() + 1;
    assert!(
        report.lines().any(|l| l == format!("definition arms.lab {decl_line} 10")),
        "expected a jump to arms.lab:{decl_line}: {report}"
    );
}
