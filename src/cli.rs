//! The command line.

use crate::render::{self, Style};
use clap::{Parser, Subcommand, ValueEnum};
use labflow_interpreter::loader::DiskFileSystem;
use labflow_interpreter::{check_file, codes};
use std::io::{IsTerminal, Write};
use std::path::PathBuf;

/// Exit codes: 0 clean (warnings allowed), 1 errors in the input, 2 usage or I/O problems.
pub const EXIT_OK: i32 = 0;
pub const EXIT_ERRORS: i32 = 1;
pub const EXIT_USAGE: i32 = 2;

#[derive(Parser)]
#[command(name = "labflow", version, about = "Check, plan and run robotic lab protocols written in the Lab language")]
struct Cli {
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
enum Format {
    Human,
    Json,
}

#[derive(Subcommand)]
enum Command {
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
    },
    /// Explain a diagnostic code, e.g. `labflow explain E0301`.
    Explain { code: String },
}

pub fn main() -> i32 {
    let cli = match Cli::try_parse() {
        Ok(cli) => cli,
        Err(error) => {
            let _ = error.print();
            return if error.use_stderr() { EXIT_USAGE } else { EXIT_OK };
        }
    };
    let color = match cli.color {
        ColorChoice::Always => true,
        ColorChoice::Never => false,
        ColorChoice::Auto => std::io::stderr().is_terminal() && std::env::var_os("NO_COLOR").is_none(),
    };
    let style = Style { color, unicode: true };
    match cli.command {
        Command::Check { files, format } => check(&files, format, style),
        Command::Plan { file, json, protocol, params, output } => plan(&file, json, protocol.as_deref(), &params, output.as_deref(), style),
        Command::Explain { code } => explain(&code),
    }
}

fn check(files: &[PathBuf], format: Format, style: Style) -> i32 {
    let mut worst = EXIT_OK;
    let mut reports = Vec::new();
    for file in files {
        let checked = match check_file(file, &DiskFileSystem) {
            Ok(checked) => checked,
            Err(error) => {
                eprintln!("error: cannot read {}: {error}", file.display());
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
                let mut stderr = std::io::stderr().lock();
                if render::human(&checked.diagnostics, &checked.sources, style, &mut stderr).is_err() {
                    return EXIT_USAGE;
                }
                let _ = writeln!(stderr, "{}: {}", file.display(), render::summary(checked.errors(), checked.warnings()));
            }
        }
    }
    if format == Format::Json {
        if reports.len() == 1 {
            println!("{}", reports[0]);
        } else {
            println!("[{}]", reports.join(",\n"));
        }
    }
    worst
}

fn plan(
    file: &std::path::Path,
    json: bool,
    protocol: Option<&str>,
    params: &[String],
    output: Option<&std::path::Path>,
    style: Style,
) -> i32 {
    let mut pairs = Vec::new();
    for param in params {
        match param.split_once('=') {
            Some((name, value)) => pairs.push((name.trim().to_string(), value.trim().to_string())),
            None => {
                eprintln!("error: --param takes NAME=VALUE, not `{param}`");
                return EXIT_USAGE;
            }
        }
    }
    let checked = match check_file(file, &DiskFileSystem) {
        Ok(checked) => checked,
        Err(error) => {
            eprintln!("error: cannot read {}: {error}", file.display());
            return EXIT_USAGE;
        }
    };
    {
        let mut stderr = std::io::stderr().lock();
        let _ = render::human(&checked.diagnostics, &checked.sources, style, &mut stderr);
    }
    if checked.errors() > 0 {
        eprintln!("{}: {}; no plan", file.display(), render::summary(checked.errors(), checked.warnings()));
        return EXIT_ERRORS;
    }
    let plan = match checked.plan(protocol, &pairs) {
        Ok(plan) => plan,
        Err(error) => {
            eprintln!("error: {error}");
            return EXIT_USAGE;
        }
    };
    let text = if json {
        match serde_json::to_string_pretty(&plan) {
            Ok(text) => text,
            Err(error) => {
                eprintln!("error: cannot write the plan: {error}");
                return EXIT_USAGE;
            }
        }
    } else {
        crate::plan_text::render(&plan, &checked.sources)
    };
    match output {
        Some(path) => {
            if let Err(error) = std::fs::write(path, text + "\n") {
                eprintln!("error: cannot write {}: {error}", path.display());
                return EXIT_USAGE;
            }
        }
        None => println!("{text}"),
    }
    EXIT_OK
}

fn explain(code: &str) -> i32 {
    match codes::find(code) {
        Some(doc) => {
            println!("{}: {}\n\n{}\n\nExample:\n\n{}\n\nFix: {}", doc.code, doc.title, doc.explanation, indent(doc.example), doc.fix);
            EXIT_OK
        }
        None => {
            eprintln!("error: no diagnostic code `{code}`; codes look like E0301 or W0601");
            EXIT_USAGE
        }
    }
}

fn indent(text: &str) -> String {
    text.lines().map(|l| format!("    {l}")).collect::<Vec<_>>().join("\n")
}
