//! The demo's PNG plots (plotters, bitmap backend): tracks from above, heights over time, the
//! phase timeline, and the load estimate against the truth.

use std::path::Path;

use anyhow::{Context, bail};
use plotters::prelude::*;

use super::Flight;
use crate::plot::{Chart, FONT, canvas, chart, err, finish, font_ready, palette, phase_color, range};
use slung_firmware::Phase;

const SIZE: (u32, u32) = (1000, 700);

/// One plot, drawn into the file at the path given.
type DrawFn<'a> = dyn Fn(&Path) -> anyhow::Result<()> + 'a;

/// Draws every plot into `out`; returns the file names written.
pub fn draw_all(f: &Flight, out: &Path) -> anyhow::Result<Vec<String>> {
    if !font_ready() {
        bail!("no TrueType font found under /usr/share/fonts; plots skipped");
    }
    let Some(t_end_s) = f.recorder.truth.last().map(|(t, _)| *t) else {
        bail!("no truth recorded; nothing to plot");
    };
    let plots: [(&str, &DrawFn); 4] = [
        ("tracks_top.png", &|p| tracks_top(f, p)),
        ("heights.png", &|p| heights(f, t_end_s, p)),
        ("phases.png", &|p| phases(f, t_end_s, p)),
        ("estimate.png", &|p| estimate(f, t_end_s, p)),
    ];
    let mut names = Vec::new();
    for (name, draw) in plots {
        draw(&out.join(name)).with_context(|| format!("drawing {name}"))?;
        names.push(name.to_string());
    }
    Ok(names)
}

/// The load's track, thick and black, in the legend as "load".
fn draw_load(chart: &mut Chart, points: Vec<(f64, f64)>) -> anyhow::Result<()> {
    chart
        .draw_series(LineSeries::new(points, BLACK.stroke_width(3)))
        .map_err(err("load"))?
        .label("load")
        .legend(|(x, y)| PathElement::new([(x, y), (x + 20, y)], BLACK.stroke_width(3)));
    Ok(())
}

/// Top view: east to the right, north up.
fn tracks_top(f: &Flight, path: &Path) -> anyhow::Result<()> {
    let rec = &f.recorder;
    let xs = rec.truth.iter().flat_map(|(_, t)| {
        std::iter::once(t.load.position_ned_m).chain(t.drones.iter().map(|d| d.body.position_ned_m))
    });
    let pts: Vec<[f64; 3]> = xs.collect();
    let (e0, e1) = range(pts.iter().map(|p| p[1]), 0.3);
    let (n0, n1) = range(pts.iter().map(|p| p[0]), 0.3);
    let root = canvas(path, (800, 800))?;
    let mut chart = chart(
        &root,
        "Tracks from above (truth)",
        e0..e1,
        n0..n1,
        ("east, m", "north, m"),
    )?;
    let load = rec
        .truth
        .iter()
        .map(|(_, t)| (t.load.position_ned_m[1], t.load.position_ned_m[0]))
        .collect();
    draw_load(&mut chart, load)?;
    for k in 0..usize::from(f.plan.drones) {
        let c = palette(k);
        let track: Vec<(f64, f64)> = rec
            .truth
            .iter()
            .filter_map(|(_, t)| t.drones.get(k))
            .map(|d| (d.body.position_ned_m[1], d.body.position_ned_m[0]))
            .collect();
        chart
            .draw_series(LineSeries::new(track, c.stroke_width(1)))
            .map_err(err("drone"))?
            .label(format!("drone {}", k + 1))
            .legend(move |(x, y)| PathElement::new([(x, y), (x + 20, y)], c.stroke_width(2)));
    }
    finish(&mut chart, &root)
}

fn heights(f: &Flight, t_end_s: f64, path: &Path) -> anyhow::Result<()> {
    let rec = &f.recorder;
    let (h0, h1) = range(
        rec.load_heights().map(|h| h.height_m).chain(
            rec.truth
                .iter()
                .flat_map(|(_, t)| t.drones.iter().map(|d| -d.body.position_ned_m[2])),
        ),
        0.2,
    );
    let root = canvas(path, SIZE)?;
    let mut chart = chart(
        &root,
        "Height above ground (truth) and setpoints",
        0.0..t_end_s,
        h0.min(0.0)..h1,
        ("time, s", "height, m"),
    )?;
    draw_load(&mut chart, rec.load_heights().map(|h| (h.t_s, h.height_m)).collect())?;
    for k in 0..usize::from(f.plan.drones) {
        let c = palette(k);
        let h: Vec<(f64, f64)> = rec
            .truth
            .iter()
            .filter_map(|(t, s)| s.drones.get(k).map(|d| (*t, -d.body.position_ned_m[2])))
            .collect();
        chart
            .draw_series(LineSeries::new(h, c.stroke_width(2)))
            .map_err(err("drone"))?
            .label(format!("drone {}", k + 1))
            .legend(move |(x, y)| PathElement::new([(x, y), (x + 20, y)], c.stroke_width(2)));
        let sp: Vec<(f64, f64)> = rec.setpoints[k].iter().map(|s| (s.t_s, -s.position_ned_m[2])).collect();
        chart
            .draw_series(sp.into_iter().map(|p| Circle::new(p, 1, c.mix(0.5).filled())))
            .map_err(err("setpoints"))?;
    }
    finish(&mut chart, &root)
}

