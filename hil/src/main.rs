//! slung-hil: the mission demo, lockstep flights, log replay, the Pixhawk bridge and gap diagnosis.
use std::path::PathBuf;
use std::process::ExitCode;

use clap::{Parser, Subcommand};

#[derive(Parser, Debug)]
#[command(
    name = "slung-hil",
    version,
    about = "Closes the loop: demo, fly, replay, bridge, diagnose"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand, Debug)]
enum Command {
    /// The 3-drone mission against emulated Pixhawks over pseudo-terminals.
    Demo {
        #[arg(long, default_value_t = 3)]
        drones: u8,
        #[arg(long, value_name = "DIR", default_value = "out/demo")]
        out: PathBuf,
    },
    /// A lockstep closed-loop flight of one scenario, written as a ULog.
    Fly {
        #[arg(long, value_name = "FILE")]
        scenario: PathBuf,
        #[arg(long, value_name = "LOG.ulg")]
        out: PathBuf,
        #[arg(long, default_value_t = 0)]
        seed: u64,
        #[arg(long)]
        with_truth: bool,
    },
    /// Replay a .ulg, .tlog or musls .txt log through the firmware core.
    Replay {
        log: PathBuf,
        #[arg(long)]
        json: bool,
    },
    /// Bridge a real Pixhawk to the firmware core.
    Bridge {
        #[arg(long, value_name = "URL")]
        link: String,
    },
    /// Sim-to-real gap diagnosis on real flight logs.
    Diagnose {
        #[arg(long, num_args = 1.., required = true)]
        train: Vec<PathBuf>,
        #[arg(long, num_args = 1.., required = true)]
        holdout: Vec<PathBuf>,
        #[arg(long, value_name = "FILE")]
        json: Option<PathBuf>,
        #[arg(long, value_name = "DIR")]
        report: Option<PathBuf>,
    },
}

fn replay(log: &std::path::Path, json: bool) -> anyhow::Result<()> {
    use std::io::Write;
    let summary = slung_hil::replay::summarize(log)?;
    let mut out = std::io::stdout().lock();
    if json {
        writeln!(out, "{}", serde_json::to_string(&summary)?)?;
    } else {
        writeln!(
            out,
            "{}: {} log, {:.1} s",
            log.display(),
            summary.format,
            summary.duration_s
        )?;
        for topic in &summary.topics {
            writeln!(out, "  {:<40} {:>3} {:>8}", topic.name, topic.multi_id, topic.count)?;
        }
    }
    Ok(())
}

/// A reader that closed the pipe (`| head`) is not an error.
fn broken_pipe(e: &anyhow::Error) -> bool {
    e.downcast_ref::<std::io::Error>()
        .is_some_and(|e| e.kind() == std::io::ErrorKind::BrokenPipe)
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    let (name, issue) = match cli.command {
        Command::Replay { log, json } => {
            return match replay(&log, json) {
                Ok(()) => ExitCode::SUCCESS,
                Err(e) if broken_pipe(&e) => ExitCode::SUCCESS,
                Err(e) => {
                    eprintln!("slung-hil replay: {e}");
                    ExitCode::FAILURE
                }
            };
        }
        Command::Demo { .. } => ("demo", 7),
        Command::Fly { .. } => ("fly", 9),
        Command::Bridge { .. } => ("bridge", 7),
        Command::Diagnose { .. } => ("diagnose", 9),
    };
    eprintln!("slung-hil {name}: not built yet (issue {issue})");
    ExitCode::FAILURE
}
