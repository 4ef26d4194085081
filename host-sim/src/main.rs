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
        /// MAVLink 2 signing key (64 hex digits): then only signed messages are accepted.
        #[arg(long, value_name = "HEX")]
        signing_key: Option<String>,
        /// Send each drone's marker observations (CDR MarkerObservation) to 127.0.0.1:PORT+i-1.
        #[arg(long, value_name = "PORT")]
        camera_udp: Option<u16>,
    },
    /// Benchmark the emulated autopilots: CPU for 8 vehicles in real time, lockstep speed for 3.
    ServeBench {
        #[arg(long)]
        json: bool,
    },
    /// Benchmark the physics world.
    Bench {
        #[arg(long)]
        json: bool,
    },
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    match cli.command {
        Command::Serve {
            drones,
            pty_dir,
            udp,
            world,
            lockstep,
            signing_key,
            camera_udp,
        } => {
            let opts = slung_host_sim::serve::ServeOptions {
                drones,
                pty_dir,
                udp,
                world,
                lockstep,
                signing_key,
                camera_udp,
            };
            match slung_host_sim::serve::serve(&opts) {
                Ok(()) => ExitCode::SUCCESS,
                Err(e) => {
                    eprintln!("slung-sim serve: {e:#}");
                    ExitCode::FAILURE
                }
            }
        }
        Command::ServeBench { json } => serve_bench(json),
        Command::Bench { json } => bench(json),
    }
}

/// `slung-sim serve-bench [--json]`: `{"cases":[{"name","drones","lockstep","sim_s","wall_s","cpu_s",
/// "cpu_fraction","realtime_factor"}]}`.
fn serve_bench(json: bool) -> ExitCode {
    use slung_host_sim::serve::{bench_lockstep, bench_realtime};
    let cases = match (bench_realtime(8, 10.0), bench_lockstep(3, 60.0)) {
        (Ok(a), Ok(b)) => vec![a, b],
        (Err(e), _) | (_, Err(e)) => {
            eprintln!("slung-sim serve-bench: {e:#}");
            return ExitCode::FAILURE;
        }
    };
    if json {
        println!("{}", serde_json::json!({ "cases": cases }));
    } else {
        for c in &cases {
            println!(
                "{:<26} sim {:>6.1} s  wall {:>7.3} s  cpu {:>5.1} % of a core  {:>7.1}x real time",
                c.name,
                c.sim_s,
                c.wall_s,
                100.0 * c.cpu_fraction,
                c.realtime_factor
            );
        }
    }
    ExitCode::SUCCESS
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
