//! `slung-hil diagnose`: the sim-to-real gap diagnosis of DESIGN.md §5.
//!
//! 1. Where: the nominal model replays each flight from its logged drone motion, restarting from the
//!    logged load state every few seconds; the residual is broken down by channel, phase, regime
//!    and frequency ([`breakdown`]).
//! 2. Which effect: each candidate ([`effects::EFFECTS`]) is fitted on the training flights
//!    ([`fit`]) and scored on the held-out ones; effects are selected greedily while the held-out
//!    gain is significant (a paired test over restart windows, and larger than the noise floor).
//! 3. How far: the held-out gap before and after.
//!
//! The tool reads only what a log holds; it never sees the parameters of whatever made the data.

pub mod bench;
pub mod breakdown;
pub mod cli;
pub mod effects;
pub mod evaluate;
pub mod fit;
pub mod flight;
pub mod learned;
pub mod model;
pub mod plots;
pub mod reference;
pub mod report;
pub mod smoothing;
pub mod thrust;
pub mod trial;

use std::path::PathBuf;

use anyhow::Context;
use serde::Serialize;

use effects::{EFFECTS, Effect};
use evaluate::{Gap, Replay, Replayed, Residuals, residuals};
use flight::Flight;
use model::Params;

/// Most effects selected (DESIGN.md §5, issue 9).
pub const MAX_SELECTED: usize = 3;
/// A held-out gain is significant when the paired t statistic over windows exceeds this...
const T_CRITICAL: f64 = 2.0;
/// ...and the position gap shrinks by more than this fraction of the noise floor...
const MIN_GAIN_OF_NOISE_FLOOR: f64 = 0.1;
/// ...and by more than a millimetre: below that no effect is worth a user's attention, and on
/// noise-free data the floor alone would let any fit to round-off through. (Or the drones' force
/// residual shrinks by that fraction of its floor and by more than this.)
const MIN_GAIN_M: f64 = 1e-3;
const MIN_GAIN_N: f64 = 0.01;

/// What the diagnosis was given.
#[derive(Debug, Clone, Default)]
pub struct Inputs {
    pub train: Vec<PathBuf>,
    pub holdout: Vec<PathBuf>,
    /// Simulated runs of the same missions by another simulator, compared with the held-out flights.
    pub reference_sim: Vec<PathBuf>,
}

#[derive(Debug, Clone, Serialize)]
pub struct GapReport {
    pub holdout_gap: Gap,
    pub train_gap: Gap,
}

#[derive(Debug, Clone, Serialize)]
pub struct EffectReport {
    pub name: &'static str,
    /// Fitted values by parameter name; null where the effect cannot be identified from these logs.
    pub params: Option<serde_json::Map<String, serde_json::Value>>,
    pub holdout_gap: Gap,
    /// Fraction of the nominal held-out position gap removed.
    pub holdout_shrink: f64,
    pub holdout_shrink_att: f64,
    /// The same for the drones' force residual, where it is scored, across their thrust...
    pub holdout_shrink_force: Option<f64>,
    /// ... and along it.
    pub holdout_shrink_thrust: Option<f64>,
    /// The same for the fit's cost (all channels, weighted): what the effects are ranked by.
    pub holdout_shrink_cost: f64,
    pub significant: bool,
    /// Paired t statistic of the per-window cost reduction on the held-out flights.
    pub t_stat: f64,
    pub identifiable: bool,
    pub note: Option<&'static str>,
}

#[derive(Debug, Clone, Serialize)]
pub struct FinalReport {
    pub holdout_gap: Gap,
    pub shrink: f64,
    pub shrink_att: f64,
    pub shrink_force: Option<f64>,
    pub shrink_thrust: Option<f64>,
    pub params: serde_json::Map<String, serde_json::Value>,
}

#[derive(Debug, Clone, Serialize)]
pub struct NoiseFloor {
    pub load_pos_rms_m: f64,
    pub load_att_rms_deg: f64,
    /// Where the drones' force balance is scored: across their thrust...
    pub drone_force_rms_n: Option<f64>,
    /// ... and along it.
    pub drone_thrust_rms_n: Option<f64>,
    /// Per-axis position noise of the load's measurement the floor is built from (mean over the
    /// held-out flights).
    pub position_sigma_m: f64,
    /// The same for the drones' measured positions (mean over drones and flights).
    pub drone_position_sigma_m: f64,
}

