//! The command line.

use crate::output::{errln, out, outln};
use crate::render::{self, Style};
use clap::{Parser, Subcommand, ValueEnum};
use labflow_check::loader::DiskFileSystem;
use labflow_check::{check_file, codes};
use std::io::{IsTerminal, Write};
use std::path::PathBuf;

/// Exit codes: 0 clean (warnings allowed), 1 errors in the input, 2 usage or I/O problems, 3 a
/// run (or dry-run) the protocol stopped on purpose with `abort`.
pub const EXIT_OK: i32 = 0;
pub const EXIT_ERRORS: i32 = 1;
pub const EXIT_USAGE: i32 = 2;
pub const EXIT_ABORTED: i32 = 3;

/// Whether a run ended at an `abort` of its protocol.
#[cfg(feature = "runtime")]
pub(crate) fn aborted(run: &labflow_runtime::exec::RunReport) -> bool {
    run.failure.as_ref().is_some_and(|f| f.failure == labflow_runtime::exec::FailureKind::Aborted)
}

#[derive(Parser)]
#[command(name = "labflow", version, about = "Check, plan and run robotic lab protocols written in the Lab language")]
pub(crate) struct Cli {
    #[command(subcommand)]
    command: Command,
    /// When to colour the output.
    #[arg(long, value_enum, default_value_t = ColorChoice::Auto, global = true)]
    color: ColorChoice,
}

#[derive(Clone, Copy, ValueEnum)]
enum ColorChoice {
    Auto,
    Always,
    Never,
}

#[derive(Clone, Copy, ValueEnum, PartialEq)]
pub(crate) enum Format {
    Human,
    Json,
}

