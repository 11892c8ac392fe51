//! The run's journal: an append-only file that says, before each step that acts on the cell,
//! that it is about to run (an *intent*), and after it, how it ended (*done*, with what it
//! measured, or *failed* with a failure a retry or `recover` handles). `labflow resume` reads it
//! back: a step that is done is never sent again, a failure is handled as it was, and a step with
//! an intent and no end is *in doubt*: the executor asks the devices (or a person) before anything
//! moves (`exec::resume`).
//!
//! Why a file of our own and not an embedded database: the journal is written once per step and
//! read only on a resume, in order, whole. What it needs is that a record, once its write has
//! returned, survives SIGKILL and power loss, and that a record cut off half-way is seen as such.
//! An append, a checksum and an `fsync` give exactly that in about a hundred lines that can be
//! read at once, with no format to migrate and nothing to compact; a database (SQLite, redb)
//! would bring pages, a write-ahead log of its own and a dependency ten times this module, to
//! store a list.
//!
//! The format: records one after another, each `[length: u32 LE][CRC-32 of the payload: u32
//! LE][payload: JSON of a Record]`. The first record is the [`Header`]. Each append is synced
//! (`sync_data`) before the step goes on; the file's directory is synced once it is created, so
//! the file's name survives a power loss too. On reading, the first record whose length runs past
//! the end or whose checksum does not match is a torn tail (the write a crash cut off): reading
//! stops there, and [`Journal::resume`] cuts it off before appending.

use labflow_check::plan::Plan;
use labflow_check::value::RtValue;
use nalgebra::Isometry3;
use serde::{Deserialize, Serialize};
use std::collections::HashMap;
use std::fs::{File, OpenOptions};
use std::io::{Read, Seek, SeekFrom, Write};
use std::path::{Path, PathBuf};
use std::sync::Mutex;

/// The `format` a journal's header says; readers check it.
pub const FORMAT: &str = "labflow-journal-1";

/// The largest record a reader accepts (a plan is the largest): a length past it is a torn or
/// foreign file, not a record to allocate for.
const MAX_RECORD: u32 = 64 * 1024 * 1024;

/// What the journal says first: what ran, so that `labflow resume` can run it again.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct Header {
    pub format: String,
    /// The labflow that wrote it.
    pub labflow: String,
    /// The command line's arguments after the program's name (`dry-run protocols/cmc.lab
    /// --seed 3`), as given.
    pub args: Vec<String>,
    /// The directory they were given in.
    pub dir: String,
    /// The plan that ran: a resume runs this one, whatever the protocol's file says now.
    pub plan: Plan,
    /// The wall clock when the run began, nanoseconds from the Unix epoch.
    pub start_unix_ns: u64,
}

/// What a step measured: what a resumed run takes instead of measuring again.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(tag = "what", rename_all = "snake_case")]
pub enum StepResult {
    /// A station localized: its instrument frame and its marker in `world`.
    Localized { station: String, world_from_inst: Isometry3<f64>, world_from_marker: Isometry3<f64> },
    /// A zone scanned: whether it was empty, and the detections when the step kept them.
    Scanned { zone: String, empty: bool, detections: Option<Vec<RtValue>> },
    /// A measurement kept in a variable.
    Measured { value: RtValue },
}

/// One record of the journal.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(tag = "record", rename_all = "snake_case")]
pub enum Record {
    /// A resume began here.
    Resumed { unix_ns: u64 },
    /// A step attempt is about to act on the cell. `occurrence` counts the step's earlier runs in
    /// this run (a step in a loop runs once per iteration), so `(step, occurrence)` names one run
    /// of a step; `attempt` is 0, then 1 for the first retry, ...
    Intent { step: u32, occurrence: u64, attempt: u64, kind: String, line: usize, time: f64 },
    Done {
        step: u32,
        occurrence: u64,
        attempt: u64,
        time: f64,
        #[serde(default, skip_serializing_if = "Option::is_none")]
        result: Option<StepResult>,
    },
    /// A failure the run handled (a retry or `recover` followed, or it ended the run).
    Failed { step: u32, occurrence: u64, attempt: u64, time: f64, failure: String, reason: String },
    /// The run ended: `failed_at` is the step run whose failure ended it (run again on a resume).
    Finished {
        ok: bool,
        #[serde(default, skip_serializing_if = "Option::is_none")]
        failed_at: Option<(u32, u64)>,
    },
}