/// The catch-all learned term ([`learned`]), trained on the training flights on top of the
/// selected effects and scored on the held-out ones.
#[derive(Debug, Clone, Serialize)]
pub struct CatchAllReport {
    pub network: String,
    pub trained_weights: usize,
    pub train_cost_before: f64,
    pub train_cost_after: f64,
    /// Training steps tried (the geometric fit, then each step in the replay loop) and the one the
    /// validation windows kept (0: none, the term stays zero).
    pub steps: usize,
    pub kept_step: usize,
    /// Replays of the training flights the training took.
    pub replays: usize,
    /// The held-out gap no named effect explains: the gap with the selected effects.
    pub unexplained_residual: Gap,
    /// The held-out gap with the learned term added.
    pub holdout_gap: Gap,
    /// Fractions of the unexplained residual the learned term removes on the held-out flights.
    pub holdout_shrink: f64,
    pub holdout_shrink_force: Option<f64>,
    pub holdout_shrink_thrust: Option<f64>,
    pub holdout_shrink_cost: f64,
    pub t_stat: f64,
    /// Whether it generalises to the held-out flights by the rule effects are selected by.
    pub generalises: bool,
}

/// The whole diagnosis (the contract's JSON).
#[derive(Debug, Clone, Serialize)]
pub struct Diagnosis {
    pub train: Vec<String>,
    pub holdout: Vec<String>,
    pub window_s: f64,
    pub nominal: GapReport,
    #[serde(rename = "where")]
    pub where_: Vec<breakdown::Share>,
    pub regimes: Vec<breakdown::RegimeBin>,
    pub frequency: Vec<breakdown::Band>,
    pub effects: Vec<EffectReport>,
    pub selected: Vec<&'static str>,
    #[serde(rename = "final")]
    pub final_: FinalReport,
    pub noise_floor: NoiseFloor,
    pub catch_all: CatchAllReport,
    pub reference_sim: Vec<reference::Comparison>,
    /// Residuals kept for the report's plots (not serialised).
    #[serde(skip)]
    pub plot_data: report::PlotData,
}

fn load(paths: &[PathBuf], what: &str) -> anyhow::Result<Vec<Flight>> {
    paths
        .iter()
        .map(|path| {
            let flight = if path.extension().is_some_and(|e| e == "ulg") {
                let log = slung_proto::ulog::file::UlogFile::open(path)
                    .with_context(|| format!("{what} log {}", path.display()))?;
                Flight::from_ulog(&log, path.display().to_string())?
            } else {
                let log = crate::logs::musls::read(path).with_context(|| format!("{what} log"))?;
                Flight::from_musls(&log)
            };
            if flight.len() < 10 {
                anyhow::bail!("{what} log {}: only {} samples", path.display(), flight.len());
            }
            Ok(flight)
        })
        .collect()
}

/// The nominal model: the rig the logs say their drones were configured with (all the same), or
/// the musls rig for logs that do not say.
fn nominal_rig<'a>(flights: impl Iterator<Item = &'a Flight>) -> anyhow::Result<Params> {
    let mut rig: Option<(&str, Params)> = None;
    let mut unsaid: Option<&str> = None;
    for f in flights {
        match (&f.nominal, &rig) {
            (None, _) => unsaid = unsaid.or(Some(&f.name)),
            (Some(p), None) => rig = Some((&f.name, p.clone())),
            (Some(p), Some((first, q))) if p != q => {
                anyhow::bail!(
                    "{} and {first} were flown with different rigs: diagnose them apart",
                    f.name
                )
            }
            _ => {}
        }
    }
    match (rig, unsaid) {
        (Some((said, _)), Some(other)) => {
            anyhow::bail!("{said} says its rig and {other} does not: diagnose them apart")
        }
        (Some((_, p)), None) => Ok(p),
        (None, _) => Ok(Params::musls_rig()),
    }
}

fn shrink(before: f64, after: f64) -> f64 {
    if before > 0.0 { 1.0 - after / before } else { 0.0 }
}

/// Whether a channel's gap falls from `before` to `after` by more than a fraction of its noise
/// floor and more than `minimum`.
fn gains(before: f64, after: f64, floor: f64, minimum: f64) -> bool {
    before - after > minimum.max(MIN_GAIN_OF_NOISE_FLOOR * floor)
}