#[derive(Subcommand)]
enum Command {
    /// Start a project: a folder NAME with a protocol and its cell, a cell file for the
    /// simulators, an empty `calib/`, and a README that says what to edit first.
    New {
        /// The folder to make (it must be new, or empty); its name names the lab and the protocol.
        #[arg(value_name = "NAME")]
        dir: PathBuf,
    },
    /// Check files for mistakes before any robot moves.
    Check {
        /// The `.lab` files to check.
        #[arg(required = true)]
        files: Vec<PathBuf>,
        /// How to print the diagnostics.
        #[arg(long, value_enum, default_value_t = Format::Human)]
        format: Format,
    },
    /// Compile a protocol to its step plan.
    Plan {
        file: PathBuf,
        /// Print the plan as JSON.
        #[arg(long)]
        json: bool,
        /// The protocol to compile, when the file has several.
        #[arg(long)]
        protocol: Option<String>,
        /// A parameter value, `NAME=VALUE`, written as in the language (`cycles=3`, `gap=5mm`).
        #[arg(long = "param", value_name = "NAME=VALUE")]
        params: Vec<String>,
        /// Write the plan to this file instead of standard output.
        #[arg(long, short)]
        output: Option<PathBuf>,
        /// Plan it even though the checker gave up on it (E0003): the plan is not checked.
        #[arg(long)]
        allow_unchecked: bool,
    },
    #[cfg(feature = "runtime")]
    /// Run a protocol against the simulated lab, in virtual time.
    DryRun {
        file: PathBuf,
        /// The protocol to run, when the file has several.
        #[arg(long)]
        protocol: Option<String>,
        /// A parameter value, `NAME=VALUE`.
        #[arg(long = "param", value_name = "NAME=VALUE")]
        params: Vec<String>,
        /// Seed of the simulated world (disturbances, noise, faults); the same seed gives the same run.
        #[arg(long, default_value_t = 1)]
        seed: u64,
        /// Monte Carlo: this many runs over fresh disturbances and noise, on every core.
        #[arg(long, default_value_t = 1)]
        runs: usize,
        /// Exit 1 unless the runs succeed at least this often with 95 % confidence (the lower
        /// bound of the success rate's Wilson interval): a fraction or a percentage, `0.95` or `95%`.
        #[arg(long, value_name = "RATE")]
        require: Option<String>,
        /// Localize every station this way instead of as the protocol says: vl, cv, cv+touch, vl+touch, vl+cv, vl+cv+touch.
        #[arg(long)]
        strategy: Option<String>,
        /// Inject a fault: KIND@p=P, KIND@step=N or KIND@n=N (kinds: marker-not-seen, no-contact,
        /// qr-unreadable, grasp-lost, instrument-error, disconnect).
        #[arg(long = "fault", value_name = "SPEC")]
        faults: Vec<String>,
        /// How far instruments stand from their nominal poses: `MM,DEG` (default 10,5).
        #[arg(long, value_name = "MM,DEG")]
        disturbance: Option<String>,
        /// Standard deviation of a touch contact, mm (default 0.1).
        #[arg(long, value_name = "MM")]
        touch_noise: Option<f64>,
        /// Leave out the timeline.
        #[arg(long)]
        no_timeline: bool,
        /// Record the run to this MCAP file (Foxglove's schemas; read it with `labflow inspect`),
        /// and journal it beside (`PATH` with `.journal`).
        #[arg(long, value_name = "PATH")]
        record: Option<PathBuf>,
        /// Write a report into this directory: for one run, its tables (steps.csv,
        /// placements.csv) and plots (gantt.svg, path-ARM.svg) and the recording they are read
        /// from (run.mcap, unless --record names another file); for a Monte Carlo, a histogram of
        /// the placement error per station (handover-STATION.svg).
        #[arg(long, value_name = "DIR")]
        report: Option<PathBuf>,
        /// Serve the run to Foxglove over its WebSocket protocol on 127.0.0.1 while it runs,
        /// played at `--speed` times real time.
        #[arg(long)]
        live: bool,
        /// The port `--live` serves on.
        #[arg(long, value_name = "PORT", default_value_t = labflow_runtime::live::DEFAULT_PORT, requires = "live")]
        live_port: u16,
        /// With `--live`, play the run this many times faster than real time (its virtual
        /// clock held to the wall clock).
        #[arg(long, value_name = "N", default_value_t = 1.0, requires = "live")]
        speed: f64,
        /// Journal the run to this file: `labflow resume PATH` goes on from it after a crash.
        #[arg(long, value_name = "PATH")]
        journal: Option<PathBuf>,
        /// How the simulated cameras see: `model` (noise over the truth, fast) or `rendered`
        /// (each frame rendered through the camera model and read by the OpenCV pipeline).
        #[arg(long, value_enum, default_value_t = VisionMode::Model)]
        vision: VisionMode,
        /// How to print the result: `human`, `json`, or `csv` (one run's timeline, a row per step
        /// in the order the steps started; the columns of `labflow report`'s steps.csv where
        /// they are the same).
        #[arg(long, value_enum, default_value_t = DryRunFormat::Human)]
        format: DryRunFormat,
        /// Write what would go to standard output into this file instead.
        #[arg(long, short, value_name = "FILE")]
        output: Option<PathBuf>,
        /// Also write one run's placements (each pick and the place after it) as CSV to this
        /// file, the columns of `labflow report`'s placements.csv.
        #[arg(long, value_name = "FILE")]
        placements_csv: Option<PathBuf>,
        /// Run it even though the checker gave up on it (E0003): the plan is not checked.
        #[arg(long)]
        allow_unchecked: bool,
    },
    #[cfg(feature = "runtime")]
    /// Start the protocol simulators of a cell file's devices, where it says, until stopped:
    /// a cell to try before the hardware arrives.
    Simulate {
        /// The protocol whose lab the cell file maps.
        file: PathBuf,
        /// The cell file (`cell.toml`): each device's driver and address.
        #[arg(long)]
        cell: PathBuf,
        /// Run the simulated devices this many times faster than the real ones.
        #[arg(long, default_value_t = 1.0)]
        speed: f64,
        /// The width of what a simulated gripper finds between its fingers when it closes, mm
        /// (0: nothing, so every grip fails).
        #[arg(long, value_name = "MM", default_value_t = 40.0)]
        object: f64,
        /// Seed of the simulated world a probing arm's simulator touches (the instruments'
        /// disturbances, the arms' mounts): give `run` the same seed, so that its simulated
        /// camera sees the instruments where this simulator's probe meets them.
        #[arg(long, default_value_t = 1)]
        seed: u64,
    },
    #[cfg(feature = "runtime")]
    /// Run a protocol on the cell: the real devices of a cell file (and the simulated lab for
    /// those it marks `simulated`), after saying what will move and asking to go on.
    Run {
        file: PathBuf,
        /// The cell file (`cell.toml`): each device's driver, address and limits.
        #[arg(long)]
        cell: PathBuf,
        /// The protocol to run, when the file has several.
        #[arg(long)]
        protocol: Option<String>,
        /// A parameter value, `NAME=VALUE`.
        #[arg(long = "param", value_name = "NAME=VALUE")]
        params: Vec<String>,
        /// Start without asking (the devices' states and what will move are still printed).
        #[arg(long)]
        yes: bool,
        /// Seed of the simulated devices (instruments, cameras, buttons the cell file simulates).
        #[arg(long, default_value_t = 1)]
        seed: u64,
        /// Run the devices the cell file leaves simulated this many times faster than the real
        /// ones (to try a cell against `labflow simulate --speed N`; real devices keep their pace).
        #[arg(long, value_name = "N", default_value_t = 1.0)]
        simulated_speed: f64,
        /// Record the run to this MCAP file instead of `runs/<protocol>-<UTC time>.mcap` beside
        /// the cell file.
        #[arg(long, value_name = "PATH", conflicts_with = "no_record")]
        record: Option<PathBuf>,
        /// Record nothing (the run is still journaled).
        #[arg(long)]
        no_record: bool,
        /// Serve the run to Foxglove over its WebSocket protocol on 127.0.0.1 while it runs.
        #[arg(long)]
        live: bool,
        /// The port `--live` serves on.
        #[arg(long, value_name = "PORT", default_value_t = labflow_runtime::live::DEFAULT_PORT, requires = "live")]
        live_port: u16,
        /// Journal the run to this file instead of beside its recording.
        #[arg(long, value_name = "PATH")]
        journal: Option<PathBuf>,
        /// How to print the result.
        #[arg(long, value_enum, default_value_t = Format::Human)]
        format: Format,
    },
    #[cfg(feature = "runtime")]
    /// Write a recording's report: steps.csv, placements.csv, gantt.svg and path-ARM.svg.
    Report {
        recording: PathBuf,
        /// The directory to write into (made when missing).
        #[arg(long, value_name = "DIR")]
        out: PathBuf,
    },
    #[cfg(feature = "runtime")]
    /// Go on with a run that stopped (a crash, a power cut, Ctrl-C, a failure) from its journal:
    /// steps done are never sent again, failures are handled as they were, and a step that began
    /// but never ended is settled against the devices (or by asking) before anything moves.
    Resume {
        /// The run's journal (`runs/<protocol>-<time>.journal`), or its recording beside it.
        run: PathBuf,
        /// What a step in doubt that no device can settle (an instrument's action) is taken
        /// for: `ask` (on a terminal; elsewhere the resume stops there), `done`, `again`.
        #[arg(long, value_enum, default_value_t = crate::journaling::InDoubt::Ask)]
        in_doubt: crate::journaling::InDoubt,
    },
    #[cfg(feature = "runtime")]
    /// Run a recorded run again on the simulated cell, every step that measures or acts answered
    /// from the recording (localizations, scans, scanner poses, instrument actions, picks and
    /// places, their failures), and print every decision that differs. Exit 0 when none does, 1
    /// when one does.
    Replay {
        recording: PathBuf,
        /// Replay this protocol file as it is now instead of the plan the recording holds (after
        /// editing the protocol, or with a newer labflow).
        #[arg(long)]
        with: Option<PathBuf>,
        /// Which protocol of `--with`'s file (the recorded protocol's name by default).
        #[arg(long)]
        protocol: Option<String>,
        /// A parameter value of `--with`'s protocol, `NAME=VALUE`, written as in the language.
        #[arg(long = "param", value_name = "NAME=VALUE")]
        params: Vec<String>,
        /// How to print the result.
        #[arg(long, value_enum, default_value_t = Format::Human)]
        format: Format,
    },
    #[cfg(feature = "runtime")]
    /// Summarize a recording (`run`, `dry-run --record`): steps with their outcomes and
    /// attempts, failures with their lines, localizations, logs.
    Inspect {
        recording: PathBuf,
        /// How to print the result.
        #[arg(long, value_enum, default_value_t = Format::Human)]
        format: Format,
    },
    #[cfg(feature = "runtime")]
    /// Connect to every device of a cell file and print its state (modes, errors, pose,
    /// joints, outputs, gripper), moving nothing.
    Devices {
        /// The protocol whose lab the cell file maps.
        file: PathBuf,
        #[arg(long)]
        cell: PathBuf,
    },
    #[cfg(feature = "runtime")]
    /// Calibrate a camera, a table homography or a camera on a robot's tool.
    #[command(subcommand)]
    Calibrate(Calibrate),
    /// Format files in the one canonical layout (in place), or check that they are.
    Fmt {
        #[arg(required = true)]
        files: Vec<PathBuf>,
        /// Change nothing; show a diff and exit 1 when a file is not formatted.
        #[arg(long)]
        check: bool,
    },
    /// Serve editors over the language server protocol, on stdin and stdout.
    Lsp,
    /// Explain a diagnostic code, e.g. `labflow explain E0301`; `--list` lists every code.
    Explain {
        #[arg(required_unless_present = "list")]
        code: Option<String>,
        /// List every diagnostic code with its title.
        #[arg(long, conflicts_with = "code")]
        list: bool,
    },
    /// The language reference: a declaration kind and its fields (`labflow doc station`), a
    /// statement (`for`), `statements`, `builtins`, `units`, `frames`; with no topic, the topics.
    Doc {
        topic: Option<String>,
        /// Print in Markdown; with no topic, the whole reference (`docs/reference.md`).
        #[arg(long)]
        markdown: bool,
    },
}

