//! `--plots DIR`: one PNG per topic instance, its numeric fields over log time in stacked panels.
//! The elements of an array field share a panel (`q[0]`..`q[3]` as `q`). Time fields and fields
//! that never change are left out (the CSV has them); a topic with more field groups than
//! [`MAX_PANELS`] shows the first ones. Long series are thinned to [`MAX_POINTS`]
//! points by taking every k-th sample.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use anyhow::{Context, Result, bail};
use plotters::prelude::*;
use slung_proto::ulog::file::{Dataset, UlogFile};

use crate::plot::{FONT, err, font_ready, palette, range};

pub const MAX_PANELS: usize = 12;
pub const MAX_POINTS: usize = 4000;
const WIDTH: u32 = 1200;
const PANEL_HEIGHT: u32 = 200;

/// Writes `<prefix>_<topic>_<instance>.png` for every dataset of `file` into `dir`; `progress`
/// hears of each file written. Returns the paths.
pub fn write(file: &UlogFile, dir: &Path, prefix: &str, progress: &dyn Fn(u64)) -> Result<Vec<PathBuf>> {
    if !font_ready() {
        bail!("--plots: no TrueType font found under /usr/share/fonts");
    }
    std::fs::create_dir_all(dir).with_context(|| format!("creating --plots directory {}", dir.display()))?;
    let mut written = Vec::new();
    for d in &file.datasets {
        let path = dir.join(format!("{prefix}_{}_{}.png", d.name.replace('/', "_"), d.multi_id));
        draw(d, file.start_timestamp_us, &path).with_context(|| format!("drawing {}", path.display()))?;
        written.push(path);
        progress(1);
    }
    Ok(written)
}

/// The field groups of a dataset: panel name → (field name, column index), in record order.
fn groups(d: &Dataset) -> Vec<(String, Vec<(String, usize)>)> {
    let mut order: Vec<String> = Vec::new();
    let mut by_name: BTreeMap<String, Vec<(String, usize)>> = BTreeMap::new();
    for (i, f) in d.fields().iter().enumerate() {
        if f.name.contains("timestamp") || !varies(&d.columns()[i], d.len()) {
            continue;
        }
        let panel = match f.name.rfind('[') {
            Some(at) if f.name.ends_with(']') => f.name[..at].to_string(),
            _ => f.name.clone(),
        };
        if !by_name.contains_key(&panel) {
            order.push(panel.clone());
        }
        by_name.entry(panel).or_default().push((f.name.clone(), i));
    }
    order
        .into_iter()
        .take(MAX_PANELS)
        .map(|p| {
            let fields = by_name.remove(&p).unwrap_or_default();
            (p, fields)
        })
        .collect()
}

/// Whether a column holds two different finite values.
fn varies(column: &slung_proto::ulog::file::Column, len: usize) -> bool {
    let mut first = None;
    (0..len)
        .filter_map(|i| column.get_f64(i))
        .filter(|v| v.is_finite())
        .any(|v| {
            let f = *first.get_or_insert(v);
            v != f
        })
}

fn draw(d: &Dataset, start_us: u64, path: &Path) -> Result<()> {
    let stride = d.len().div_ceil(MAX_POINTS).max(1);
    let picks: Vec<usize> = (0..d.len()).step_by(stride).collect();
    // Seconds since the log's start; the record index where a topic has no timestamp.
    let t: Vec<f64> = match d.timestamps_us() {
        Some(ts) => picks
            .iter()
            .map(|&i| ts[i].saturating_sub(start_us) as f64 * 1e-6)
            .collect(),
        None => picks.iter().map(|&i| i as f64).collect(),
    };
    let x_desc = if d.timestamps_us().is_some() {
        "time (s)"
    } else {
        "record"
    };
    let groups = groups(d);
    let panels = groups.len().max(1);
    let root = BitMapBackend::new(path, (WIDTH, 40 + PANEL_HEIGHT * panels as u32)).into_drawing_area();
    root.fill(&WHITE).map_err(err("fill"))?;
    let root = root
        .titled(&format!("{} (instance {})", d.name, d.multi_id), (FONT, 22))
        .map_err(err("title"))?;
    let (t0, t1) = range(t.iter().copied(), 0.0);
    let x = t0..t1.max(t0 + 1e-6);
    for (area, (panel, fields)) in root.split_evenly((panels, 1)).iter().zip(&groups) {
        let series: Vec<(&str, Vec<(f64, f64)>)> = fields
            .iter()
            .map(|(name, column)| {
                let values = &d.columns()[*column];
                let points = picks
                    .iter()
                    .zip(&t)
                    .filter_map(|(&i, &ti)| values.get_f64(i).filter(|v| v.is_finite()).map(|v| (ti, v)))
                    .collect();
                (name.as_str(), points)
            })
            .collect();
        let (lo, hi) = range(series.iter().flat_map(|(_, p)| p.iter().map(|(_, v)| *v)), 0.0);
        // A constant series gets a readable band around it rather than a sliver.
        let pad = if hi - lo > 1e-9 * hi.abs().max(1.0) {
            (hi - lo) * 0.05
        } else {
            (hi.abs() * 0.1).max(0.5)
        };
        let mut chart = ChartBuilder::on(area)
            .caption(panel, (FONT, 16))
            .margin(8)
            .x_label_area_size(28)
            .y_label_area_size(70)
            .build_cartesian_2d(x.clone(), (lo - pad)..(hi + pad))
            .map_err(err("chart"))?;
        chart
            .configure_mesh()
            .x_desc(x_desc)
            .label_style((FONT, 12))
            .draw()
            .map_err(err("mesh"))?;
        for (k, (name, points)) in series.into_iter().enumerate() {
            let color = palette(k);
            chart
                .draw_series(LineSeries::new(points, color.stroke_width(1)))
                .map_err(err("series"))?
                .label(name)
                .legend(move |(x, y)| PathElement::new([(x, y), (x + 16, y)], color.stroke_width(2)));
        }
        if fields.len() > 1 {
            chart
                .configure_series_labels()
                .label_font((FONT, 12))
                .background_style(WHITE.mix(0.8))
                .border_style(BLACK)
                .draw()
                .map_err(err("legend"))?;
        }
    }
    root.present().map_err(err("write"))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn one_png_per_topic_instance_with_array_elements_on_one_panel() {
        let data = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../shared/data/px4-ulog/sample_log_small.ulg");
        let file = UlogFile::open(&data).expect("PX4's log reads");
        let attitude = file
            .datasets
            .iter()
            .find(|d| d.name == "vehicle_attitude")
            .expect("attitude");
        let panels: Vec<String> = groups(attitude).into_iter().map(|(p, _)| p).collect();
        assert!(panels.contains(&"q".to_string()), "{panels:?}");
        assert!(!panels.iter().any(|p| p.starts_with("q[")), "{panels:?}");

        let dir = std::env::temp_dir().join(format!("slung-plots-test-{}", std::process::id()));
        let count = std::cell::Cell::new(0);
        let files = write(&file, &dir, "small", &|n| count.set(count.get() + n)).expect("plots written");
        assert_eq!(files.len(), file.datasets.len());
        assert_eq!(count.get(), files.len() as u64);
        for f in &files {
            let bytes = std::fs::read(f).expect("written");
            assert_eq!(&bytes[1..4], b"PNG", "{}", f.display());
        }
        std::fs::remove_dir_all(&dir).ok();
    }
}
