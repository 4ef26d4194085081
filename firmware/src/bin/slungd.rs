//! slungd: one drone's daemon, a thin shell around the portable core.
use std::path::PathBuf;
use std::process::ExitCode;

use clap::Parser;
use slung_firmware::daemon::{self, DaemonConfig};

/// The slung daemon for one drone: MAVLink to its Pixhawk, Zenoh to its peers.
#[derive(Parser, Debug)]
#[command(name = "slungd", version, about)]
struct Args {
    /// Run the daemon with this TOML configuration.
    #[arg(
        long,
        value_name = "FILE",
        conflicts_with = "check_config",
        required_unless_present = "check_config"
    )]
    config: Option<PathBuf>,
    /// Validate this TOML configuration and exit.
    #[arg(long, value_name = "FILE")]
    check_config: Option<PathBuf>,
}

fn main() -> ExitCode {
    if let Some((name, value)) = daemon::bus::zenoh_runtime_env() {
        // SAFETY: the first thing main does: no other thread exists to read the environment.
        unsafe { std::env::set_var(name, value) };
    }
    let args = Args::parse();
    if let Some(path) = args.check_config {
        return match DaemonConfig::from_file(&path) {
            Ok(_) => {
                println!("{}: ok", path.display());
                ExitCode::SUCCESS
            }
            Err(e) => {
                eprintln!("{e}");
                ExitCode::FAILURE
            }
        };
    }
    let Some(path) = args.config else {
        // clap enforces --config or --check-config.
        return ExitCode::from(2);
    };
    match daemon::run_file(&path) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("slungd: {e:#}");
            ExitCode::FAILURE
        }
    }
}
