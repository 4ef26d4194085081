//! slung-sim: emulated Pixhawks over pseudo-terminals or UDP, and the world benchmark.
use std::path::PathBuf;
use std::process::ExitCode;

use clap::{Parser, Subcommand};

#[derive(Parser, Debug)]
#[command(name = "slung-sim", version, about = "Emulated PX4 Pixhawks and the physics of drones, cables and load")]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand, Debug)]
enum Command {
    /// Serve N emulated autopilots over pseudo-terminals or UDP.
    Serve {
        #[arg(long, default_value_t = 3)]
        drones: u8,
        #[arg(long, value_name = "DIR", conflicts_with = "udp")]
        pty_dir: Option<PathBuf>,
        #[arg(long, value_name = "PORT")]
        udp: Option<u16>,
        #[arg(long, value_name = "FILE")]
        world: Option<PathBuf>,
        #[arg(long)]
        lockstep: bool,
    },
    /// Benchmark the physics world.
    Bench {
        #[arg(long)]
        json: bool,
    },
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    let (name, issue) = match cli.command {
        Command::Serve { .. } => ("serve", 4),
        Command::Bench { .. } => ("bench", 3),
    };
    eprintln!("slung-sim {name}: not built yet (issue {issue})");
    ExitCode::FAILURE
}
