//! slung-sim: emulated Pixhawks over pseudo-terminals or UDP, and the world benchmark.
use std::path::PathBuf;
use std::process::ExitCode;

use clap::{Parser, Subcommand};

#[derive(Parser, Debug)]
#[command(
    name = "slung-sim",
    version,
    about = "Emulated PX4 Pixhawks and the physics of drones, cables and load"
)]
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
        Command::Bench { json } => return bench(json),
    };
    eprintln!("slung-sim {name}: not built yet (issue {issue})");
    ExitCode::FAILURE
}

/// `slung-sim bench [--json]`: DESIGN.md §6, `{"cases":[{"name","cable","links","drones","dt_s",
/// "sim_s","wall_s","realtime_factor"}]}`.
fn bench(json: bool) -> ExitCode {
    use slung_host_sim::world::bench;
    let mut cases = Vec::new();
    for spec in bench::default_cases() {
        match bench::run_case(&spec) {
            Ok(c) => {
                if !json {
                    println!(
                        "{:<34} dt {:.4} s  sim {:>6.1} s  wall {:>7.3} s  {:>8.0}x real time",
                        c.name, c.dt_s, c.sim_s, c.wall_s, c.realtime_factor
                    );
                }
                cases.push(c);
            }
            Err(e) => {
                eprintln!("slung-sim bench: {e:#}");
                return ExitCode::FAILURE;
            }
        }
    }
    if json {
        println!("{}", serde_json::json!({ "cases": cases }));
    }
    ExitCode::SUCCESS
}
