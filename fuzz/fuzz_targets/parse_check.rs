//! Any text through parse, check and plan: nothing may panic, hang or overflow.
#![no_main]

use labflow_check::loader::FileSystem;
use libfuzzer_sys::fuzz_target;
use std::path::Path;

struct NoFiles;

impl FileSystem for NoFiles {
    fn read(&self, path: &Path) -> std::io::Result<String> {
        Err(std::io::Error::new(std::io::ErrorKind::NotFound, path.display().to_string()))
    }
}

fuzz_target!(|data: &[u8]| {
    let Ok(text) = std::str::from_utf8(data) else { return };
    let checked = labflow_check::check("fuzz.lab", text, None, &NoFiles);
    if checked.errors() == 0 {
        for protocol in checked.protocols() {
            let _ = checked.plan(Some(&protocol.name.name), &[]);
        }
    }
});