/// What `dry-run` prints: for people, JSON, or one run's timeline as CSV.
#[cfg(feature = "runtime")]
#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
enum DryRunFormat {
    Human,
    Json,
    Csv,
}

#[cfg(feature = "runtime")]
#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
enum VisionMode {
    Model,
    Rendered,
}

#[cfg(feature = "runtime")]
#[derive(Subcommand)]
enum Calibrate {
    /// Intrinsics and distortion from images of a chessboard; writes the calibration file and
    /// prints the RMS reprojection error.
    Camera {
        #[arg(required = true)]
        images: Vec<PathBuf>,
        /// Inner corners across and down.
        #[arg(long, default_value = "9x6")]
        board: String,
        /// The printed square's side, mm.
        #[arg(long, default_value_t = 25.0)]
        square: f64,
        /// Fit the sixth-order radial term too (wide-angle lenses).
        #[arg(long)]
        free_k3: bool,
        /// Where to write the calibration file.
        #[arg(long, short, default_value = "camera.toml")]
        output: PathBuf,
    },
    /// The undistorted-pixel → table homography from four or more point pairs (a CSV with a
    /// `u,v,x,y` header); prints each pair's residual.
    Homography {
        pairs: PathBuf,
        /// Where to write the homography.
        #[arg(long, short, default_value = "homography.toml")]
        output: PathBuf,
    },
    /// The camera → tool transform of an eye-in-hand camera from robot poses and marker
    /// observations (JSON: a list of `{ "tool": POSE, "marker": POSE }`, mm and degrees or
    /// quaternions); prints each sample's residual and the camera's `mount:`.
    HandEye {
        samples: PathBuf,
        /// tsai, park, horaud, andreff or daniilidis.
        #[arg(long, default_value = "park")]
        method: String,
        /// The arm whose tool carries the camera, for the `mount:` line.
        #[arg(long, default_value = "arm")]
        arm: String,
        /// Also write the result as JSON.
        #[arg(long, short)]
        output: Option<PathBuf>,
    },
}

#[cfg(feature = "runtime")]
/// Runs the calibration in the vision worker, which prints its report and errors itself.
fn calibrate(command: Calibrate) -> i32 {
    use labflow_optics::wire::CalibrateCommand;
    let command = match command {
        Calibrate::Camera { images, board, square, free_k3, output } => CalibrateCommand::Camera { images, board, square, free_k3, output },
        Calibrate::Homography { pairs, output } => CalibrateCommand::Homography { pairs, output },
        Calibrate::HandEye { samples, method, arm, output } => CalibrateCommand::HandEye { samples, method, arm, output },
    };
    match crate::vision_worker::calibrate(&command) {
        Ok(code) => code,
        Err(message) => {
            errln!("error: {message}");
            EXIT_USAGE
        }
    }
}

/// Runs the command line. Output goes through [`crate::output`]: a closed pipe ends it quietly,
/// any other failure to write standard output is an I/O error (exit 2).
pub fn main() -> i32 {
    let code = run();
    match crate::output::finish() {
        Some(failure) => {
            errln!("error: cannot write to standard output: {failure}");
            EXIT_USAGE
        }
        None => code,
    }
}