#[derive(Debug, thiserror::Error)]
#[error("journal {path}: {reason}")]
pub struct JournalError {
    pub path: String,
    pub reason: String,
}

/// A journal read back.
#[derive(Clone, Debug)]
pub struct Contents {
    pub header: Header,
    pub records: Vec<Record>,
    /// The length of the records that read whole; past it, `torn` bytes of a torn tail.
    pub good_len: u64,
    pub torn: u64,
}

/// Reads a journal: its header and every whole record, stopping at a torn tail.
pub fn read(path: &Path) -> Result<Contents, JournalError> {
    let fail = |reason: String| JournalError { path: path.display().to_string(), reason };
    let mut bytes = Vec::new();
    File::open(path).and_then(|mut f| f.read_to_end(&mut bytes)).map_err(|e| fail(e.to_string()))?;
    let mut at = 0usize;
    let mut payloads = Vec::new();
    while let Some(payload) = next(&bytes, at) {
        at += 8 + payload.len();
        payloads.push(payload);
    }
    let mut payloads = payloads.into_iter();
    let header: Header = match payloads.next() {
        Some(p) => serde_json::from_slice(p).map_err(|e| fail(format!("its header does not read: {e}")))?,
        None => return Err(fail("it has no header: the run was stopped before it began".to_string())),
    };
    if header.format != FORMAT {
        return Err(fail(format!("it is `{}`, not a `{FORMAT}` journal", header.format)));
    }
    let mut records = Vec::new();
    for payload in payloads {
        // A record whose checksum matched but that does not read was written by a newer labflow.
        let record: Record =
            serde_json::from_slice(payload).map_err(|e| fail(format!("record {} does not read: {e}", records.len() + 1)))?;
        records.push(record);
    }
    Ok(Contents { header, records, good_len: at as u64, torn: (bytes.len() - at) as u64 })
}

/// The payload of the record at `at`, when it is whole and its checksum matches.
fn next(bytes: &[u8], at: usize) -> Option<&[u8]> {
    let head = bytes.get(at..at.checked_add(8)?)?;
    let len = u32::from_le_bytes([head[0], head[1], head[2], head[3]]);
    let crc = u32::from_le_bytes([head[4], head[5], head[6], head[7]]);
    if len > MAX_RECORD {
        return None;
    }
    let payload = bytes.get(at + 8..(at + 8).checked_add(len as usize)?)?;
    (crc32fast::hash(payload) == crc).then_some(payload)
}

fn frame(payload: &[u8]) -> Vec<u8> {
    let mut out = Vec::with_capacity(payload.len() + 8);
    out.extend_from_slice(&(payload.len() as u32).to_le_bytes());
    out.extend_from_slice(&crc32fast::hash(payload).to_le_bytes());
    out.extend_from_slice(payload);
    out
}

/// How one attempt of a step ended before, as a resume sees it.
#[derive(Clone, Debug, PartialEq)]
pub enum Past {
    /// Never begun: run it.
    New,
    Done(Option<StepResult>),
    Failed {
        failure: String,
        reason: String,
    },
    /// Begun, never ended: what it did is to be found out.
    InDoubt,
}

/// The journal a run writes, and on a resume what the runs before it did.
pub struct Journal {
    path: PathBuf,
    file: Mutex<File>,
    past: HashMap<(u32, u64, u64), Past>,
    /// The devices died with the process that ran before (a dry-run's simulated cell): steps done
    /// are simulated again, unjournaled, to bring the simulated cell to where it was.
    resimulate: bool,
    error: Mutex<Option<String>>,
}

