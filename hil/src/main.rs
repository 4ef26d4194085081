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

#[derive(clap::ValueEnum, Debug, Clone, Copy, PartialEq)]
enum AutopilotArg {
    Emulated,
    Px4Sitl,
}

#[derive(Subcommand, Debug)]
enum Command {
    /// The 3-drone mission against emulated Pixhawks over pseudo-terminals.
    Demo {
        #[arg(long, default_value_t = 3)]
        drones: u8,
        #[arg(long, value_name = "DIR", default_value = "demo-out")]
        out: PathBuf,
        /// What flies the drones: host-sim's emulated Pixhawks, or real PX4 v1.15.4 SITL processes
        /// with the world as their simulator.
        #[arg(long, value_enum, default_value_t = AutopilotArg::Emulated)]
        autopilot: AutopilotArg,
        /// With px4-sitl: a PX4 SITL runtime (bin/px4 and etc/); default: the prebuilt one in
        /// ../shared/px4.
        #[arg(long, value_name = "DIR")]
        px4: Option<PathBuf>,
        /// With px4-sitl: simulated seconds per wall second at most (PX4 runs in lockstep).
        #[arg(long, value_name = "X", default_value_t = 1.0)]
        speed_factor: f64,
        /// Inject a fault: KIND:DRONE@PHASE+DELAYs[:DURATIONs], e.g. cut-link:1@mission+3s:2s.
        #[arg(long, hide = true, value_name = "FAULT")]
        fault: Vec<slung_hil::demo::fault::Fault>,
        /// Tensioning and lowering rate (the design's 0.05 m/s by default; tests fly faster).
        #[arg(long, hide = true, value_name = "M_S")]
        tension_rate: Option<f64>,
        /// Laps of the circle.
        #[arg(long, hide = true, value_name = "N")]
        laps: Option<f64>,
        /// Circle speed, m/s.
        #[arg(long, hide = true, value_name = "M_S")]
        speed: Option<f64>,
        /// Give up after this many seconds.
        #[arg(long, hide = true, value_name = "S", default_value_t = 240.0)]
        timeout: f64,
    },
    /// Run one drone's daemon (what slungd runs); the demo re-executes itself with this.
    #[command(hide = true)]
    Daemon {
        #[arg(long, value_name = "FILE")]
        config: PathBuf,
    },
    /// A lockstep closed-loop flight of one scenario, written as a ULog.
    Fly {
        #[arg(long, value_name = "FILE")]
        scenario: PathBuf,
        #[arg(long, value_name = "LOG.ulg")]
        out: PathBuf,
        /// Replaces the scenario's [sim] seed.
        #[arg(long)]
        seed: Option<u64>,
        /// Also log the world's exact states and the scenario (its effects).
        #[arg(long)]
        with_truth: bool,
    },
    /// Replay a .ulg, .tlog or musls .txt log through the firmware core.
    Replay {
        log: PathBuf,
        #[arg(long)]
        json: bool,
        /// Also write one CSV per topic instance into DIR (pyulog's ulog2csv layout).
        #[arg(long, value_name = "DIR")]
        csv: Option<PathBuf>,
        /// Also write one PNG per topic instance into DIR (its fields over time).
        #[arg(long, value_name = "DIR")]
        plots: Option<PathBuf>,
        /// Feed the core at the pace the log was flown, not as fast as possible.
        #[arg(long)]
        realtime: bool,
    },
    /// Read throughput of the log readers, one JSON line per file (best of --repeat reads).
    BenchRead {
        #[arg(required = true)]
        files: Vec<PathBuf>,
        #[arg(long, default_value_t = 5)]
        repeat: usize,
    },
    /// Time of the gap diagnosis on three 3-drone logs `fly` writes (about --log-s each), as JSON.
    BenchDiagnose {
        #[arg(long, default_value_t = 300.0)]
        log_s: f64,
        /// Keep the logs here (default: a temporary directory).
        #[arg(long, value_name = "DIR")]
        dir: Option<PathBuf>,
    },
    /// How often the gap diagnosis finds an effect hidden in `fly` logs, over seeds: per seed, two
    /// circles to fit on and a figure eight held out (15-link chains, 3 mm noise), as JSON.
    SweepDiagnose {
        /// What the world adds: `[effects]` lines, separated by ';' (none: clean flights).
        #[arg(long, default_value = "")]
        effects: String,
        /// The effects that should be selected, comma-separated.
        #[arg(long, value_delimiter = ',')]
        expect: Vec<String>,
        #[arg(long, default_value_t = 20)]
        seeds: usize,
        #[arg(long, default_value_t = 1)]
        first_seed: u64,
        /// Keep the logs here (default: a temporary directory).
        #[arg(long, value_name = "DIR")]
        dir: Option<PathBuf>,
    },
    /// Our world drives a real Pixhawk in PX4's HITL mode (SYS_HITL = 1) over its USB.
    Bridge {
        /// The Pixhawk's USB serial device, e.g. /dev/ttyACM0.
        #[arg(long, value_name = "DEV")]
        serial: PathBuf,
        #[arg(long, default_value_t = 921_600)]
        baud: u32,
        /// Which of the world's drones the Pixhawk flies.
        #[arg(long, default_value_t = 1)]
        drone: u8,
        /// The world (a scenario file); default: one X500 with a 0.2 kg load.
        #[arg(long, value_name = "FILE")]
        scenario: Option<PathBuf>,
        /// Where the Pixhawk's telemetry goes (QGroundControl), whole MAVLink frames both ways.
        #[arg(long, value_name = "udpout:IP:PORT", default_value = "udpout:127.0.0.1:14550")]
        forward: String,
        /// Stop after this many simulated seconds (default: run until Ctrl-C).
        #[arg(long, value_name = "S")]
        duration: Option<f64>,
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
        /// Another simulator's runs of the same missions (musls `sim_*.txt`), compared beside ours.
        #[arg(long, num_args = 1..)]
        reference_sim: Vec<PathBuf>,
    },
}