fn phases(f: &Flight, t_end_s: f64, path: &Path) -> anyhow::Result<()> {
    let rec = &f.recorder;
    let n = f64::from(f.plan.drones);
    let root = canvas(path, (1000, 200 + 60 * u32::from(f.plan.drones)))?;
    let (chart_area, legend_area) = root.split_horizontally(820);
    let mut chart = ChartBuilder::on(&chart_area)
        .caption("Flight phases", (FONT, 24))
        .margin(15)
        .x_label_area_size(40)
        .y_label_area_size(70)
        .build_cartesian_2d(0.0..t_end_s, 0.0..n)
        .map_err(err("chart"))?;
    chart
        .configure_mesh()
        .disable_y_mesh()
        .y_labels(usize::from(f.plan.drones) + 1)
        .y_label_formatter(&|y| {
            let d = y.floor() as i64 + 1;
            if *y - y.floor() < 0.01 || d < 1 {
                String::new()
            } else {
                format!("drone {d}")
            }
        })
        .x_desc("time, s")
        .draw()
        .map_err(err("mesh"))?;
    for (k, entries) in rec.phases.iter().enumerate() {
        let y0 = k as f64 + 0.1;
        let y1 = k as f64 + 0.9;
        for (j, e) in entries.iter().enumerate() {
            let t1 = entries.get(j + 1).map_or(t_end_s, |next| next.t_s);
            chart
                .draw_series(std::iter::once(Rectangle::new(
                    [(e.t_s, y0), (t1, y1)],
                    phase_color(e.phase).filled(),
                )))
                .map_err(err("segment"))?;
        }
    }
    for (j, p) in Phase::ALL.iter().enumerate() {
        let y = 20 + 22 * j as i32;
        legend_area
            .draw(&Rectangle::new([(5, y), (25, y + 15)], phase_color(*p).filled()))
            .map_err(err("legend"))?;
        legend_area
            .draw(&Text::new(p.name(), (30, y), (FONT, 14)))
            .map_err(err("legend"))?;
    }
    root.present().map_err(err("write"))?;
    Ok(())
}

fn estimate(f: &Flight, t_end_s: f64, path: &Path) -> anyhow::Result<()> {
    let rec = &f.recorder;
    let root = canvas(path, (1000, 900))?;
    let panels = root.split_evenly((4, 1));
    let axes = ["north", "east", "down"];
    for (axis, area) in panels.iter().take(3).enumerate() {
        let (lo, hi) = range(
            rec.truth
                .iter()
                .map(|(_, t)| t.load.position_ned_m[axis])
                .chain(rec.estimates.iter().map(|e| e.estimate_ned_m[axis])),
            0.1,
        );
        let mut chart = ChartBuilder::on(area)
            .caption(
                format!("Load {} position: truth (line), estimates (dots)", axes[axis]),
                (FONT, 16),
            )
            .margin(8)
            .x_label_area_size(25)
            .y_label_area_size(50)
            .build_cartesian_2d(0.0..t_end_s, lo..hi)
            .map_err(err("chart"))?;
        chart.configure_mesh().y_desc("m").draw().map_err(err("mesh"))?;
        let truth: Vec<(f64, f64)> = rec
            .truth
            .iter()
            .map(|(t, s)| (*t, s.load.position_ned_m[axis]))
            .collect();
        chart
            .draw_series(LineSeries::new(truth, BLACK.stroke_width(2)))
            .map_err(err("truth"))?;
        chart
            .draw_series(rec.estimates.iter().map(|e| {
                Circle::new(
                    (e.t_s, e.estimate_ned_m[axis]),
                    2,
                    palette(usize::from(e.drone.max(1) - 1)).filled(),
                )
            }))
            .map_err(err("estimates"))?;
    }
    let (_, hi) = range(rec.estimates.iter().map(|e| e.position_error_m), 0.0);
    let mut chart = ChartBuilder::on(&panels[3])
        .caption("Estimate position error per drone (colour)", (FONT, 16))
        .margin(8)
        .x_label_area_size(30)
        .y_label_area_size(50)
        .build_cartesian_2d(0.0..t_end_s, 0.0..hi.max(0.05) * 1.1)
        .map_err(err("chart"))?;
    chart
        .configure_mesh()
        .x_desc("time, s")
        .y_desc("m")
        .draw()
        .map_err(err("mesh"))?;
    chart
        .draw_series(rec.estimates.iter().map(|e| {
            Circle::new(
                (e.t_s, e.position_error_m),
                2,
                palette(usize::from(e.drone.max(1) - 1)).filled(),
            )
        }))
        .map_err(err("errors"))?;
    root.present().map_err(err("write"))?;
    Ok(())
}
