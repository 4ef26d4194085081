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
        /// Run only the cases whose name contains TEXT (e.g. "taut, 1 kHz").
        #[arg(long, value_name = "TEXT")]
        case: Option<String>,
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
        Command::Bench { json, case } => bench(json, case.as_deref()),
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
        print_line(&serde_json::json!({ "cases": cases }).to_string());
    } else {
        for c in &cases {
            let line = format!(
                "{:<26} sim {:>6.1} s  wall {:>7.3} s  cpu {:>5.1} % of a core  {:>7.1}x real time",
                c.name,
                c.sim_s,
                c.wall_s,
                100.0 * c.cpu_fraction,
                c.realtime_factor
            );
            if !print_line(&line) {
                break;
            }
        }
    }
    ExitCode::SUCCESS
}

/// `slung-sim bench [--json] [--case TEXT]`: DESIGN.md §6, `{"cases":[{"name","cable","links",
/// "drones","dt_s","sim_s","wall_s","realtime_factor"}]}`.
fn bench(json: bool, only: Option<&str>) -> ExitCode {
    use slung_host_sim::world::bench;
    let specs: Vec<_> = bench::default_cases()
        .into_iter()
        .filter(|s| only.is_none_or(|text| s.name.contains(text)))
        .collect();
    if specs.is_empty() {
        let names: Vec<_> = bench::default_cases().into_iter().map(|s| s.name).collect();
        eprintln!(
            "slung-sim bench: --case {:?} matches no case; the cases are: {}",
            only.unwrap_or_default(),
            names.join("; ")
        );
        return ExitCode::FAILURE;
    }
    let mut cases = Vec::new();
    for spec in specs {
        match bench::run_case(&spec) {
            Ok(c) => {
                if !json {
                    let line = format!(
                        "{:<34} dt {:.4} s  sim {:>6.1} s  wall {:>7.3} s  {:>8.0}x real time",
                        c.name, c.dt_s, c.sim_s, c.wall_s, c.realtime_factor
                    );
                    if !print_line(&line) {
                        return ExitCode::SUCCESS;
                    }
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
        print_line(&serde_json::json!({ "cases": cases }).to_string());
    }
    ExitCode::SUCCESS
}

/// Prints a line to stdout; false once the reader has gone (`| head`), which is no error.
fn print_line(line: &str) -> bool {
    use std::io::Write;
    writeln!(std::io::stdout().lock(), "{line}").is_ok()
}
