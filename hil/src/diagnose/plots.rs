//! The diagnosis's PNG plots: each held-out flight's load position residual over time, before and
//! after the selected effects, with its phases shaded; and the candidate effects ranked by their
//! held-out shrink.

use std::path::Path;

use anyhow::{Context, bail};
use plotters::prelude::*;

use super::Diagnosis;
use super::report::FlightSeries;
use crate::plot::{FONT, canvas, chart, err, finish, font_ready, palette, phase_color, range};
use slung_firmware::Phase;

const SIZE: (u32, u32) = (1100, 500);

/// Draws every plot into `out`; returns the file names written, in the report's order.
pub fn draw_all(d: &Diagnosis, out: &Path) -> anyhow::Result<Vec<String>> {
    if !font_ready() {
        bail!("no TrueType font found under /usr/share/fonts; plots skipped");
    }
    let mut names = Vec::new();
    for (i, series) in d.plot_data.flights.iter().enumerate() {
        if series.t_s.is_empty() {
            continue;
        }
        let name = format!("residual_{}.png", i + 1);
        residual(series, &d.selected, &out.join(&name)).with_context(|| format!("drawing {name}"))?;
        names.push(name);
    }
    let name = "effects.png".to_string();
    effects(d, &out.join(&name)).with_context(|| format!("drawing {name}"))?;
    names.push(name);
    Ok(names)
}