/// The selection rule: the paired t statistic `t` over the held-out windows is significant and the
/// position gap, or one of the drones' force gaps (across or along their thrust), falls from
/// `before` to `after` by more than the floor allows.
fn significant_gain(t: f64, before: &Gap, after: &Gap, floor: &NoiseFloor) -> bool {
    let position = gains(
        before.load_pos_rms_m,
        after.load_pos_rms_m,
        floor.load_pos_rms_m,
        MIN_GAIN_M,
    );
    let force = |before: Option<f64>, after: Option<f64>, floor: Option<f64>| match (before, after, floor) {
        (Some(before), Some(after), Some(floor)) => gains(before, after, floor, MIN_GAIN_N),
        _ => false,
    };
    let across = force(
        before.drone_force_rms_n,
        after.drone_force_rms_n,
        floor.drone_force_rms_n,
    );
    let along = force(
        before.drone_thrust_rms_n,
        after.drone_thrust_rms_n,
        floor.drone_thrust_rms_n,
    );
    t > T_CRITICAL && (position || across || along)
}

fn force_shrink(before: &Gap, after: &Gap) -> Option<f64> {
    Some(shrink(before.drone_force_rms_n?, after.drone_force_rms_n?))
}

fn thrust_shrink(before: &Gap, after: &Gap) -> Option<f64> {
    Some(shrink(before.drone_thrust_rms_n?, after.drone_thrust_rms_n?))
}

/// Paired t statistic of `before - after` over windows.
fn paired_t(before: &[f64], after: &[f64]) -> f64 {
    let d: Vec<f64> = before.iter().zip(after).map(|(b, a)| b - a).collect();
    let n = d.len() as f64;
    if d.len() < 2 {
        return 0.0;
    }
    let mean = d.iter().sum::<f64>() / n;
    let var = d.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / (n - 1.0);
    if var <= 0.0 {
        return if mean > 0.0 { f64::INFINITY } else { 0.0 };
    }
    mean / (var / n).sqrt()
}

fn param_map(effect: &Effect, values: &[f64]) -> serde_json::Map<String, serde_json::Value> {
    effect
        .params
        .iter()
        .zip(values)
        .map(|(spec, v)| (spec.name.to_string(), serde_json::json!(v)))
        .collect()
}

/// A fitted candidate.
struct Candidate {
    effect: &'static Effect,
    values: Vec<f64>,
    model: Params,
    holdout: Residuals,
    identifiable: bool,
}

/// Fits `effect` on the training flights on top of `base`, and scores it on the held-out ones.
fn fit_effect(
    effect: &'static Effect,
    base: &Params,
    train: &[Flight],
    holdout: &[Flight],
    replay: &Replay,
) -> Candidate {
    // The identifiability probes and the fit share points (the start, the range's ends): each
    // replay over the training flights is run once.
    let seen = std::cell::RefCell::new(Vec::<(Vec<f64>, f64)>::new());
    // A drone-side effect leaves the load's prediction as it is: the replays are made once.
    let replayed = effect.drone_side.then(|| Replayed::new(train, base, replay));
    let cost_of = |values: &[f64]| {
        if let Some((_, c)) = seen.borrow().iter().find(|(v, _)| v == values) {
            return *c;
        }
        let mut m = base.clone();
        effect.apply(values, &mut m);
        let c = match &replayed {
            Some(r) => r.residuals(train, &m),
            None => residuals(train, &m, replay),
        }
        .cost();
        seen.borrow_mut().push((values.to_vec(), c));
        c
    };
    // An effect the replay cannot feel (the drones' motion is the input) has a flat cost.
    let lo: Vec<f64> = effect.params.iter().map(|s| s.min).collect();
    let hi: Vec<f64> = effect.params.iter().map(|s| s.max).collect();
    let (c_lo, c_hi, c_nom) = (cost_of(&lo), cost_of(&hi), cost_of(&effect.nominal()));
    let identifiable = (c_lo - c_nom).abs().max((c_hi - c_nom).abs()) > 1e-9 * c_nom.max(1e-12);
    let values = if identifiable {
        fit::minimise(effect.params, &effect.nominal(), cost_of).0
    } else {
        effect.nominal()
    };
    let mut model = base.clone();
    effect.apply(&values, &mut model);
    let holdout = residuals(holdout, &model, replay);
    Candidate {
        effect,
        values,
        model,
        holdout,
        identifiable,
    }
}