fn run() -> i32 {
    let cli = match Cli::try_parse() {
        Ok(cli) => cli,
        Err(error) => {
            let _ = error.print();
            return if error.use_stderr() { EXIT_USAGE } else { EXIT_OK };
        }
    };
    dispatch(cli, None)
}

/// The run a command goes on with, for `labflow resume`.
#[cfg(feature = "runtime")]
pub(crate) type Resume = Option<crate::journaling::Resuming>;
#[cfg(not(feature = "runtime"))]
pub(crate) type Resume = Option<std::convert::Infallible>;

/// A command line parsed again from a journal, to resume.
#[cfg(feature = "runtime")]
pub(crate) fn parse_again(args: &[String]) -> Result<Cli, String> {
    Cli::try_parse_from(std::iter::once("labflow".to_string()).chain(args.iter().cloned())).map_err(|e| e.to_string())
}

/// Runs a parsed command line; `resume` is the journal of the run it goes on with.
pub(crate) fn dispatch(cli: Cli, resume: Resume) -> i32 {
    #[cfg(not(feature = "runtime"))]
    let _ = resume;
    let color = match cli.color {
        ColorChoice::Always => true,
        ColorChoice::Never => false,
        ColorChoice::Auto => std::io::stderr().is_terminal() && std::env::var_os("NO_COLOR").is_none(),
    };
    let style = Style { color, unicode: true };
    match cli.command {
        Command::New { dir } => crate::new::new(&dir),
        Command::Check { files, format } => check(&files, format, style),
        Command::Plan { file, json, protocol, params, output, allow_unchecked } => {
            let request = PlanRequest { protocol: protocol.as_deref(), params: &params, allow_unchecked };
            plan(&file, json, request, output.as_deref(), style)
        }
        #[cfg(feature = "runtime")]
        Command::DryRun {
            file,
            protocol,
            params,
            seed,
            runs,
            require,
            strategy,
            faults,
            disturbance,
            touch_noise,
            no_timeline,
            record,
            report,
            live,
            live_port,
            speed,
            journal,
            vision,
            format,
            output,
            placements_csv,
            allow_unchecked,
        } => {
            let journal = crate::journaling::JournalMode::of(journal, record.as_deref(), resume);
            let request = DryRunRequest {
                protocol,
                params,
                seed,
                runs,
                require,
                strategy,
                faults,
                disturbance,
                touch_noise,
                timeline: !no_timeline,
                record,
                report,
                live: live.then_some((live_port, speed)),
                journal,
                rendered: vision == VisionMode::Rendered,
                format,
                output,
                placements_csv,
                allow_unchecked,
            };
            dry_run(&file, request, style)
        }
        #[cfg(feature = "runtime")]
        Command::Simulate { file, cell, speed, object, seed } => crate::cells::simulate(&file, &cell, speed, object, seed, style),
        #[cfg(feature = "runtime")]
        Command::Run { file, cell, protocol, params, yes, seed, simulated_speed, record, no_record, live, live_port, journal, format } => {
            let journal = match resume {
                Some(resuming) => crate::journaling::JournalMode::Resume(Box::new(resuming)),
                None => crate::journaling::JournalMode::Create(journal),
            };
            let request = crate::run::RunRequest {
                journal,
                protocol,
                params,
                yes,
                seed,
                simulated_speed,
                record: (!no_record).then_some(record),
                live: live.then_some(live_port),
                json: format == Format::Json,
            };
            crate::run::run(&file, &cell, request, style)
        }
        #[cfg(feature = "runtime")]
        Command::Report { recording, out } => crate::report::report(&recording, &out),
        #[cfg(feature = "runtime")]
        Command::Resume { run, in_doubt } => crate::journaling::resume(&run, in_doubt),
        #[cfg(feature = "runtime")]
        Command::Replay { recording, with, protocol, params, format } => {
            let request = crate::replay::ReplayRequest { with: with.as_deref(), protocol, params: &params, format };
            crate::replay::replay(&recording, request, style)
        }
        #[cfg(feature = "runtime")]
        Command::Inspect { recording, format } => crate::recording::inspect(&recording, format == Format::Json),
        #[cfg(feature = "runtime")]
        Command::Devices { file, cell } => crate::cells::devices(&file, &cell, style),
        #[cfg(feature = "runtime")]
        Command::Calibrate(command) => calibrate(command),
        Command::Fmt { files, check } => fmt(&files, check, style),
        Command::Lsp => crate::lsp::run(),
        Command::Explain { code: Some(code), list: false } => explain(&code),
        Command::Explain { .. } => explain_list(),
        Command::Doc { topic, markdown } => doc(topic.as_deref(), markdown),
    }
}

/// Formats files; with `check`, only reports the ones that would change.
fn fmt(files: &[PathBuf], check: bool, style: Style) -> i32 {
    let mut worst = EXIT_OK;
    for file in files {
        // As `check` reads files (only regular files of text up to the size limit). A
        // byte-order mark is set aside, so a syntax error's column is the one people see, and
        // written back.
        let text = match labflow_check::loader::read_source(file) {
            Ok(text) => text,
            Err(error) => {
                errln!("error: cannot read {}: {error}", file.display());
                worst = EXIT_USAGE;
                continue;
            }
        };
        let bom = text.starts_with(labflow_grammar::lines::BOM);
        let body = labflow_check::loader::strip_bom(text.clone());
        let formatted = match labflow_grammar::format::format(&body) {
            Ok(formatted) if bom => format!("{}{formatted}", labflow_grammar::lines::BOM),
            Ok(formatted) => formatted,
            Err(diagnostic) => {
                let mut sources = labflow_check::source::SourceMap::new();
                sources.add(labflow_check::source::SourceFile::new(file.display().to_string(), body, None));
                let mut stderr = crate::output::stderr();
                let _ = render::human(&[*diagnostic], &sources, style, &mut stderr);
                let _ = writeln!(stderr, "{}: not formatted (it does not parse)", file.display());
                worst = worst.max(EXIT_ERRORS);
                continue;
            }
        };
        if formatted == text {
            continue;
        }
        if check {
            outln!("{}", crate::diff::unified(&file.display().to_string(), &text, &formatted));
            worst = worst.max(EXIT_ERRORS);
        } else if let Err(error) = std::fs::write(file, formatted) {
            errln!("error: cannot write {}: {error}", file.display());
            worst = EXIT_USAGE;
        }
    }
    worst
}