/// The phases of a flight in the order they first appear, each with a colour of its own: a
/// flight phase's own (as in the demo's plots), another stage's from the palette.
fn phase_colours(phases: &[&'static str]) -> Vec<(&'static str, RGBColor)> {
    let mut seen: Vec<&'static str> = Vec::new();
    for p in phases {
        if !seen.contains(p) {
            seen.push(p);
        }
    }
    seen.into_iter()
        .enumerate()
        .map(|(k, p)| (p, Phase::from_name(p).map_or_else(|| palette(k + 2), phase_color)))
        .collect()
}

fn residual(s: &FlightSeries, selected: &[&str], path: &Path) -> anyhow::Result<()> {
    let t0 = s.t_s.first().copied().unwrap_or(0.0);
    let t1 = s.t_s.last().copied().unwrap_or(1.0).max(t0 + 1.0);
    let (_, top) = range(s.before_m.iter().chain(&s.after_m).copied(), 0.0);
    let top = (top * 1.1).max(1e-3);
    let root = canvas(path, SIZE)?;
    let mut chart = chart(
        &root,
        &format!("Held-out load position residual: {}", s.name),
        t0..t1,
        0.0..top,
        ("time, s", "|predicted - measured|, m"),
    )?;
    // Phases as bands behind the curves, one legend entry each.
    let colours = phase_colours(&s.phase);
    for &(phase, colour) in &colours {
        let mut bands = Vec::new();
        let mut k = 0;
        while k < s.t_s.len() {
            if s.phase[k] != phase {
                k += 1;
                continue;
            }
            let start = s.t_s[k];
            while k + 1 < s.t_s.len() && s.phase[k + 1] == phase && s.t_s[k + 1] - s.t_s[k] < 0.5 {
                k += 1;
            }
            bands.push(Rectangle::new(
                [(start, 0.0), (s.t_s[k] + 0.1, top)],
                colour.mix(0.15).filled(),
            ));
            k += 1;
        }
        chart
            .draw_series(bands)
            .map_err(err("phase"))?
            .label(phase)
            .legend(move |(x, y)| Rectangle::new([(x, y - 6), (x + 20, y + 6)], colour.mix(0.3).filled()));
    }
    // Samples are restart windows' (gaps between windows must stay gaps).
    let curve = |values: &[f64]| -> Vec<Vec<(f64, f64)>> {
        let mut runs: Vec<Vec<(f64, f64)>> = Vec::new();
        for (k, (&t, &v)) in s.t_s.iter().zip(values).enumerate() {
            if k == 0 || t - s.t_s[k - 1] > 0.5 {
                runs.push(Vec::new());
            }
            if let Some(run) = runs.last_mut() {
                run.push((t, v));
            }
        }
        runs
    };
    let after_label = if selected.is_empty() {
        "nothing selected".to_string()
    } else {
        format!("with {}", selected.join(" + "))
    };
    for (values, label, colour) in [
        (&s.before_m, "nominal model".to_string(), BLACK),
        (&s.after_m, after_label, palette(3)),
    ] {
        let runs = curve(values);
        for (j, run) in runs.into_iter().enumerate() {
            let drawn = chart
                .draw_series(LineSeries::new(run, colour.stroke_width(2)))
                .map_err(err("residual"))?;
            if j == 0 {
                drawn
                    .label(label.clone())
                    .legend(move |(x, y)| PathElement::new([(x, y), (x + 20, y)], colour.stroke_width(2)));
            }
        }
    }
    finish(&mut chart, &root)
}

fn effects(d: &Diagnosis, path: &Path) -> anyhow::Result<()> {
    let n = d.effects.len().max(1);
    let shrink: Vec<f64> = d.effects.iter().map(|e| 100.0 * e.holdout_shrink).collect();
    let lo = shrink.iter().copied().fold(0.0f64, f64::min).max(-100.0);
    let hi = shrink.iter().copied().fold(0.0f64, f64::max).max(10.0);
    let root = canvas(path, (1000, 120 + 40 * n as u32))?;
    let mut chart = ChartBuilder::on(&root)
        .caption("Candidate effects: held-out position shrink", (FONT, 24))
        .margin(15)
        .x_label_area_size(40)
        .y_label_area_size(180)
        .build_cartesian_2d(lo..hi * 1.05, 0.0..n as f64)
        .map_err(err("chart"))?;
    let names: Vec<&str> = d.effects.iter().map(|e| e.name).collect();
    chart
        .configure_mesh()
        .disable_y_mesh()
        .y_labels(2 * n + 1)
        .y_label_formatter(&|y| {
            // Labels at bar centres (the ranked effects top down).
            let k = n as f64 - y - 0.5;
            if (k - k.round()).abs() < 0.01 && k >= -0.01 {
                names
                    .get(k.round() as usize)
                    .map_or_else(String::new, |s| s.to_string())
            } else {
                String::new()
            }
        })
        .x_desc("held-out shrink, %")
        .draw()
        .map_err(err("mesh"))?;
    let significant = palette(2);
    let not = RGBColor(170, 170, 170);
    for (k, (e, &v)) in d.effects.iter().zip(&shrink).enumerate() {
        let y = (n - 1 - k) as f64;
        let colour = if e.significant { significant } else { not };
        chart
            .draw_series(std::iter::once(Rectangle::new(
                [(0.0, y + 0.15), (v.max(lo), y + 0.85)],
                colour.filled(),
            )))
            .map_err(err("bar"))?;
    }
    for (label, colour) in [("significant", significant), ("not significant", not)] {
        chart
            .draw_series(std::iter::empty::<Rectangle<(f64, f64)>>())
            .map_err(err("legend"))?
            .label(label)
            .legend(move |(x, y)| Rectangle::new([(x, y - 6), (x + 20, y + 6)], colour.filled()));
    }
    finish(&mut chart, &root)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn phases_get_one_colour_each_in_order_of_appearance() {
        let c = phase_colours(&["Hover", "Mission", "Hover", "CIRCLE", "LINEAR"]);
        let names: Vec<&str> = c.iter().map(|(p, _)| *p).collect();
        assert_eq!(names, ["Hover", "Mission", "CIRCLE", "LINEAR"]);
        assert_eq!(c[1].1, phase_color(Phase::Mission), "as the demo's plots colour it");
        assert!(c[0].1 != c[1].1 && c[2].1 != c[3].1);
    }
}