/// Runs the diagnosis; `progress` hears what it is doing.
pub fn diagnose(inputs: &Inputs, mut progress: impl FnMut(&str)) -> anyhow::Result<Diagnosis> {
    let train = load(&inputs.train, "--train")?;
    let holdout = load(&inputs.holdout, "--holdout")?;
    let replay = Replay::default();
    let nominal = nominal_rig(train.iter().chain(&holdout))?;

    progress("nominal replay");
    let nominal_train = residuals(&train, &nominal, &replay);
    let nominal_holdout = residuals(&holdout, &nominal, &replay);
    if nominal_holdout.samples.is_empty() {
        anyhow::bail!("--holdout: no sample with the load lifted to score the model on");
    }
    if nominal_train.samples.is_empty() {
        anyhow::bail!("--train: no sample with the load lifted to fit the effects on");
    }
    let gap0 = nominal_holdout.gap();
    progress("noise floor");
    let noise_floor = breakdown::noise_floor(&holdout, &nominal, &nominal_holdout, &replay);

    let mut effects_report = Vec::new();
    let mut current = nominal.clone();
    let mut current_holdout = nominal_holdout.clone();
    let mut selected: Vec<&'static str> = Vec::new();
    let mut final_values = serde_json::Map::new();
    for round in 0..MAX_SELECTED {
        let mut best: Option<(Candidate, f64)> = None;
        let current_costs = current_holdout.window_costs();
        let current_gap = current_holdout.gap();
        for effect in EFFECTS.iter().filter(|e| !selected.contains(&e.name)) {
            progress(&format!("round {}: fitting {}", round + 1, effect.name));
            let cand = fit_effect(effect, &current, &train, &holdout, &replay);
            let t = paired_t(&current_costs, &cand.holdout.window_costs());
            if round == 0 {
                let gap = cand.holdout.gap();
                effects_report.push(EffectReport {
                    name: effect.name,
                    params: cand.identifiable.then(|| param_map(effect, &cand.values)),
                    holdout_gap: gap,
                    holdout_shrink: shrink(gap0.load_pos_rms_m, gap.load_pos_rms_m),
                    holdout_shrink_att: shrink(gap0.load_att_rms_deg, gap.load_att_rms_deg),
                    holdout_shrink_force: force_shrink(&gap0, &gap),
                    holdout_shrink_thrust: thrust_shrink(&gap0, &gap),
                    holdout_shrink_cost: shrink(nominal_holdout.cost(), cand.holdout.cost()),
                    significant: false,
                    t_stat: t,
                    identifiable: cand.identifiable,
                    note: (!cand.identifiable).then_some(if effect.drone_side {
                        "acts on the drones only (their measured motion is this replay's input), and \
                         their force balance needs their mass and, for a thrust scale, their thrust"
                    } else {
                        "the held-out cost does not depend on it on these flights"
                    }),
                });
            }
            let significant = cand.identifiable && significant_gain(t, &current_gap, &cand.holdout.gap(), &noise_floor);
            if round == 0
                && let Some(r) = effects_report.last_mut()
            {
                r.significant = significant;
            }
            let cost = cand.holdout.cost();
            if significant && best.as_ref().is_none_or(|(_, c)| cost < *c) {
                best = Some((cand, cost));
            }
        }
        let Some((cand, _)) = best else { break };
        selected.push(cand.effect.name);
        final_values.extend(param_map(cand.effect, &cand.values));
        current = cand.model;
        current_holdout = cand.holdout;
    }
    effects_report.sort_by(|a, b| b.holdout_shrink_cost.total_cmp(&a.holdout_shrink_cost));

    let final_gap = current_holdout.gap();
    let catch_all = catch_all(
        &current,
        &current_holdout,
        &train,
        &holdout,
        &replay,
        &noise_floor,
        &mut progress,
    );
    progress("breakdown and reference simulations");
    let where_ = breakdown::shares(&holdout, &nominal_holdout);
    let regimes = breakdown::regimes(&holdout, &nominal_holdout, &current_holdout);
    let frequency = breakdown::bands(&holdout, &nominal_holdout);
    let reference_sim = reference::compare(&inputs.reference_sim, &holdout, &nominal, &current)?;
    let plot_data = report::PlotData::new(&holdout, &nominal_holdout, &current_holdout);
    Ok(Diagnosis {
        train: train.iter().map(|f| f.name.clone()).collect(),
        holdout: holdout.iter().map(|f| f.name.clone()).collect(),
        window_s: replay.window_s,
        nominal: GapReport {
            holdout_gap: gap0,
            train_gap: nominal_train.gap(),
        },
        where_,
        regimes,
        frequency,
        effects: effects_report,
        selected,
        final_: FinalReport {
            holdout_gap: final_gap,
            shrink: shrink(gap0.load_pos_rms_m, final_gap.load_pos_rms_m),
            shrink_att: shrink(gap0.load_att_rms_deg, final_gap.load_att_rms_deg),
            shrink_force: force_shrink(&gap0, &final_gap),
            shrink_thrust: thrust_shrink(&gap0, &final_gap),
            params: final_values,
        },
        noise_floor,
        catch_all,
        reference_sim,
        plot_data,
    })
}

