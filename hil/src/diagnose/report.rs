//! The diagnosis as a markdown report (and the series its plots draw).

use std::fmt::Write as _;

use super::Diagnosis;
use super::evaluate::Residuals;
use super::flight::Flight;

/// Held-out residual series, per flight: time, phase, |position residual| before and after.
#[derive(Debug, Clone, Default)]
pub struct PlotData {
    pub flights: Vec<FlightSeries>,
}

#[derive(Debug, Clone, Default)]
pub struct FlightSeries {
    pub name: String,
    pub t_s: Vec<f64>,
    pub phase: Vec<&'static str>,
    pub before_m: Vec<f64>,
    pub after_m: Vec<f64>,
}

impl PlotData {
    pub fn new(flights: &[Flight], before: &Residuals, after: &Residuals) -> Self {
        let mut series: Vec<FlightSeries> = flights
            .iter()
            .map(|f| FlightSeries {
                name: f.name.clone(),
                ..FlightSeries::default()
            })
            .collect();
        for (b, a) in before.samples.iter().zip(&after.samples) {
            let s = &mut series[b.flight];
            s.t_s.push(flights[b.flight].t_s[b.sample]);
            s.phase.push(flights[b.flight].phase[b.sample]);
            s.before_m.push(b.pos_m.norm());
            s.after_m.push(a.pos_m.norm());
        }
        Self { flights: series }
    }
}

/// The report's plots section, linking the PNGs `plots::draw_all` wrote beside it.
pub fn plots_section(files: &[String]) -> String {
    let mut s = String::new();
    if files.is_empty() {
        return s;
    }
    let _ = writeln!(s, "\n## Plots\n");
    for f in files {
        let _ = writeln!(s, "![{f}]({f})\n");
    }
    s
}

