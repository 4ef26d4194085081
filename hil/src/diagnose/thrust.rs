//! The drones' logged thrust in newtons: PX4's `vehicle_thrust_setpoint` (normalised collective
//! thrust) times the rotors' full thrust, which control allocation's parameters give
//! (`CA_ROTOR_COUNT`, `CA_ROTORn_CT`: each rotor's thrust at full output). PX4 linearises the
//! rotors' thrust curve (THR_MDL_FAC), so the setpoint is proportional to the thrust it asks for;
//! what the rotors really give (a worn propeller, a sagging battery) is the `thrust_scale` effect.

use slung_proto::ulog::file::UlogFile;

use super::flight::Series;

/// The topic PX4's rate controller publishes its thrust setpoint on.
pub const THRUST_TOPIC: &str = "vehicle_thrust_setpoint";

/// One drone's thrust over time, integrated so that the mean over any interval (the span a force
/// balance is taken over) is exact for the piecewise-linear thrust between samples.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct ThrustTrack {
    t_s: Vec<f64>,
    thrust_n: Vec<f64>,
    /// The integral of the thrust from the first sample to each, N s.
    integral_n_s: Vec<f64>,
}

impl ThrustTrack {
    /// A track of `thrust_n` at strictly increasing times `t_s` (samples out of order or not
    /// finite are left out).
    pub fn from_samples(t_s: &[f64], thrust_n: &[f64]) -> Self {
        let mut track = Self::default();
        for (&t, &f) in t_s.iter().zip(thrust_n) {
            if !(t.is_finite() && f.is_finite()) || track.t_s.last().is_some_and(|&last| t <= last) {
                continue;
            }
            let integral = match (track.t_s.last(), track.thrust_n.last(), track.integral_n_s.last()) {
                (Some(&t0), Some(&f0), Some(&i0)) => i0 + 0.5 * (f0 + f) * (t - t0),
                _ => 0.0,
            };
            track.t_s.push(t);
            track.thrust_n.push(f);
            track.integral_n_s.push(integral);
        }
        track
    }

    /// Drone `instance`'s thrust from a ULog, if the log holds both its thrust setpoints and the
    /// rotors' full thrust.
    pub fn from_ulog(log: &UlogFile, instance: u8) -> Option<Self> {
        let full_n = full_thrust_n(log)?;
        // Body FRD: the rotors push along -z.
        let series = Series::of(log.dataset(THRUST_TOPIC, instance)?, ["xyz[2]"], |[z]| {
            Some(-z * full_n)
        })
        .ok()?;
        Some(Self::from_samples(&series.t_s, &series.values))
    }

    /// Whether the track has no samples (the thrust is not logged).
    pub fn is_empty(&self) -> bool {
        self.t_s.is_empty()
    }

    /// The mean thrust over [t0, t1]; None outside the logged span.
    pub fn mean_n(&self, t0: f64, t1: f64) -> Option<f64> {
        let (first, last) = (*self.t_s.first()?, *self.t_s.last()?);
        if !(t1 > t0 && t0 >= first && t1 <= last) {
            return None;
        }
        Some((self.integral_at(t1) - self.integral_at(t0)) / (t1 - t0))
    }

    /// The integral up to `t`, inside the logged span.
    fn integral_at(&self, t: f64) -> f64 {
        let k = self.t_s.partition_point(|&x| x <= t).clamp(1, self.t_s.len() - 1) - 1;
        let (t0, t1) = (self.t_s[k], self.t_s[k + 1]);
        let (f0, f1) = (self.thrust_n[k], self.thrust_n[k + 1]);
        let f = f0 + (f1 - f0) * (t - t0) / (t1 - t0);
        self.integral_n_s[k] + 0.5 * (f0 + f) * (t - t0)
    }
}

/// The rotors' full thrust together (N at a thrust setpoint of 1), from control allocation's
/// parameters; None where the log lacks any of them or one is not positive.
pub fn full_thrust_n(log: &UlogFile) -> Option<f64> {
    let number = |name: &str| log.initial_params.get(name)?.as_f64();
    let rotors = number("CA_ROTOR_COUNT").filter(|&n| n >= 1.0)?;
    let mut full = 0.0;
    for k in 0..rotors as usize {
        full += number(&format!("CA_ROTOR{k}_CT")).filter(|&ct| ct > 0.0)?;
    }
    Some(full)
}