impl std::fmt::Debug for Journal {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Journal").field("path", &self.path).field("resimulate", &self.resimulate).finish_non_exhaustive()
    }
}

impl Journal {
    /// Creates a journal (never over an existing file), writes its header and syncs the file and
    /// its directory.
    pub fn create(path: &Path, header: &Header) -> Result<Journal, JournalError> {
        let fail = |reason: String| JournalError { path: path.display().to_string(), reason };
        let mut file = OpenOptions::new().write(true).create_new(true).open(path).map_err(|e| fail(e.to_string()))?;
        let payload = serde_json::to_vec(header).map_err(|e| fail(e.to_string()))?;
        file.write_all(&frame(&payload)).and_then(|()| file.sync_all()).map_err(|e| fail(e.to_string()))?;
        sync_dir(path).map_err(|e| fail(format!("syncing its directory: {e}")))?;
        Ok(Journal { path: path.to_path_buf(), file: Mutex::new(file), past: HashMap::new(), resimulate: false, error: Mutex::new(None) })
    }

    /// Opens a journal to go on with: reads it, cuts off a torn tail, and appends a `resumed`
    /// record. Returns the journal, its header, and how many bytes of torn tail were cut.
    pub fn resume(path: &Path, resimulate: bool) -> Result<(Journal, Header, u64), JournalError> {
        let fail = |reason: String| JournalError { path: path.display().to_string(), reason };
        let read = read(path)?;
        let file = OpenOptions::new().read(true).write(true).open(path).map_err(|e| fail(e.to_string()))?;
        if read.torn > 0 {
            file.set_len(read.good_len).and_then(|()| file.sync_all()).map_err(|e| fail(format!("cutting its torn tail: {e}")))?;
        }
        let past = past_of(&read.records);
        let mut file = file;
        file.seek(SeekFrom::End(0)).map_err(|e| fail(e.to_string()))?;
        let journal = Journal { path: path.to_path_buf(), file: Mutex::new(file), past, resimulate, error: Mutex::new(None) };
        journal.append(&Record::Resumed { unix_ns: unix_ns() }).map_err(fail)?;
        Ok((journal, read.header, read.torn))
    }

    pub fn path(&self) -> &Path {
        &self.path
    }

    /// See [`Journal::resume`].
    pub fn resimulate(&self) -> bool {
        self.resimulate
    }

    /// How an attempt ended in the runs before this one.
    pub fn past(&self, step: u32, occurrence: u64, attempt: u64) -> Past {
        self.past.get(&(step, occurrence, attempt)).cloned().unwrap_or(Past::New)
    }

    /// Whether this is a resume that found steps done before.
    pub fn resuming(&self) -> bool {
        !self.past.is_empty()
    }

    /// Appends a record and syncs it: once this returns, the record survives a crash.
    pub fn append(&self, record: &Record) -> Result<(), String> {
        let payload = serde_json::to_vec(record).map_err(|e| e.to_string())?;
        let bytes = frame(&payload);
        let mut file = self.file.lock().unwrap_or_else(|p| p.into_inner());
        let result = file.write_all(&bytes).and_then(|()| file.sync_data()).map_err(|e| e.to_string());
        if let Err(e) = &result {
            self.error.lock().unwrap_or_else(|p| p.into_inner()).get_or_insert_with(|| e.clone());
        }
        result
    }

    /// The first write that failed, if one did.
    pub fn error(&self) -> Option<String> {
        self.error.lock().unwrap_or_else(|p| p.into_inner()).clone()
    }
}

