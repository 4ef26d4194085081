//! `slung-hil diagnose` on the command line: progress on stderr, the JSON to a file or stdout,
//! the markdown report and its plots into a directory.

use std::io::Write;
use std::path::Path;

use anyhow::Context;

use super::{Inputs, diagnose, plots, report};

pub fn run(inputs: &Inputs, json: Option<&Path>, report_dir: Option<&Path>) -> anyhow::Result<()> {
    let bar = indicatif::ProgressBar::new_spinner();
    bar.enable_steady_tick(std::time::Duration::from_millis(200));
    let d = diagnose(inputs, |step| bar.set_message(step.to_string()))?;
    bar.finish_and_clear();
    let text = serde_json::to_string_pretty(&d)?;
    match json {
        Some(path) => std::fs::write(path, &text).with_context(|| format!("--json {}", path.display()))?,
        None => writeln!(std::io::stdout().lock(), "{text}")?,
    }
    if let Some(dir) = report_dir {
        std::fs::create_dir_all(dir).with_context(|| format!("--report {}", dir.display()))?;
        // A report without its plots (no font here) still says everything in its tables.
        let drawn = plots::draw_all(&d, dir).unwrap_or_else(|e| {
            eprintln!("warning: --report {}: {e:#}", dir.display());
            Vec::new()
        });
        let path = dir.join("report.md");
        let text = report::markdown(&d) + &report::plots_section(&drawn);
        std::fs::write(&path, text).with_context(|| format!("writing {}", path.display()))?;
    }
    eprintln!(
        "held-out load position gap {:.3} m -> {:.3} m ({:.0} % shrink) with [{}]; noise floor {:.3} m; \
         learned catch-all: {:.3} m ({})",
        d.nominal.holdout_gap.load_pos_rms_m,
        d.final_.holdout_gap.load_pos_rms_m,
        100.0 * d.final_.shrink,
        d.selected.join(", "),
        d.noise_floor.load_pos_rms_m,
        d.catch_all.holdout_gap.load_pos_rms_m,
        if d.catch_all.generalises {
            "generalises"
        } else {
            "does not generalise"
        }
    );
    Ok(())
}
