//! Standard output and standard error for the commands.
//!
//! A reader that stops early (`labflow plan F --json | head -1`) closes the pipe: the rest of the
//! output is dropped quietly, as `cat` does, and the command still ends with the exit code it
//! decided. Rust's `println!` would panic there instead. Any other failure to write standard
//! output (a full disk) is remembered, the rest of the output dropped, and the command ends with
//! an I/O error (exit 2) through [`finish`]. A failure to write standard error has nowhere to be
//! reported and is ignored.

use std::io::{self, Write};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Mutex;

static STDOUT_CLOSED: AtomicBool = AtomicBool::new(false);
static STDERR_CLOSED: AtomicBool = AtomicBool::new(false);
static STDOUT_FAILURE: Mutex<Option<String>> = Mutex::new(None);

#[derive(Clone, Copy, PartialEq)]
enum Stream {
    Out,
    Err,
}

/// A writer to standard output or standard error that never fails and never panics.
pub struct Output {
    stream: Stream,
}

/// Standard output.
pub fn stdout() -> Output {
    Output { stream: Stream::Out }
}

/// Standard error.
pub fn stderr() -> Output {
    Output { stream: Stream::Err }
}

impl Output {
    fn closed(&self) -> &'static AtomicBool {
        match self.stream {
            Stream::Out => &STDOUT_CLOSED,
            Stream::Err => &STDERR_CLOSED,
        }
    }

    /// Stops the stream after a failed write, remembering why unless the reader went away.
    fn fail(&self, error: io::Error) {
        self.closed().store(true, Ordering::Relaxed);
        if self.stream == Stream::Out && error.kind() != io::ErrorKind::BrokenPipe {
            if let Ok(mut failure) = STDOUT_FAILURE.lock() {
                failure.get_or_insert_with(|| error.to_string());
            }
        }
    }
}

impl Write for Output {
    fn write(&mut self, buf: &[u8]) -> io::Result<usize> {
        if !self.closed().load(Ordering::Relaxed) {
            let written = match self.stream {
                Stream::Out => io::stdout().lock().write_all(buf),
                Stream::Err => io::stderr().lock().write_all(buf),
            };
            if let Err(error) = written {
                self.fail(error);
            }
        }
        Ok(buf.len())
    }

    fn flush(&mut self) -> io::Result<()> {
        if !self.closed().load(Ordering::Relaxed) {
            let flushed = match self.stream {
                Stream::Out => io::stdout().lock().flush(),
                Stream::Err => io::stderr().lock().flush(),
            };
            if let Err(error) = flushed {
                self.fail(error);
            }
        }
        Ok(())
    }
}

/// Flushes standard output; the failure to write it, if there was one other than a closed pipe.
pub fn finish() -> Option<String> {
    let _ = stdout().flush();
    STDOUT_FAILURE.lock().ok().and_then(|mut failure| failure.take())
}

/// `print!` to [`stdout`] (dry-runs' reports and `labflow doc`).
macro_rules! out {
    ($($arg:tt)*) => {{
        use std::io::Write as _;
        let _ = write!($crate::output::stdout(), $($arg)*);
    }};
}

/// `println!` to [`stdout`].
macro_rules! outln {
    ($($arg:tt)*) => {{
        use std::io::Write as _;
        let _ = writeln!($crate::output::stdout(), $($arg)*);
    }};
}

/// `eprintln!` to [`stderr`].
macro_rules! errln {
    ($($arg:tt)*) => {{
        use std::io::Write as _;
        let _ = writeln!($crate::output::stderr(), $($arg)*);
    }};
}

pub(crate) use {errln, out, outln};