/// Trains the catch-all on top of `named` (the nominal model with the selected effects) and scores
/// it on the held-out flights against `named_holdout`, by the rule effects are selected by.
pub fn catch_all(
    named: &Params,
    named_holdout: &Residuals,
    train: &[Flight],
    holdout: &[Flight],
    replay: &Replay,
    floor: &NoiseFloor,
    progress: &mut impl FnMut(&str),
) -> CatchAllReport {
    let trained = learned::train(named, train, replay, |i| {
        progress(&format!(
            "catch-all: learned cable term, step {} of {}",
            i + 1,
            learned::ITERATIONS
        ));
    });
    let scored = residuals(holdout, &trained.model, replay);
    let (before, after) = (named_holdout.gap(), scored.gap());
    let t = paired_t(&named_holdout.window_costs(), &scored.window_costs());
    CatchAllReport {
        network: format!(
            "random-feature network {}-{}-3 (tanh) with a linear path, its output fitted to the logged \
             geometry, then trained in the replay loop",
            learned::INPUTS,
            learned::HIDDEN
        ),
        trained_weights: learned::TRAINED,
        train_cost_before: trained.train_cost_before,
        train_cost_after: trained.train_cost_after,
        steps: trained.steps,
        kept_step: trained.kept_step,
        replays: trained.replays,
        unexplained_residual: before,
        holdout_gap: after,
        holdout_shrink: shrink(before.load_pos_rms_m, after.load_pos_rms_m),
        holdout_shrink_force: force_shrink(&before, &after),
        holdout_shrink_thrust: thrust_shrink(&before, &after),
        holdout_shrink_cost: shrink(named_holdout.cost(), scored.cost()),
        t_stat: t,
        generalises: significant_gain(t, &before, &after, floor),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn musls(name: &str) -> PathBuf {
        PathBuf::from(env!("CARGO_MANIFEST_DIR"))
            .join("../../shared/data/musls")
            .join(name)
    }

    #[test]
    fn real_flights_the_fitted_effects_shrink_the_held_out_gap() {
        let inputs = Inputs {
            train: vec![musls("real_2025_07_30_01_19_58.txt")],
            holdout: vec![musls("real_2025_07_30_20_44_05.txt")],
            reference_sim: vec![
                musls("sim_2025_08_26_20_49_51.txt"),
                musls("sim_2025_08_25_21_36_55.txt"),
            ],
        };
        let d = diagnose(&inputs, |_| {}).expect("the real logs diagnose");
        eprintln!("{}", report::markdown(&d));
        assert!(!d.selected.is_empty(), "the real flights depart from the nominal model");
        assert!(d.final_.shrink > 0.1, "held-out shrink {}", d.final_.shrink);
        // Nothing a model could fix lies below the floor the mocap noise and the restarts leave.
        assert!(d.final_.holdout_gap.load_pos_rms_m > d.noise_floor.load_pos_rms_m);
        let r = &d.reference_sim;
        assert_eq!(
            r.len(),
            2,
            "both reference runs share the LINEAR_SHM stage with the held-out flight"
        );
        assert!(r.iter().all(|c| c.ours_final_load_rms_m < c.ours_nominal_load_rms_m));
    }
}