#[cfg(feature = "runtime")]
struct DryRunRequest {
    protocol: Option<String>,
    params: Vec<String>,
    seed: u64,
    runs: usize,
    require: Option<String>,
    strategy: Option<String>,
    faults: Vec<String>,
    disturbance: Option<String>,
    touch_noise: Option<f64>,
    timeline: bool,
    record: Option<PathBuf>,
    report: Option<PathBuf>,
    /// `--live`: the port, and the speed to play at.
    live: Option<(u16, f64)>,
    journal: crate::journaling::JournalMode,
    rendered: bool,
    format: DryRunFormat,
    /// `-o FILE`: standard output's text goes there instead.
    output: Option<PathBuf>,
    placements_csv: Option<PathBuf>,
    allow_unchecked: bool,
}

/// Which protocol to plan, with what, and whether an unchecked program is accepted.
pub(crate) struct PlanRequest<'a> {
    pub(crate) protocol: Option<&'a str>,
    pub(crate) params: &'a [String],
    pub(crate) allow_unchecked: bool,
}

pub(crate) fn parse_params(params: &[String]) -> Result<Vec<(String, String)>, String> {
    params
        .iter()
        .map(|p| {
            p.split_once('=')
                .map(|(n, v)| (n.trim().to_string(), v.trim().to_string()))
                .ok_or_else(|| format!("--param takes NAME=VALUE, not `{p}`"))
        })
        .collect()
}