/// Where `replay` exports to, besides its summary.
struct Exports<'a> {
    csv: Option<&'a std::path::Path>,
    plots: Option<&'a std::path::Path>,
}

fn replay(log: &std::path::Path, json: bool, exports: Exports, realtime: bool) -> anyhow::Result<()> {
    use std::io::Write;
    let summary = slung_hil::replay::replay(log, realtime)?;
    if let Some(dir) = exports.csv {
        let files = slung_hil::replay::export_csv(log, dir)?;
        eprintln!("slung-hil replay: {} CSV files in {}", files.len(), dir.display());
    }
    if let Some(dir) = exports.plots {
        let files = slung_hil::replay::export_plots(log, dir)?;
        eprintln!("slung-hil replay: {} plots in {}", files.len(), dir.display());
    }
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
        if let Some(e) = &summary.estimator {
            writeln!(
                out,
                "estimator against the log's truth: {:.3} m, {:.2} deg RMS over {} estimates",
                e.pos_rms_m, e.att_rms_deg, e.samples
            )?;
        }
        if let Some(steps) = summary.differences.core_steps {
            writeln!(out, "core re-run over {steps} steps (replayed/logged, identical):")?;
            for (topic, c) in &summary.differences.channels {
                let verdict = match c.first_mismatch_us {
                    None => "identical".to_string(),
                    Some(t) => format!("first mismatch at {t} us"),
                };
                writeln!(
                    out,
                    "  {topic:<40} {:>8}/{:<8} {:>8}  {verdict}",
                    c.replayed, c.logged, c.identical
                )?;
            }
        }
    }
    Ok(())
}

/// `slung-hil daemon --config FILE`: slungd's `run`, in a process the demo started.
fn daemon(config: &std::path::Path) -> ExitCode {
    if let Some((name, value)) = slung_firmware::daemon::bus::zenoh_runtime_env() {
        // SAFETY: main has only parsed its arguments: no other thread exists to read the environment.
        unsafe { std::env::set_var(name, value) };
    }
    // The demo's daemons must not outlive it, whatever kills it.
    let _ = nix::sys::prctl::set_pdeathsig(nix::sys::signal::Signal::SIGTERM);
    if nix::unistd::getppid() == nix::unistd::Pid::from_raw(1) {
        eprintln!("slung-hil daemon: the demo that started this daemon is gone");
        return ExitCode::FAILURE;
    }
    match slung_firmware::daemon::run_file(config) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("slung-hil daemon: {e:#}");
            ExitCode::FAILURE
        }
    }
}