/// report.md.
pub fn markdown(d: &Diagnosis) -> String {
    let mut s = String::new();
    let _ = writeln!(s, "# Sim-to-real gap diagnosis\n");
    let _ = writeln!(
        s,
        "Training flights: {}. Held-out flights: {}. The model replays the measured drone motion and predicts the load, restarting from the logged load state every {} s.\n",
        d.train.join(", "),
        d.holdout.join(", "),
        d.window_s
    );
    let g = &d.nominal.holdout_gap;
    let _ = writeln!(s, "## Gap\n");
    let _ = writeln!(
        s,
        "| model | held-out load position RMS (m) | held-out load attitude RMS (deg) | held-out drone force RMS across / along the thrust (N) |"
    );
    let _ = writeln!(s, "|---|---|---|---|");
    let newtons = |f: Option<f64>| f.map_or_else(|| "-".to_string(), |v| format!("{v:.3}"));
    let force = |(across, along): (Option<f64>, Option<f64>)| format!("{} / {}", newtons(across), newtons(along));
    let f = &d.final_.holdout_gap;
    let selected = if d.selected.is_empty() {
        "nothing selected".to_string()
    } else {
        format!("with {}", d.selected.join(" + "))
    };
    let floor = &d.noise_floor;
    for (name, pos, att, drone_force) in [
        (
            "nominal".to_string(),
            g.load_pos_rms_m,
            g.load_att_rms_deg,
            (g.drone_force_rms_n, g.drone_thrust_rms_n),
        ),
        (
            selected,
            f.load_pos_rms_m,
            f.load_att_rms_deg,
            (f.drone_force_rms_n, f.drone_thrust_rms_n),
        ),
        (
            "... and the learned term (catch-all)".to_string(),
            d.catch_all.holdout_gap.load_pos_rms_m,
            d.catch_all.holdout_gap.load_att_rms_deg,
            (
                d.catch_all.holdout_gap.drone_force_rms_n,
                d.catch_all.holdout_gap.drone_thrust_rms_n,
            ),
        ),
        (
            "noise floor".to_string(),
            floor.load_pos_rms_m,
            floor.load_att_rms_deg,
            (floor.drone_force_rms_n, floor.drone_thrust_rms_n),
        ),
    ] {
        let _ = writeln!(s, "| {name} | {pos:.3} | {att:.2} | {} |", force(drone_force));
    }
    let _ = writeln!(s);
    let _ = writeln!(
        s,
        "Held-out shrink: {:.0} % of the position gap, {:.0} % of the attitude gap.\n",
        100.0 * d.final_.shrink,
        100.0 * d.final_.shrink_att
    );
    let c = &d.catch_all;
    let _ = writeln!(s, "## Unexplained residual\n");
    let _ = writeln!(
        s,
        "What no named effect explains: {:.3} m of held-out load position RMS (the noise floor is {:.3} m). \
         A learned cable term ({}, {} weights) trained on the training flights (cost {:.3e} -> {:.3e}) \
         changes the held-out position gap by {:+.0} % and the cost by {:+.0} % (paired t {:.1}): {}.\n",
        c.unexplained_residual.load_pos_rms_m,
        floor.load_pos_rms_m,
        c.network,
        c.trained_weights,
        c.train_cost_before,
        c.train_cost_after,
        -100.0 * c.holdout_shrink,
        -100.0 * c.holdout_shrink_cost,
        c.t_stat,
        if c.generalises {
            "it generalises to the held-out flights, so part of the residual is a repeatable law of the cables' motion that no candidate names"
        } else {
            "it does not generalise to the held-out flights, so what is left is not a repeatable law of the cables' motion (flight-to-flight differences, or noise)"
        }
    );
    let _ = writeln!(s, "## Where (nominal model, held-out flights)\n");
    let _ = writeln!(s, "| channel | phase | share | RMS (m, deg or N) | samples |");
    let _ = writeln!(s, "|---|---|---|---|---|");
    for w in d.where_.iter().take(12) {
        let _ = writeln!(
            s,
            "| {} | {} | {:.0} % | {:.3} | {} |",
            w.channel,
            w.phase,
            100.0 * w.share,
            w.rms,
            w.samples
        );
    }
    let _ = writeln!(
        s,
        "\nShares are of the squared position error (position channels) or of the squared attitude error (attitude channels); RMS in m or deg.\n"
    );
    let _ = writeln!(s, "| regime | bin | samples | nominal RMS (m) | final RMS (m) |");
    let _ = writeln!(s, "|---|---|---|---|---|");
    for r in &d.regimes {
        let _ = writeln!(
            s,
            "| {} | {} | {} | {:.3} | {:.3} |",
            r.regime, r.bin, r.samples, r.load_pos_rms_m, r.load_pos_rms_after_m
        );
    }
    let _ = writeln!(s, "\n| frequency band | share of the position residual |");
    let _ = writeln!(s, "|---|---|");
    for b in &d.frequency {
        let _ = writeln!(s, "| {} | {:.0} % |", b.band, 100.0 * b.share);
    }
    let _ = writeln!(s, "\n## Which effect (each alone, fitted on the training flights)\n");
    let _ = writeln!(
        s,
        "| rank | effect | parameters | held-out position RMS (m) | shrink | force shrink across / along | cost shrink | t | significant |"
    );
    let _ = writeln!(s, "|---|---|---|---|---|---|---|---|---|");
    let percent = |v: Option<f64>| v.map_or_else(|| "-".to_string(), |v| format!("{:.0} %", 100.0 * v));
    for (i, e) in d.effects.iter().enumerate() {
        let params = match &e.params {
            Some(p) => p
                .iter()
                .map(|(k, v)| format!("{k} = {:.4}", v.as_f64().unwrap_or(f64::NAN)))
                .collect::<Vec<_>>()
                .join(", "),
            None => format!("not identifiable: {}", e.note.unwrap_or("")),
        };
        let _ = writeln!(
            s,
            "| {} | {} | {} | {:.3} | {:.0} % | {} / {} | {:.0} % | {:.1} | {} |",
            i + 1,
            e.name,
            params,
            e.holdout_gap.load_pos_rms_m,
            100.0 * e.holdout_shrink,
            percent(e.holdout_shrink_force),
            percent(e.holdout_shrink_thrust),
            100.0 * e.holdout_shrink_cost,
            e.t_stat,
            if e.significant { "yes" } else { "no" }
        );
    }
    if !d.reference_sim.is_empty() {
        let _ = writeln!(
            s,
            "\n## Against the reference simulator (same stage, aligned on its start)\n"
        );
        let _ = writeln!(
            s,
            "| reference run | real flight | stage | s | reference vs real (m) | ours nominal, open loop (m) | ours final, open loop (m) |"
        );
        let _ = writeln!(s, "|---|---|---|---|---|---|---|");
        for c in &d.reference_sim {
            let _ = writeln!(
                s,
                "| {} | {} | {} | {:.1} | {:.3} | {:.3} | {:.3} |",
                c.reference,
                c.real,
                c.stage,
                c.duration_s,
                c.reference_load_rms_m,
                c.ours_nominal_load_rms_m,
                c.ours_final_load_rms_m
            );
        }
    }
    s
}