#[cfg(feature = "runtime")]
/// Checks, plans and dry-runs a file; exits 1 when the run stopped on an unhandled failure, 3
/// when it stopped at an `abort`.
fn dry_run(file: &std::path::Path, request: DryRunRequest, style: Style) -> i32 {
    use labflow_check::plan::Rough;
    use labflow_drivers::sim::{Fault, HomographyFit};
    use labflow_runtime::dryrun::{self, DryRunOptions};
    let pairs = match parse_params(&request.params) {
        Ok(p) => p,
        Err(e) => {
            errln!("error: {e}");
            return EXIT_USAGE;
        }
    };
    let mut options = DryRunOptions::default();
    options.sim.seed = request.seed;
    for spec in &request.faults {
        match Fault::parse(spec) {
            Ok(f) => options.sim.faults.push(f),
            Err(e) => {
                errln!("error: --fault {e}");
                return EXIT_USAGE;
            }
        }
    }
    if let Some(d) = &request.disturbance {
        let parts: Vec<Option<f64>> = d.split(',').map(|x| x.trim().parse::<f64>().ok().filter(|v| v.is_finite() && *v >= 0.0)).collect();
        match parts.as_slice() {
            [Some(mm), Some(deg)] if *mm <= 1000.0 && *deg <= 180.0 => {
                options.sim.errors.disturbance_mm = *mm;
                options.sim.errors.disturbance_deg = *deg;
            }
            _ => {
                errln!("error: --disturbance takes MM,DEG with at most 1000 mm and 180 deg, e.g. 10,90");
                return EXIT_USAGE;
            }
        }
    }
    if let Some(sigma) = request.touch_noise {
        if !(sigma.is_finite() && (0.0..=100.0).contains(&sigma)) {
            errln!("error: --touch-noise takes a standard deviation of 0 to 100 mm, not {sigma}");
            return EXIT_USAGE;
        }
        options.sim.errors.touch_sigma_mm = Some(sigma);
    }
    if let Some(strategy) = &request.strategy {
        options.exec.strategy = Some(match strategy.replace(' ', "").as_str() {
            "vl" => (Some(Rough::Vl), false),
            "cv" => (Some(Rough::Cv), false),
            "cv+touch" => (Some(Rough::Cv), true),
            "vl+touch" => (Some(Rough::Vl), true),
            "vl+cv" => (Some(Rough::VlCv), false),
            "vl+cv+touch" => (Some(Rough::VlCv), true),
            other => {
                errln!("error: unknown strategy `{other}`; use vl, cv, cv+touch, vl+touch, vl+cv or vl+cv+touch");
                return EXIT_USAGE;
            }
        });
    }
    let plan_request =
        PlanRequest { protocol: request.protocol.as_deref(), params: &request.params, allow_unchecked: request.allow_unchecked };
    // A resumed run goes on with the plan it began with, whatever the file says now.
    let plan = match request.journal.plan() {
        Some(plan) => plan.clone(),
        None => match checked_plan(file, &plan_request, &pairs, style, "nothing was run") {
            Ok((_, plan)) => plan,
            Err(code) => return code,
        },
    };
    if request.runs == 0 {
        errln!("error: --runs must be at least 1");
        return EXIT_USAGE;
    }
    if request.runs > 1 && (request.format == DryRunFormat::Csv || request.placements_csv.is_some()) {
        errln!("error: --format csv and --placements-csv write one run's tables; leave out --runs");
        return EXIT_USAGE;
    }
    if request.format == DryRunFormat::Csv && !request.timeline {
        errln!("error: --format csv writes the timeline; leave out --no-timeline");
        return EXIT_USAGE;
    }
    // Each zone's calibration file: the twin errs by what its fit's residuals imply.
    let base = file.parent().unwrap_or(std::path::Path::new("."));
    for zone in &plan.lab.zones {
        let Some(name) = &zone.homography else { continue };
        let path = base.join(name);
        let fit = std::fs::read_to_string(&path)
            .map_err(|e| e.to_string())
            .and_then(|text| labflow_optics::Homography::from_toml_with_fit(&text).map_err(|e| e.to_string()));
        match fit {
            Ok((_, Some(fit))) => {
                options.sim.homography_fits.insert(zone.name.clone(), HomographyFit { points: fit.points, rms_mm: fit.rms_mm });
            }
            Ok((_, None)) if request.format == DryRunFormat::Human => {
                errln!("note: zone `{}`: {} has no [fit]; the dry-run maps its pixels exactly", zone.name, path.display())
            }
            Err(e) if request.format == DryRunFormat::Human => {
                errln!("note: zone `{}`: {} could not be read ({e}); the dry-run maps its pixels exactly", zone.name, path.display())
            }
            _ => {}
        }
    }
    let required = match request.require.as_deref().map(parse_rate).transpose() {
        Ok(r) => r,
        Err(e) => {
            errln!("error: --require {e}");
            return EXIT_USAGE;
        }
    };
    if request.rendered {
        let base = file.parent().unwrap_or(std::path::Path::new("."));
        match crate::vision_sim::customizer(&plan.lab, base) {
            Ok((customize, notes)) => {
                options.customize = Some(customize);
                if request.format == DryRunFormat::Human {
                    errln!("vision: rendered frames read by the OpenCV pipeline");
                    for note in notes {
                        errln!("  {note}");
                    }
                }
            }
            Err(message) => {
                errln!("error: {message}");
                return EXIT_USAGE;
            }
        }
    }
    if (request.record.is_some() || request.live.is_some()) && request.runs > 1 {
        errln!("error: --record and --live take one run; leave out --runs");
        return EXIT_USAGE;
    }
    if matches!(&request.journal, crate::journaling::JournalMode::Create(Some(_))) && request.runs > 1 {
        errln!("error: --journal journals one run; leave out --runs");
        return EXIT_USAGE;
    }
    if request.runs == 1 {
        options.interruptible = true;
        // The simulated cell lives in this process: a resume simulates the steps done again.
        match request.journal.open(&plan, None, true) {
            Ok((journal, ask)) => {
                options.exec.journal = journal;
                options.exec.ask = ask;
            }
            Err(e) => {
                errln!("error: {e}; nothing was run");
                return EXIT_USAGE;
            }
        }
        // A report is read from the run's recording: the one asked for, or one in its directory;
        // a resumed run records beside the recording of the run before.
        let record = match &request.record {
            Some(path) if request.journal.resuming() => Some(crate::journaling::free_beside(path)),
            other => other.clone(),
        };
        let record = record.or_else(|| request.report.as_ref().map(|dir| dir.join("run.mcap")));
        // The placements' table is read from a recording too, as `labflow report` reads it:
        // without one asked for, a temporary one, removed once read.
        let temporary = (record.is_none() && request.placements_csv.is_some()).then(crate::recording::temporary_path);
        let record = record.or_else(|| temporary.clone());
        if let (None, Some(path)) = (&request.record, &record) {
            if let Err(e) = std::fs::remove_file(path).or_else(|e| if e.kind() == std::io::ErrorKind::NotFound { Ok(()) } else { Err(e) }) {
                errln!("error: {}: {e}", path.display());
                return EXIT_USAGE;
            }
        }
        let recorder = match (&record, request.live) {
            (Some(path), _) if temporary.is_some() => crate::recording::start_quietly(path, &plan, "dry-run", file, &options.sim).map(Some),
            (Some(path), _) => crate::recording::start(path, &plan, "dry-run", file, None, &options.sim).map(Some),
            (None, Some(_)) => crate::recording::start_unrecorded(&plan, "dry-run", file).map(Some),
            (None, None) => Ok(None),
        };
        let recorder = match recorder {
            Ok(recorder) => recorder,
            Err(e) => {
                errln!("error: {e}");
                return EXIT_USAGE;
            }
        };
        let live = match (&recorder, request.live) {
            (Some(recorder), Some((port, speed))) => match crate::recording::serve(recorder, port) {
                Ok(server) => {
                    errln!("  played at {speed} times real time");
                    Some(server)
                }
                Err(e) => {
                    errln!("error: {e}");
                    return EXIT_USAGE;
                }
            },
            _ => None,
        };
        if let Some(recorder) = &recorder {
            let observer: std::sync::Arc<dyn labflow_runtime::exec::observe::RunObserver> = match request.live {
                Some((_, speed)) => std::sync::Arc::new(labflow_runtime::live::Paced::new(recorder.clone(), speed)),
                None => recorder.clone(),
            };
            options.exec.observer = Some(labflow_runtime::exec::observe::Observer(observer));
        }
        let result = dryrun::dry_run(&plan, &options);
        if let Some(live) = live {
            live.stop();
        }
        if let Some(recorder) = recorder {
            if let Err(e) = crate::recording::finish(&recorder) {
                errln!("error: {e}");
                return EXIT_ERRORS;
            }
        }
        let recording = match &record {
            Some(path) if request.report.is_some() || request.placements_csv.is_some() => {
                let read = std::fs::read(path)
                    .map_err(|e| format!("{}: {e}", path.display()))
                    .and_then(|bytes| labflow_runtime::record::read(&bytes).map_err(|e| format!("{}: {e}", path.display())));
                if let Some(path) = &temporary {
                    let _ = std::fs::remove_file(path);
                }
                match read {
                    Ok(recording) => Some(recording),
                    Err(e) => {
                        errln!("error: {e}");
                        return EXIT_USAGE;
                    }
                }
            }
            _ => None,
        };
        if let (Some(dir), Some(recording)) = (&request.report, &recording) {
            match crate::report::write(recording, dir) {
                Ok(files) => errln!("report: {} files in {}", files.len(), dir.display()),
                Err(e) => {
                    errln!("error: {e}");
                    return EXIT_USAGE;
                }
            }
        }
        if let (Some(path), Some(recording)) = (&request.placements_csv, &recording) {
            if let Err(e) = crate::report::write_placements(recording, path) {
                errln!("error: {e}");
                return EXIT_USAGE;
            }
        }
        let text = match request.format {
            DryRunFormat::Json => serde_json::to_string_pretty(&result).unwrap_or_default() + "\n",
            DryRunFormat::Human => crate::dry_run::render_run(&result, request.timeline),
            DryRunFormat::Csv => match crate::report::timeline_csv(&result.run.timeline) {
                Ok(text) => text,
                Err(e) => {
                    errln!("error: {e}");
                    return EXIT_USAGE;
                }
            },
        };
        if let Err(code) = emit(&text, request.output.as_deref()) {
            return code;
        }
        // A run that stopped on a failure, put a plate outside its tolerance, missed a pick or
        // sorted a part into the wrong bin failed; so did one under a required rate.
        let below = required.is_some_and(|r| !meets_rate(&dryrun::summarize(std::slice::from_ref(&result)), r));
        return if aborted(&result.run) {
            EXIT_ABORTED
        } else if result.failed() || below {
            EXIT_ERRORS
        } else {
            EXIT_OK
        };
    }
    let threads = std::thread::available_parallelism().map(|n| n.get()).unwrap_or(1);
    let bar = (std::io::stderr().is_terminal() && request.format == DryRunFormat::Human).then(|| {
        let bar = indicatif::ProgressBar::new(request.runs as u64);
        bar.set_style(
            indicatif::ProgressStyle::with_template("{bar:40} {pos}/{len} runs ({eta} left)")
                .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar()),
        );
        bar
    });
    let progress = |done: usize| {
        if let Some(bar) = &bar {
            bar.set_position(done as u64);
        }
    };
    let result = dryrun::monte_carlo(&plan, &options, request.runs, threads, &progress);
    if let Some(bar) = &bar {
        bar.finish_and_clear();
    }
    let text = match request.format {
        DryRunFormat::Json => serde_json::to_string_pretty(&result).unwrap_or_default() + "\n",
        // Refused above: a Monte Carlo has no one timeline.
        DryRunFormat::Human | DryRunFormat::Csv => crate::dry_run::render_monte_carlo(&result),
    };
    if let Err(code) = emit(&text, request.output.as_deref()) {
        return code;
    }
    if let Some(dir) = &request.report {
        match crate::report::write_monte_carlo(&result, dir) {
            Ok(files) => errln!("report: {} files in {}", files.len(), dir.display()),
            Err(e) => {
                errln!("error: {e}");
                return EXIT_USAGE;
            }
        }
    }
    if required.is_some_and(|r| !meets_rate(&result, r)) {
        EXIT_ERRORS
    } else {
        EXIT_OK
    }
}

