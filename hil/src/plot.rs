//! What every PNG plot of slung-hil shares (plotters, bitmap backend): the font, the colours,
//! axis ranges, a canvas, a chart with its mesh, the legend.
//!
//! Text needs a TrueType font; the first of the usual system fonts found is used. Without one the
//! plots are skipped (and the caller says so) rather than drawn unlabelled.

use std::ops::Range;
use std::path::{Path, PathBuf};
use std::sync::OnceLock;

use anyhow::anyhow;
use plotters::coord::Shift;
use plotters::coord::types::RangedCoordf64;
use plotters::prelude::*;
use plotters::style::FontStyle;
use slung_firmware::Phase;

pub const FONT: &str = "sans-serif";

fn font_candidates() -> Vec<PathBuf> {
    let mut v: Vec<PathBuf> = [
        "/usr/share/fonts/truetype/dejavu/DejaVuSans.ttf",
        "/usr/share/fonts/TTF/DejaVuSans.ttf",
        "/usr/share/fonts/dejavu/DejaVuSans.ttf",
        "/usr/share/fonts/truetype/liberation/LiberationSans-Regular.ttf",
        "/usr/share/fonts/truetype/freefont/FreeSans.ttf",
    ]
    .iter()
    .map(PathBuf::from)
    .collect();
    // Any other TrueType font under the usual root.
    if let Ok(rd) = std::fs::read_dir("/usr/share/fonts/truetype") {
        for dir in rd.flatten() {
            if let Ok(files) = std::fs::read_dir(dir.path()) {
                v.extend(
                    files
                        .flatten()
                        .map(|f| f.path())
                        .filter(|p| p.extension().is_some_and(|e| e == "ttf")),
                );
            }
        }
    }
    v
}

/// Registers a font once; false when none could be loaded.
pub fn font_ready() -> bool {
    static READY: OnceLock<bool> = OnceLock::new();
    *READY.get_or_init(|| {
        for path in font_candidates() {
            if let Ok(bytes) = std::fs::read(&path) {
                // Leaked once per process: plotters keeps fonts for the program's lifetime.
                let bytes: &'static [u8] = Box::leak(bytes.into_boxed_slice());
                if plotters::style::register_font(FONT, FontStyle::Normal, bytes).is_ok() {
                    return true;
                }
            }
        }
        false
    })
}

pub fn palette(k: usize) -> RGBColor {
    const C: [RGBColor; 8] = [
        RGBColor(31, 119, 180),
        RGBColor(255, 127, 14),
        RGBColor(44, 160, 44),
        RGBColor(214, 39, 40),
        RGBColor(148, 103, 189),
        RGBColor(140, 86, 75),
        RGBColor(227, 119, 194),
        RGBColor(127, 127, 127),
    ];
    C[k % C.len()]
}

/// Each flight phase's colour, the same in every plot.
pub fn phase_color(p: Phase) -> RGBColor {
    match p {
        Phase::Setup => RGBColor(200, 200, 200),
        Phase::Arming => RGBColor(255, 221, 87),
        Phase::TakeoffPreTension => RGBColor(255, 170, 60),
        Phase::Tensioning => RGBColor(240, 120, 40),
        Phase::Hover => RGBColor(90, 170, 230),
        Phase::Mission => RGBColor(40, 160, 80),
        Phase::Lowering => RGBColor(150, 110, 200),
        Phase::Landing => RGBColor(120, 120, 120),
        Phase::Hold => RGBColor(220, 40, 40),
        Phase::Kill => RGBColor(0, 0, 0),
    }
}

pub fn range(values: impl Iterator<Item = f64>, pad: f64) -> (f64, f64) {
    let (lo, hi) = values
        .filter(|v| v.is_finite())
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), v| (a.min(v), b.max(v)));
    if lo > hi { (-1.0, 1.0) } else { (lo - pad, hi + pad) }
}

pub fn err<E: std::fmt::Display>(what: &'static str) -> impl Fn(E) -> anyhow::Error {
    move |e| anyhow!("{what}: {e}")
}

pub type Canvas<'p> = DrawingArea<BitMapBackend<'p>, Shift>;
pub type Chart<'a, 'p> = ChartContext<'a, BitMapBackend<'p>, Cartesian2d<RangedCoordf64, RangedCoordf64>>;

/// A white PNG of `size` pixels at `path`.
pub fn canvas(path: &Path, size: (u32, u32)) -> anyhow::Result<Canvas<'_>> {
    let root = BitMapBackend::new(path, size).into_drawing_area();
    root.fill(&WHITE).map_err(err("fill"))?;
    Ok(root)
}

/// A full-size chart: caption, axes over `x` and `y`, the mesh with its axis names.
pub fn chart<'a, 'p>(
    root: &'a Canvas<'p>,
    caption: &str,
    x: Range<f64>,
    y: Range<f64>,
    (x_desc, y_desc): (&str, &str),
) -> anyhow::Result<Chart<'a, 'p>> {
    let mut chart = ChartBuilder::on(root)
        .caption(caption, (FONT, 24))
        .margin(15)
        .x_label_area_size(40)
        .y_label_area_size(50)
        .build_cartesian_2d(x, y)
        .map_err(err("chart"))?;
    chart
        .configure_mesh()
        .x_desc(x_desc)
        .y_desc(y_desc)
        .draw()
        .map_err(err("mesh"))?;
    Ok(chart)
}

/// Draws the legend and writes the PNG.
pub fn finish<'a, 'p: 'a>(chart: &mut Chart<'a, 'p>, root: &Canvas<'p>) -> anyhow::Result<()> {
    chart
        .configure_series_labels()
        .background_style(WHITE.mix(0.8))
        .border_style(BLACK)
        .draw()
        .map_err(err("legend"))?;
    root.present().map_err(err("write"))
}