/// Runs `job` on a directory (`dir`, else a temporary one removed when done) and prints the JSON
/// it returns; `command` names the subcommand in an error.
fn json_in_dir(
    command: &str,
    dir: Option<PathBuf>,
    job: impl FnOnce(&std::path::Path) -> anyhow::Result<String>,
) -> ExitCode {
    let result = (|| -> anyhow::Result<String> {
        use anyhow::Context;
        let temp;
        let dir = match dir {
            Some(dir) => dir,
            None => {
                temp = tempfile::tempdir()?;
                temp.path().to_path_buf()
            }
        };
        std::fs::create_dir_all(&dir).with_context(|| format!("--dir {}", dir.display()))?;
        job(&dir)
    })();
    match result {
        Ok(json) => {
            println!("{json}");
            ExitCode::SUCCESS
        }
        Err(e) => {
            eprintln!("slung-hil {command}: {e:#}");
            ExitCode::FAILURE
        }
    }
}

/// `slung-hil bridge`: runs until Ctrl-C (or `--duration`), one JSON status line a second.
fn bridge(
    serial: PathBuf,
    baud: u32,
    drone: u8,
    scenario: Option<PathBuf>,
    forward: &str,
    duration_s: Option<f64>,
) -> ExitCode {
    let forward = match slung_hil::bridge::parse_forward(forward) {
        Ok(f) => f,
        Err(e) => {
            eprintln!("slung-hil bridge: {e:#}");
            return ExitCode::FAILURE;
        }
    };
    let stop = std::sync::Arc::new(std::sync::atomic::AtomicBool::new(false));
    for signal in [signal_hook::consts::SIGINT, signal_hook::consts::SIGTERM] {
        let _ = signal_hook::flag::register(signal, std::sync::Arc::clone(&stop));
    }
    let opts = slung_hil::bridge::BridgeOptions {
        serial,
        baud,
        drone,
        scenario,
        forward: Some(forward),
        duration_s,
    };
    eprintln!(
        "slung-hil bridge: driving the Pixhawk on {} (drone {drone}), its telemetry to {forward}",
        opts.serial.display()
    );
    let stopped = || stop.load(std::sync::atomic::Ordering::Relaxed);
    let result = slung_hil::bridge::run(&opts, &stopped, |s| {
        println!("{}", serde_json::to_string(s).expect("a status serializes"));
    });
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("slung-hil bridge: {e:#}");
            ExitCode::FAILURE
        }
    }
}