#[cfg(test)]
mod tests {
    use super::*;
    use slung_proto::AnyMessage;
    use slung_proto::flight_log::FlightLog;
    use slung_proto::msg::VehicleThrustSetpoint;
    use slung_proto::ulog::InfoValue;

    /// A ULog with `rotor_cts` as control allocation's parameters and drone 2's thrust setpoint at
    /// 0.6 for a second.
    fn log_with(rotor_count: i32, rotor_cts: &[f32]) -> UlogFile {
        let mut log = FlightLog::new(Vec::new(), 0).unwrap();
        log.parameter("CA_ROTOR_COUNT", InfoValue::I32(rotor_count)).unwrap();
        for (k, ct) in rotor_cts.iter().enumerate() {
            log.parameter(&format!("CA_ROTOR{k}_CT"), InfoValue::F32(*ct)).unwrap();
        }
        for k in 0..=50u64 {
            let sp = VehicleThrustSetpoint {
                timestamp: k * 20_000,
                timestamp_sample: k * 20_000,
                xyz: [0.0, 0.0, -0.6],
            };
            log.log_any(&AnyMessage::VehicleThrustSetpoint(sp), 1).unwrap();
        }
        UlogFile::parse(&log.into_inner()).unwrap()
    }

    #[test]
    fn a_ulogs_thrust_setpoint_is_read_in_newtons_of_its_rotors() {
        let log = log_with(4, &[8.5, 8.5, 8.0, 8.0]);
        assert_eq!(full_thrust_n(&log), Some(33.0));
        let track = ThrustTrack::from_ulog(&log, 1).expect("drone 2 has thrust");
        assert!((track.mean_n(0.1, 0.9).unwrap() - 0.6 * 33.0).abs() < 1e-4);
        assert_eq!(ThrustTrack::from_ulog(&log, 0), None, "drone 1 logged none");
        // Without every rotor's coefficient the newtons are unknown.
        assert_eq!(full_thrust_n(&log_with(4, &[8.5, 8.5, 8.0])), None);
        assert_eq!(ThrustTrack::from_ulog(&log_with(4, &[8.5, 8.5, 8.0]), 1), None);
        assert_eq!(full_thrust_n(&log_with(0, &[])), None);
    }

    #[test]
    fn the_mean_over_an_interval_is_exact_for_thrust_linear_between_samples() {
        // f(t) = 20 + 2 t at 50 Hz: its mean over [a, b] is 20 + (a + b).
        let t: Vec<f64> = (0..=100).map(|k| k as f64 * 0.02).collect();
        let f: Vec<f64> = t.iter().map(|t| 20.0 + 2.0 * t).collect();
        let track = ThrustTrack::from_samples(&t, &f);
        for (a, b) in [(0.0, 2.0), (0.013, 0.517), (1.5, 1.51), (0.3, 0.3 + 1e-6)] {
            let mean = track.mean_n(a, b).unwrap();
            assert!((mean - (20.0 + a + b)).abs() < 1e-9, "[{a}, {b}]: {mean}");
        }
        assert_eq!(track.mean_n(-0.1, 0.5), None, "before the log");
        assert_eq!(track.mean_n(1.0, 2.1), None, "after it");
        assert_eq!(track.mean_n(1.0, 1.0), None, "an empty interval");
    }

    #[test]
    fn samples_out_of_order_or_not_finite_are_left_out() {
        let track = ThrustTrack::from_samples(&[0.0, 1.0, 0.5, 2.0, 3.0], &[10.0, 10.0, 99.0, f64::NAN, 10.0]);
        assert_eq!(track.t_s, vec![0.0, 1.0, 3.0]);
        assert!((track.mean_n(0.2, 2.9).unwrap() - 10.0).abs() < 1e-12);
        assert_eq!(ThrustTrack::default().mean_n(0.0, 1.0), None);
    }
}