/// A command's output: to standard output, or into the file `-o` names (exit 2 when it cannot
/// be written).
#[cfg(feature = "runtime")]
fn emit(text: &str, output: Option<&std::path::Path>) -> Result<(), i32> {
    match output {
        Some(path) => std::fs::write(path, text).map_err(|error| {
            errln!("error: cannot write {}: {error}", path.display());
            EXIT_USAGE
        }),
        None => {
            out!("{text}");
            Ok(())
        }
    }
}

/// Whether the runs meet a required success rate; says why not on standard error.
#[cfg(feature = "runtime")]
fn meets_rate(result: &labflow_runtime::dryrun::MonteCarlo, required: f64) -> bool {
    if result.meets(required) {
        return true;
    }
    let runs = if result.runs == 1 { "1 run".to_string() } else { format!("{} runs", result.runs) };
    errln!(
        "error: {} of {runs} succeeded ({}, 95% lower bound {}), under the required {}{}",
        result.successful_runs,
        percent(result.run_rate),
        percent(result.run_interval.0),
        percent(required),
        if result.run_rate >= required { "; more runs narrow the interval" } else { "" }
    );
    false
}

#[cfg(feature = "runtime")]
fn percent(rate: f64) -> String {
    format!("{:.1}%", rate * 100.0)
}

/// `0.95` or `95%`: a rate between 0 and 1.
#[cfg(feature = "runtime")]
fn parse_rate(text: &str) -> Result<f64, String> {
    let trimmed = text.trim();
    let (number, scale) = match trimmed.strip_suffix('%') {
        Some(n) => (n.trim(), 100.0),
        None => (trimmed, 1.0),
    };
    match number.parse::<f64>() {
        Ok(v) if v.is_finite() && (0.0..=scale).contains(&v) => Ok(v / scale),
        _ => Err(format!("takes a rate from 0 to 1 or a percentage from 0% to 100%, not `{text}`")),
    }
}