/// A reader that closed the pipe (`| head`) is not an error.
fn broken_pipe(e: &anyhow::Error) -> bool {
    e.downcast_ref::<std::io::Error>()
        .is_some_and(|e| e.kind() == std::io::ErrorKind::BrokenPipe)
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    match cli.command {
        Command::Replay {
            log,
            json,
            csv,
            plots,
            realtime,
        } => {
            let exports = Exports {
                csv: csv.as_deref(),
                plots: plots.as_deref(),
            };
            match replay(&log, json, exports, realtime) {
                Ok(()) => ExitCode::SUCCESS,
                Err(e) if broken_pipe(&e) => ExitCode::SUCCESS,
                Err(e) => {
                    eprintln!("slung-hil replay: {e}");
                    ExitCode::FAILURE
                }
            }
        }
        Command::Demo {
            drones,
            out,
            autopilot,
            px4,
            speed_factor,
            fault,
            tension_rate,
            laps,
            speed,
            timeout,
        } => {
            let mut opts = slung_hil::demo::DemoOptions::new(drones, out);
            if px4.is_some() && autopilot != AutopilotArg::Px4Sitl {
                eprintln!("slung-hil demo: --px4 goes with --autopilot px4-sitl");
                return ExitCode::FAILURE;
            }
            if !(speed_factor.is_finite() && (0.1..=20.0).contains(&speed_factor)) {
                eprintln!("slung-hil demo: --speed-factor {speed_factor}: must be between 0.1 and 20");
                return ExitCode::FAILURE;
            }
            if autopilot == AutopilotArg::Px4Sitl {
                opts.autopilot = slung_hil::demo::AutopilotKind::Px4Sitl(slung_hil::demo::px4::Px4Options {
                    dir: px4,
                    speed: speed_factor,
                });
            }
            opts.faults = fault;
            opts.timeout_s = timeout;
            if let Some(rate) = tension_rate {
                opts.plan.tension_rate_m_s = rate;
            }
            if let Some(laps) = laps {
                opts.plan.laps = laps;
            }
            if let Some(speed) = speed {
                opts.plan.circle_speed_m_s = speed;
            }
            match slung_hil::demo::run(&opts) {
                Ok(true) => ExitCode::SUCCESS,
                Ok(false) => ExitCode::FAILURE,
                Err(e) => {
                    eprintln!("slung-hil demo: {e:#}");
                    ExitCode::FAILURE
                }
            }
        }
        Command::Daemon { config } => daemon(&config),
        Command::BenchRead { files, repeat } => {
            use std::io::Write;
            for file in &files {
                let line = slung_hil::replay::bench::read_throughput(file, repeat)
                    .and_then(|r| Ok(serde_json::to_string(&r)?))
                    .and_then(|json| Ok(writeln!(std::io::stdout(), "{json}")?));
                match line {
                    Ok(()) => {}
                    Err(e) if broken_pipe(&e) => return ExitCode::SUCCESS,
                    Err(e) => {
                        eprintln!("slung-hil bench-read: {e}");
                        return ExitCode::FAILURE;
                    }
                }
            }
            ExitCode::SUCCESS
        }
        Command::BenchDiagnose { log_s, dir } => json_in_dir("bench-diagnose", dir, |dir| {
            Ok(serde_json::to_string(&slung_hil::diagnose::bench::run(dir, log_s)?)?)
        }),
        Command::SweepDiagnose {
            effects,
            expect,
            seeds,
            first_seed,
            dir,
        } => json_in_dir("sweep-diagnose", dir, |dir| {
            let effects = effects.replace(';', "\n");
            let sweep = slung_hil::diagnose::trial::sweep(dir, &effects, &expect, first_seed, seeds, |run| {
                eprintln!("seed {}: selected [{}]", run.seed, run.selected.join(", "));
            })?;
            Ok(serde_json::to_string(&sweep)?)
        }),
        Command::Fly {
            scenario,
            out,
            seed,
            with_truth,
        } => {
            let opts = slung_hil::fly::FlyOptions {
                scenario,
                out,
                seed,
                with_truth,
            };
            match slung_hil::fly::fly(&opts) {
                Ok(summary) => {
                    println!(
                        "{}",
                        serde_json::to_string_pretty(&summary).expect("a summary serializes")
                    );
                    if summary.completed {
                        ExitCode::SUCCESS
                    } else {
                        ExitCode::FAILURE
                    }
                }
                Err(e) => {
                    eprintln!("slung-hil fly: {e:#}");
                    ExitCode::FAILURE
                }
            }
        }
        Command::Bridge {
            serial,
            baud,
            drone,
            scenario,
            forward,
            duration,
        } => bridge(serial, baud, drone, scenario, &forward, duration),
        Command::Diagnose {
            train,
            holdout,
            json,
            report,
            reference_sim,
        } => {
            let inputs = slung_hil::diagnose::Inputs {
                train,
                holdout,
                reference_sim,
            };
            match slung_hil::diagnose::cli::run(&inputs, json.as_deref(), report.as_deref()) {
                Ok(()) => ExitCode::SUCCESS,
                Err(e) => {
                    eprintln!("slung-hil diagnose: {e:#}");
                    ExitCode::FAILURE
                }
            }
        }
    }
}
