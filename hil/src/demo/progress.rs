//! The live view: one line per drone (phase, formation error, estimate error) and one for the
//! load (height, lift) and the last ground command. Hidden when stderr is not a terminal.

use indicatif::{MultiProgress, ProgressBar, ProgressDrawTarget, ProgressStyle};
use slung_firmware::GroundCommand;

use super::ALIVE_WITHIN_S;
use super::record::Recorder;

pub struct Progress {
    multi: MultiProgress,
    header: ProgressBar,
    drones: Vec<ProgressBar>,
    last_command: Option<GroundCommand>,
}

impl Progress {
    pub fn new(drones: u8, enabled: bool) -> Self {
        let target = if enabled {
            ProgressDrawTarget::stderr_with_hz(10)
        } else {
            ProgressDrawTarget::hidden()
        };
        let multi = MultiProgress::with_draw_target(target);
        // The template is a literal that indicatif accepts; a bad one would fail every run.
        let style = ProgressStyle::with_template("{spinner} {prefix:>8} {msg}")
            .unwrap_or_else(|_| ProgressStyle::default_spinner());
        let bar = |prefix: String| {
            let b = multi.add(ProgressBar::new_spinner());
            b.set_style(style.clone());
            b.set_prefix(prefix);
            b
        };
        let header = bar("load".into());
        let drones = (1..=drones).map(|d| bar(format!("drone {d}"))).collect();
        Self {
            multi,
            header,
            drones,
            last_command: None,
        }
    }

    pub fn command(&mut self, _t_s: f64, command: GroundCommand) {
        self.last_command = Some(command);
    }

    pub fn update(&mut self, t_s: f64, rec: &Recorder) {
        let (height, lift) = rec
            .load_heights()
            .next_back()
            .map_or((f64::NAN, f64::NAN), |h| (h.height_m, h.lift_m));
        let command = self.last_command.map_or("-".to_string(), |c| format!("{c:?}"));
        self.header.set_message(format!(
            "t {t_s:6.1} s  height {height:5.2} m  lift {lift:5.2} m  last command {command}"
        ));
        self.header.tick();
        for (k, bar) in self.drones.iter().enumerate() {
            let drone = (k + 1) as u8;
            let phase = rec.phase(drone).map_or("-", |p| p.name());
            let formation = rec
                .formation
                .iter()
                .rev()
                .find(|s| s.drone == drone)
                .filter(|s| t_s - s.t_s < 0.5)
                .map_or("   -  ".to_string(), |s| format!("{:5.3}", s.error_m));
            let estimate = rec
                .estimates
                .iter()
                .rev()
                .find(|s| s.drone == drone)
                .filter(|s| t_s - s.t_s < 0.5)
                .map_or("   -  ".to_string(), |s| format!("{:5.3}", s.position_error_m));
            let alive = if rec.alive(t_s, drone, ALIVE_WITHIN_S) {
                ""
            } else {
                "  (silent)"
            };
            bar.set_message(format!(
                "{phase:<18} formation err {formation} m  estimate err {estimate} m{alive}"
            ));
            bar.tick();
        }
    }

    pub fn finish(&self) {
        for b in std::iter::once(&self.header).chain(&self.drones) {
            b.finish();
        }
        let _ = self.multi.clear();
    }
}