/// What each attempt came to, from the records in order: an end beats an intent; the failure
/// that ended a run is forgotten, so that a resume tries that step again.
fn past_of(records: &[Record]) -> HashMap<(u32, u64, u64), Past> {
    let mut past = HashMap::new();
    for record in records {
        match record {
            Record::Intent { step, occurrence, attempt, .. } => {
                past.entry((*step, *occurrence, *attempt)).or_insert(Past::InDoubt);
            }
            Record::Done { step, occurrence, attempt, result, .. } => {
                past.insert((*step, *occurrence, *attempt), Past::Done(result.clone()));
            }
            Record::Failed { step, occurrence, attempt, failure, reason, .. } => {
                past.insert((*step, *occurrence, *attempt), Past::Failed { failure: failure.clone(), reason: reason.clone() });
            }
            Record::Finished { failed_at: Some((step, occurrence)), .. } => {
                let last = past.keys().filter(|(s, o, _)| s == step && o == occurrence).map(|(_, _, a)| *a).max();
                if let Some(attempt) = last {
                    if matches!(past.get(&(*step, *occurrence, attempt)), Some(Past::Failed { .. })) {
                        past.remove(&(*step, *occurrence, attempt));
                    }
                }
            }
            Record::Finished { .. } | Record::Resumed { .. } => {}
        }
    }
    past
}

/// The journal beside a recording: `runs/cmc-20261217T002827Z.journal` beside `….mcap`.
pub fn beside(recording: &Path) -> PathBuf {
    recording.with_extension("journal")
}

pub fn unix_ns() -> u64 {
    std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).map(|d| u64::try_from(d.as_nanos()).unwrap_or(u64::MAX)).unwrap_or(0)
}

