//! Journals on the command line: where `run` and `dry-run` journal (beside their recording, or
//! `--journal PATH`), and `labflow resume`, which runs a stopped run's command line again, in
//! the directory it was given in, on the plan it began with, going on from its journal. The
//! journal itself is `labflow_runtime::journal`; what a resumed step does is
//! `labflow_runtime::exec::resume`.

use crate::cli::{EXIT_OK, EXIT_USAGE};
use crate::output::errln;
use clap::ValueEnum;
use labflow_check::plan::Plan;
use labflow_runtime::exec::resume::Ask;
use labflow_runtime::journal::{self, Header, Journal, Past, Record};
use std::io::{BufRead, IsTerminal, Write};
use std::path::{Path, PathBuf};
use std::sync::Arc;

/// What a resumed step in doubt that no device can settle is taken for.
#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
pub enum InDoubt {
    /// Ask on the terminal (and stop, when there is none).
    Ask,
    /// It finished.
    Done,
    /// It did not finish: run it again.
    Again,
}

/// A run being resumed: its journal, read, and the answer for steps in doubt.
pub struct Resuming {
    pub path: PathBuf,
    pub header: Header,
    pub in_doubt: InDoubt,
}

/// Where a run journals.
pub enum JournalMode {
    /// A new journal: at this path, or where the command puts it by default (none for a dry-run
    /// that neither records nor names one).
    Create(Option<PathBuf>),
    Resume(Box<Resuming>),
}

impl JournalMode {
    /// A dry-run's: `--journal`, else beside `--record`'s recording, else none.
    pub fn of(journal: Option<PathBuf>, record: Option<&Path>, resume: Option<Resuming>) -> JournalMode {
        match resume {
            Some(resuming) => JournalMode::Resume(Box::new(resuming)),
            None => JournalMode::Create(journal.or_else(|| record.map(journal::beside))),
        }
    }

    /// The plan a resumed run goes on with (the one it began with).
    pub fn plan(&self) -> Option<&Plan> {
        match self {
            JournalMode::Resume(resuming) => Some(&resuming.header.plan),
            JournalMode::Create(_) => None,
        }
    }

    pub fn resuming(&self) -> bool {
        matches!(self, JournalMode::Resume(_))
    }

    /// Creates the journal (its directory too) or opens it to go on with. `resimulate`: the
    /// run's devices are simulated in this process (a dry-run), so steps done before are
    /// simulated again rather than taken as they were.
    pub fn open(&self, plan: &Plan, default: Option<PathBuf>, resimulate: bool) -> Result<(Option<Arc<Journal>>, Option<Ask>), String> {
        match self {
            JournalMode::Create(path) => {
                let Some(path) = path.clone().or(default) else { return Ok((None, None)) };
                if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
                    std::fs::create_dir_all(dir).map_err(|e| format!("journal {}: {e}", path.display()))?;
                }
                let header = Header {
                    format: journal::FORMAT.to_string(),
                    labflow: env!("CARGO_PKG_VERSION").to_string(),
                    // `args_os`: an argument that is not UTF-8 must not stop the run (it is kept lossily).
                    args: std::env::args_os().skip(1).map(|a| a.to_string_lossy().into_owned()).collect(),
                    dir: std::env::current_dir().map(|d| d.display().to_string()).unwrap_or_else(|_| ".".to_string()),
                    plan: plan.clone(),
                    start_unix_ns: journal::unix_ns(),
                };
                let journal = Journal::create(&path, &header).map_err(|e| e.to_string())?;
                errln!("journaling to {} (`labflow resume {}` goes on after a crash)", path.display(), path.display());
                Ok((Some(Arc::new(journal)), None))
            }
            JournalMode::Resume(resuming) => {
                let (journal, _, torn) = Journal::resume(&resuming.path, resimulate).map_err(|e| e.to_string())?;
                if torn > 0 {
                    errln!("note: the journal's last record was cut off by the crash ({torn} bytes); it was removed");
                }
                Ok((Some(Arc::new(journal)), Some(ask(resuming.in_doubt))))
            }
        }
    }
}

