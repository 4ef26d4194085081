//! slungd: one drone's daemon, a thin shell around the portable core.
use std::path::PathBuf;
use std::process::ExitCode;

use clap::Parser;

/// The slung daemon for one drone: MAVLink to its Pixhawk, Zenoh to its peers.
#[derive(Parser, Debug)]
#[command(name = "slungd", version, about)]
struct Args {
    /// Run the daemon with this TOML configuration.
    #[arg(long, value_name = "FILE", conflicts_with = "check_config")]
    config: Option<PathBuf>,
    /// Validate this TOML configuration and exit.
    #[arg(long, value_name = "FILE")]
    check_config: Option<PathBuf>,
}

fn main() -> ExitCode {
    let args = Args::parse();
    let what = match (&args.config, &args.check_config) {
        (_, Some(path)) => format!("--check-config {}", path.display()),
        (Some(path), None) => format!("--config {}", path.display()),
        (None, None) => {
            eprintln!("slungd: give --config FILE or --check-config FILE (see --help)");
            return ExitCode::from(2);
        }
    };
    eprintln!("slungd {what}: the daemon is not built yet (issue 7)");
    ExitCode::FAILURE
}