/// Syncs the directory a file was created in, so that its name is on disk too.
fn sync_dir(path: &Path) -> std::io::Result<()> {
    #[cfg(unix)]
    {
        let dir = match path.parent() {
            Some(d) if !d.as_os_str().is_empty() => d,
            _ => Path::new("."),
        };
        File::open(dir)?.sync_all()
    }
    #[cfg(not(unix))]
    {
        let _ = path;
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn header() -> Header {
        let file = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../protocols/scanner_pick.lab");
        let plan = labflow_check::check_file(&file, &labflow_check::loader::DiskFileSystem)
            .ok()
            .and_then(|checked| checked.plan(None, &[]).ok())
            .expect("the example plans");
        Header {
            format: FORMAT.to_string(),
            labflow: "test".to_string(),
            args: vec!["dry-run".to_string(), "x.lab".to_string()],
            dir: ".".to_string(),
            plan,
            start_unix_ns: 1,
        }
    }

    fn temp(name: &str) -> PathBuf {
        let dir = std::env::temp_dir().join(format!("labflow-journal-{}-{name}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap_or_default();
        dir.join("run.journal")
    }

    fn intent(step: u32) -> Record {
        Record::Intent { step, occurrence: 0, attempt: 0, kind: "move".to_string(), line: 3, time: 0.5 }
    }

    fn done(step: u32) -> Record {
        Record::Done { step, occurrence: 0, attempt: 0, time: 1.0, result: None }
    }

    #[test]
    fn records_read_back_in_order_and_say_what_each_attempt_came_to() -> Result<(), JournalError> {
        let path = temp("order");
        let journal = Journal::create(&path, &header())?;
        for record in [intent(1), done(1), intent(2)] {
            journal.append(&record).map_err(|reason| JournalError { path: String::new(), reason })?;
        }
        drop(journal);
        let read = read(&path)?;
        assert_eq!(read.records, vec![intent(1), done(1), intent(2)]);
        assert_eq!(read.torn, 0);
        assert_eq!(read.header.args, header().args);
        let (journal, _, torn) = Journal::resume(&path, false)?;
        assert_eq!(torn, 0);
        assert_eq!(journal.past(1, 0, 0), Past::Done(None));
        assert_eq!(journal.past(2, 0, 0), Past::InDoubt);
        assert_eq!(journal.past(3, 0, 0), Past::New);
        assert_eq!(journal.past(1, 1, 0), Past::New);
        Ok(())
    }

    #[test]
    fn a_torn_tail_at_every_byte_is_cut_and_the_records_before_it_kept() -> Result<(), JournalError> {
        let path = temp("torn");
        let journal = Journal::create(&path, &header())?;
        journal.append(&intent(1)).map_err(|reason| JournalError { path: String::new(), reason })?;
        drop(journal);
        let whole = std::fs::read(&path).map_err(|e| JournalError { path: String::new(), reason: e.to_string() })?;
        let last = frame(&serde_json::to_vec(&done(1)).unwrap_or_default());
        // Every prefix of the last record, as a crash mid-write leaves it.
        for cut in 0..last.len() {
            let mut bytes = whole.clone();
            bytes.extend_from_slice(&last[..cut]);
            std::fs::write(&path, &bytes).map_err(|e| JournalError { path: String::new(), reason: e.to_string() })?;
            let contents = read(&path)?;
            assert_eq!(contents.records, vec![intent(1)], "cut at {cut}");
            assert_eq!(contents.torn, cut as u64);
            let (journal, _, torn) = Journal::resume(&path, false)?;
            assert_eq!(torn, cut as u64);
            assert_eq!(journal.past(1, 0, 0), Past::InDoubt);
            drop(journal);
            // The tail is gone and the resume's own record follows the last whole one.
            let again = read(&path)?;
            assert_eq!(again.torn, 0);
            assert_eq!(again.records.len(), 2);
            assert!(matches!(again.records[1], Record::Resumed { .. }));
        }
        Ok(())
    }

    #[test]
    fn a_flipped_bit_ends_the_journal_there() -> Result<(), JournalError> {
        let path = temp("flip");
        let journal = Journal::create(&path, &header())?;
        for record in [intent(1), done(1)] {
            journal.append(&record).map_err(|reason| JournalError { path: String::new(), reason })?;
        }
        drop(journal);
        let mut bytes = std::fs::read(&path).map_err(|e| JournalError { path: String::new(), reason: e.to_string() })?;
        let n = bytes.len();
        bytes[n - 3] ^= 0x10;
        std::fs::write(&path, &bytes).map_err(|e| JournalError { path: String::new(), reason: e.to_string() })?;
        let read = read(&path)?;
        assert_eq!(read.records, vec![intent(1)]);
        assert!(read.torn > 0);
        Ok(())
    }

    #[test]
    fn a_journal_without_its_header_or_of_another_format_is_refused() {
        let path = temp("empty");
        std::fs::write(&path, b"").unwrap_or_default();
        assert!(read(&path).is_err_and(|e| e.reason.contains("no header")));
        let mut other = header();
        other.format = "something-else".to_string();
        std::fs::write(&path, frame(&serde_json::to_vec(&other).unwrap_or_default())).unwrap_or_default();
        assert!(read(&path).is_err_and(|e| e.reason.contains("something-else")));
        assert!(Journal::create(&path, &header()).is_err(), "never over an existing file");
    }

    #[test]
    fn the_failure_that_ended_a_run_is_tried_again_and_one_that_was_handled_is_not() {
        let failed = |step, attempt| Record::Failed {
            step,
            occurrence: 0,
            attempt,
            time: 1.0,
            failure: "grasp-lost".to_string(),
            reason: "lost it".to_string(),
        };
        let records = vec![failed(1, 0), failed(2, 0), failed(2, 1), Record::Finished { ok: false, failed_at: Some((2, 0)) }];
        let past = past_of(&records);
        assert!(matches!(past.get(&(1, 0, 0)), Some(Past::Failed { .. })));
        assert!(matches!(past.get(&(2, 0, 0)), Some(Past::Failed { .. })), "a retry followed it");
        assert_eq!(past.get(&(2, 0, 1)), None, "it ended the run");
    }
}