fn ask(policy: InDoubt) -> Ask {
    Ask(Arc::new(move |question: &str| match policy {
        InDoubt::Done => Some(true),
        InDoubt::Again => Some(false),
        InDoubt::Ask => {
            if !std::io::stdin().is_terminal() {
                return None;
            }
            let stdin = std::io::stdin();
            loop {
                eprint!("{question} [y/n] ");
                let _ = std::io::stderr().flush();
                let mut line = String::new();
                match stdin.lock().read_line(&mut line) {
                    Ok(0) | Err(_) => return None,
                    Ok(_) => match line.trim().to_ascii_lowercase().as_str() {
                        "y" | "yes" => return Some(true),
                        "n" | "no" => return Some(false),
                        _ => eprintln!("answer y (it finished) or n (it did not: run it again)"),
                    },
                }
            }
        }
    }))
}

/// A path beside `path` that does not exist yet: `run.resumed-1.mcap`, `run.resumed-2.mcap`, ...
pub fn free_beside(path: &Path) -> PathBuf {
    if !path.exists() {
        return path.to_path_buf();
    }
    let stem = path.file_stem().map(|s| s.to_string_lossy().into_owned()).unwrap_or_default();
    let ext = path.extension().map(|e| format!(".{}", e.to_string_lossy())).unwrap_or_default();
    (1..).map(|n| path.with_file_name(format!("{stem}.resumed-{n}{ext}"))).find(|p| !p.exists()).unwrap_or_else(|| path.to_path_buf())
}

/// `labflow resume RUN`.
pub fn resume(run: &Path, in_doubt: InDoubt) -> i32 {
    let path = if run.extension().is_some_and(|e| e == "mcap") { journal::beside(run) } else { run.to_path_buf() };
    let path = match std::fs::canonicalize(&path) {
        Ok(p) => p,
        Err(e) => {
            errln!("error: {}: {e}", path.display());
            return EXIT_USAGE;
        }
    };
    let contents = match journal::read(&path) {
        Ok(c) => c,
        Err(e) => {
            errln!("error: {e}");
            return EXIT_USAGE;
        }
    };
    if contents.records.iter().rev().find_map(|r| match r {
        Record::Finished { ok, .. } => Some(*ok),
        Record::Resumed { .. } => Some(false),
        _ => None,
    }) == Some(true)
    {
        errln!("the run of {} finished; there is nothing to resume", path.display());
        return EXIT_OK;
    }
    let (mut done, mut doubt) = (0usize, 0usize);
    let mut ends = std::collections::HashMap::new();
    for record in &contents.records {
        match record {
            Record::Intent { step, occurrence, attempt, .. } => {
                ends.entry((*step, *occurrence, *attempt)).or_insert(Past::InDoubt);
            }
            Record::Done { step, occurrence, attempt, .. } => {
                ends.insert((*step, *occurrence, *attempt), Past::Done(None));
            }
            Record::Failed { step, occurrence, attempt, .. } => {
                ends.insert((*step, *occurrence, *attempt), Past::Failed { failure: String::new(), reason: String::new() });
            }
            Record::Resumed { .. } | Record::Finished { .. } => {}
        }
    }
    for end in ends.values() {
        match end {
            Past::Done(_) => done += 1,
            Past::InDoubt => doubt += 1,
            Past::Failed { .. } | Past::New => {}
        }
    }
    let header = contents.header;
    if let Err(e) = std::env::set_current_dir(&header.dir) {
        errln!("error: the run began in {}, which cannot be entered: {e}", header.dir);
        return EXIT_USAGE;
    }
    let cli = match crate::cli::parse_again(&header.args) {
        Ok(cli) => cli,
        Err(e) => {
            errln!("error: the journal's command line `labflow {}` does not read: {e}", header.args.join(" "));
            return EXIT_USAGE;
        }
    };
    errln!(
        "resuming `labflow {}` (protocol `{}`) from {}: {done} step run(s) done before are not repeated{}",
        header.args.join(" "),
        header.plan.protocol,
        path.display(),
        match doubt {
            0 => String::new(),
            n => format!("; {n} in doubt are settled first"),
        }
    );
    crate::cli::dispatch(cli, Some(Resuming { path, header, in_doubt }))
}
