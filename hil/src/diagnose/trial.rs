//! Diagnosis trials on flights `fly` logs in the full-order world: an effect hidden in the world,
//! two circles to fit on and a figure eight held out, and the tool's answer; and `slung-hil
//! sweep-diagnose`, the same trial over many seeds, which says how often the tool finds what was
//! hidden (or, with nothing hidden, how often it adds nothing).

use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::Context;
use serde::Serialize;

use super::{Diagnosis, Inputs, diagnose};
use crate::fly::{FlyOptions, FlySummary, fly};

/// The drones' and the load's position noise in a trial: a motion-capture lab's (the drones'
/// estimates fuse it).
pub const NOISE_M: f64 = 0.003;
/// Each trial flight's mission, seconds.
pub const MISSION_S: f64 = 20.0;
/// A chain this light weighs 2 g per cable (0.15 g per node, above the solver's lightest, 0.1 g).
pub const LIGHT_CHAIN_KG_M: f64 = 0.001;

/// A trial's scenario: `trajectory` in the full-order world (15-link chains) with `effects`
/// (lines of `[effects]`). Its chains are near massless unless `effects` says their density: the
/// world's default chain is a 10 g/m rope, which is the cable-mass effect itself, and the effects
/// of a trial are to be the ones it names.
pub fn scenario(trajectory: &str, effects: &str) -> String {
    let effects = if effects.contains("cable_linear_density_kg_m") {
        effects.to_string()
    } else {
        format!("{effects}\ncable_linear_density_kg_m = {LIGHT_CHAIN_KG_M}")
    };
    super::bench::scenario(trajectory, "chain", &effects, NOISE_M, MISSION_S)
}

/// Flies the scenario `text` with `seed` into `dir/name.ulg` (no truth); the log's path and the
/// flight's summary.
pub fn flown(dir: &Path, name: &str, text: &str, seed: u64) -> anyhow::Result<(PathBuf, FlySummary)> {
    let scenario = dir.join(format!("{name}.toml"));
    std::fs::write(&scenario, text).with_context(|| format!("writing {}", scenario.display()))?;
    let out = dir.join(format!("{name}.ulg"));
    let summary = fly(&FlyOptions {
        scenario,
        out: out.clone(),
        seed: Some(seed),
        with_truth: false,
    })?;
    anyhow::ensure!(summary.completed, "flight {name}: {:?}", summary.failures);
    Ok((out, summary))
}

/// Two circles (seeds `seed` and `seed + 1`) to fit on and a figure eight (`seed + 2`) held out,
/// all with `effects`, flown into `dir` and diagnosed.
pub fn trial(dir: &Path, name: &str, effects: &str, seed: u64) -> anyhow::Result<Diagnosis> {
    let circle = scenario("circle", effects);
    let figure8 = scenario("figure8", effects);
    let inputs = Inputs {
        train: vec![
            flown(dir, &format!("{name}_circle_a"), &circle, seed)?.0,
            flown(dir, &format!("{name}_circle_b"), &circle, seed + 1)?.0,
        ],
        holdout: vec![flown(dir, &format!("{name}_figure8"), &figure8, seed + 2)?.0],
        reference_sim: Vec::new(),
    };
    diagnose(&inputs, |_| {})
}

/// One seed's answer.
#[derive(Debug, Clone, Serialize)]
pub struct SweepRun {
    pub seed: u64,
    pub selected: Vec<&'static str>,
    pub top_ranked: &'static str,
    pub top_params: Option<serde_json::Map<String, serde_json::Value>>,
}

/// How often the tool found what a trial hid, over seeds.
#[derive(Debug, Clone, Serialize)]
pub struct Sweep {
    pub effects: String,
    pub expected: Vec<String>,
    pub seeds: usize,
    pub runs: Vec<SweepRun>,
    /// Fraction of seeds where every expected effect was selected.
    pub all_expected_selected: f64,
    /// Fraction of seeds where nothing was selected.
    pub nothing_selected: f64,
    pub wall_s: f64,
}

/// [`trial`] with `effects` for `seeds` seeds from `first_seed` (each trial takes three: seeds
/// step by 3), in `dir`; `expected` are the effects that should be selected. `progress` hears of
/// each seed as it is done.
pub fn sweep(
    dir: &Path,
    effects: &str,
    expected: &[String],
    first_seed: u64,
    seeds: usize,
    mut progress: impl FnMut(&SweepRun),
) -> anyhow::Result<Sweep> {
    for name in expected {
        anyhow::ensure!(
            super::effects::by_name(name).is_some(),
            "--expect {name}: not an effect (the effects: {})",
            super::effects::EFFECTS.map(|e| e.name).join(", ")
        );
    }
    let started = Instant::now();
    let mut runs = Vec::with_capacity(seeds);
    for k in 0..seeds as u64 {
        let seed = first_seed + 3 * k;
        let d = trial(dir, &format!("seed{seed}"), effects, seed).with_context(|| format!("seed {seed}"))?;
        let top = d.effects.first().context("no candidate effects")?;
        let run = SweepRun {
            seed,
            selected: d.selected.clone(),
            top_ranked: top.name,
            top_params: top.params.clone(),
        };
        progress(&run);
        runs.push(run);
    }
    let fraction =
        |hit: &dyn Fn(&SweepRun) -> bool| runs.iter().filter(|r| hit(r)).count() as f64 / seeds.max(1) as f64;
    let all_expected_selected = fraction(&|r| expected.iter().all(|e| r.selected.contains(&e.as_str())));
    let nothing_selected = fraction(&|r| r.selected.is_empty());
    Ok(Sweep {
        effects: effects.to_string(),
        expected: expected.to_vec(),
        seeds,
        runs,
        all_expected_selected,
        nothing_selected,
        wall_s: started.elapsed().as_secs_f64(),
    })
}