fn check(files: &[PathBuf], format: Format, style: Style) -> i32 {
    let mut worst = EXIT_OK;
    let mut reports = Vec::new();
    for file in files {
        let checked = match check_file(file, &DiskFileSystem) {
            Ok(checked) => checked,
            Err(error) => {
                errln!("error: cannot read {}: {error}", file.display());
                worst = EXIT_USAGE;
                continue;
            }
        };
        if checked.errors() > 0 && worst == EXIT_OK {
            worst = EXIT_ERRORS;
        }
        match format {
            Format::Json => reports.push(render::json(&checked.diagnostics, &checked.sources)),
            Format::Human => {
                let mut stderr = crate::output::stderr();
                if render::human(&checked.diagnostics, &checked.sources, style, &mut stderr).is_err() {
                    return EXIT_USAGE;
                }
                let _ = writeln!(stderr, "{}: {}", file.display(), render::summary(checked.errors(), checked.warnings()));
            }
        }
    }
    if format == Format::Json {
        if reports.len() == 1 {
            outln!("{}", reports[0]);
        } else {
            outln!("[{}]", reports.join(",\n"));
        }
    }
    worst
}

fn plan(file: &std::path::Path, json: bool, request: PlanRequest, output: Option<&std::path::Path>, style: Style) -> i32 {
    let pairs = match parse_params(request.params) {
        Ok(p) => p,
        Err(e) => {
            errln!("error: {e}");
            return EXIT_USAGE;
        }
    };
    let (checked, plan) = match checked_plan(file, &request, &pairs, style, "no plan") {
        Ok(both) => both,
        Err(code) => return code,
    };
    let text = if json {
        match serde_json::to_string_pretty(&plan) {
            Ok(text) => text,
            Err(error) => {
                errln!("error: cannot write the plan: {error}");
                return EXIT_USAGE;
            }
        }
    } else {
        crate::plan_text::render(&plan, &checked.sources)
    };
    match output {
        Some(path) => {
            if let Err(error) = std::fs::write(path, text + "\n") {
                errln!("error: cannot write {}: {error}", path.display());
                return EXIT_USAGE;
            }
        }
        None => outln!("{text}"),
    }
    EXIT_OK
}

fn explain(code: &str) -> i32 {
    match codes::find(code) {
        Some(doc) => {
            outln!("{}: {}\n\n{}\n\nExample:\n\n{}\n\nFix: {}", doc.code, doc.title, doc.explanation, indent(doc.example), doc.fix);
            EXIT_OK
        }
        None => {
            errln!("error: no diagnostic code `{code}`; codes look like E0301 or W0601");
            EXIT_USAGE
        }
    }
}

/// Every diagnostic code with its title, errors before warnings, each in order.
fn explain_list() -> i32 {
    let mut docs: Vec<&codes::CodeDoc> = codes::CODES.iter().collect();
    docs.sort_by_key(|d| (!d.code.starts_with('E'), d.code));
    let mut severity = ' ';
    for doc in docs {
        let first = doc.code.chars().next().unwrap_or(' ');
        if first != severity {
            if severity != ' ' {
                outln!();
            }
            outln!("{}", if first == 'E' { "Errors:" } else { "Warnings:" });
            severity = first;
        }
        outln!("  {}  {}", doc.code, doc.title);
    }
    outln!("\n`labflow explain CODE` says what one means, with an example and the fix.");
    EXIT_OK
}

/// `labflow doc [TOPIC]`.
fn doc(topic: Option<&str>, markdown: bool) -> i32 {
    match topic {
        None if markdown => out_text(&crate::doc::markdown()),
        None => out_text(&crate::doc::list()),
        Some(name) => match crate::doc::topic(name) {
            Some(text) => out_text(&text),
            None => {
                errln!("error: no topic `{name}` in the reference");
                match crate::doc::nearest(name) {
                    Some(near) => errln!("  did you mean `{near}`?"),
                    None => errln!("  `labflow doc` lists the topics"),
                }
                EXIT_USAGE
            }
        },
    }
}

fn out_text(text: &str) -> i32 {
    out!("{text}");
    EXIT_OK
}

fn indent(text: &str) -> String {
    text.lines().map(|l| format!("    {l}")).collect::<Vec<_>>().join("\n")
}

/// Checks a file, shows its diagnostics on standard error, and compiles the protocol to its plan;
/// the exit code when any of that fails (`outcome` says what did not happen on errors).
pub(crate) fn checked_plan(
    file: &std::path::Path,
    request: &PlanRequest,
    pairs: &[(String, String)],
    style: Style,
    outcome: &str,
) -> Result<(labflow_check::Checked, labflow_check::plan::Plan), i32> {
    use labflow_check::plan::PlanError;
    let checked = check_file(file, &DiskFileSystem).map_err(|error| {
        errln!("error: cannot read {}: {error}", file.display());
        EXIT_USAGE
    })?;
    {
        let mut stderr = crate::output::stderr();
        let _ = render::human(&checked.diagnostics, &checked.sources, style, &mut stderr);
    }
    match checked.plan_with(request.protocol, pairs, request.allow_unchecked) {
        Ok(plan) => {
            if checked.errors() > 0 {
                errln!("warning: {}: the checker gave up on it, and it is planned unchecked (--allow-unchecked)", file.display());
            }
            Ok((checked, plan))
        }
        Err(PlanError::NotChecked(_)) => {
            errln!("{}: {}; {outcome}", file.display(), render::summary(checked.errors(), checked.warnings()));
            Err(EXIT_ERRORS)
        }
        Err(PlanError::Rejected(diagnostics)) => {
            let mut stderr = crate::output::stderr();
            let _ = render::human(&diagnostics, &checked.sources, style, &mut stderr);
            let given = if request.params.is_empty() {
                "with the parameters' defaults".to_string()
            } else {
                format!("with --param {}", request.params.join(", --param "))
            };
            let _ = writeln!(stderr, "{}: {} {given}; {outcome}", file.display(), render::summary(diagnostics.len(), 0));
            Err(EXIT_ERRORS)
        }
        Err(error @ PlanError::Unchecked) => {
            errln!("error: {error}; {outcome}");
            Err(EXIT_ERRORS)
        }
        Err(error) => {
            errln!("error: {error}");
            Err(EXIT_USAGE)
        }
    }
}
