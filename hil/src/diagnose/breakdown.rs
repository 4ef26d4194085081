//! Where the residual lives: by channel and phase, by regime (speed, acceleration, cable angle),
//! by frequency; and the floor measurement noise alone would leave.

use std::collections::BTreeMap;

use serde::Serialize;

use super::evaluate::{Replay, Residuals, residuals};
use super::flight::{Flight, Track, TrackNoise};
use super::model::Params;

const CHANNELS: [&str; 8] = [
    "load_pos_north",
    "load_pos_east",
    "load_pos_down",
    "load_att_roll",
    "load_att_pitch",
    "load_att_yaw",
    "drone_force",
    "drone_thrust",
];
/// Which residual energy a channel shares in: position, attitude, the drones' force balance
/// across their thrust, and along it.
const KIND: [usize; 8] = [0, 0, 0, 1, 1, 1, 2, 3];

/// One channel in one phase: its share of the residual energy of its kind (position channels
/// share the squared position error, attitude channels the squared attitude error, and the
/// drones' force balance across and along their thrust, where each is scored, its own).
#[derive(Debug, Clone, Serialize)]
pub struct Share {
    pub channel: &'static str,
    pub phase: &'static str,
    pub share: f64,
    /// RMS of the channel in the phase: metres, degrees or newtons (mean over the drones).
    pub rms: f64,
    pub samples: usize,
}

/// Channel x phase shares, largest first.
pub fn shares(flights: &[Flight], res: &Residuals) -> Vec<Share> {
    // The force channels only where they are scored.
    let scored = |c: usize| match KIND[c] {
        2 => res.has_force_channel,
        3 => res.has_thrust_channel,
        _ => true,
    };
    let mut sums: BTreeMap<(&'static str, usize), (f64, usize)> = BTreeMap::new();
    let mut totals = [0.0; 4];
    for r in &res.samples {
        let phase = flights[r.flight].phase[r.sample];
        for c in (0..CHANNELS.len()).filter(|&c| scored(c) && (KIND[c] < 2 || r.force_scored)) {
            let squared = match c {
                0..3 => r.pos_m[c].powi(2),
                3..6 => r.att_rad[c - 3].powi(2),
                6 => r.drone_force_sq_n2,
                _ => r.drone_thrust_sq_n2,
            };
            let e = sums.entry((phase, c)).or_default();
            e.0 += squared;
            e.1 += 1;
            totals[KIND[c]] += squared;
        }
    }
    let mut out: Vec<Share> = sums
        .into_iter()
        .map(|((phase, c), (sum, n))| {
            let total = totals[KIND[c]];
            let rms = (sum / n.max(1) as f64).sqrt();
            Share {
                channel: CHANNELS[c],
                phase,
                share: if total > 0.0 { sum / total } else { 0.0 },
                rms: if KIND[c] == 1 { rms.to_degrees() } else { rms },
                samples: n,
            }
        })
        .collect();
    out.sort_by(|a, b| b.share.total_cmp(&a.share));
    out
}

/// The residual in one bin of one regime variable, before and after the selected effects.
#[derive(Debug, Clone, Serialize)]
pub struct RegimeBin {
    pub regime: &'static str,
    pub bin: String,
    pub samples: usize,
    pub load_pos_rms_m: f64,
    pub load_pos_rms_after_m: f64,
}

fn regime_values(flight: &Flight, k: usize) -> [f64; 3] {
    let vel = flight.load_fit[k].vel;
    let t = flight.t_s[k];
    let h = 0.1;
    let acc = (0..flight.drones())
        .map(|i| ((flight.drone_at(i, t + h).vel - flight.drone_at(i, t - h).vel) / (2.0 * h)).norm())
        .sum::<f64>()
        / flight.drones().max(1) as f64;
    let angle = (0..flight.drones())
        .map(|i| {
            let d = flight.drone_pos[i][k] - flight.load_pos[k];
            (d.x.hypot(d.y)).atan2(-d.z).to_degrees()
        })
        .sum::<f64>()
        / flight.drones().max(1) as f64;
    [vel.norm(), acc, angle]
}

const REGIMES: [(&str, [f64; 2], &str); 3] = [
    ("load_speed_m_s", [0.2, 0.5], "m/s"),
    ("drone_accel_m_s2", [0.3, 1.0], "m/s^2"),
    ("cable_angle_deg", [22.0, 26.0], "deg"),
];

/// Residual by regime: three bins per variable.
pub fn regimes(flights: &[Flight], before: &Residuals, after: &Residuals) -> Vec<RegimeBin> {
    let mut out = Vec::new();
    for (j, (name, edges, unit)) in REGIMES.iter().enumerate() {
        let mut acc = [(0.0, 0.0, 0usize); 3];
        for (b, a) in before.samples.iter().zip(&after.samples) {
            let v = regime_values(&flights[b.flight], b.sample)[j];
            let bin = if v < edges[0] {
                0
            } else if v < edges[1] {
                1
            } else {
                2
            };
            acc[bin].0 += b.pos_m.norm_squared();
            acc[bin].1 += a.pos_m.norm_squared();
            acc[bin].2 += 1;
        }
        let labels = [
            format!("< {} {unit}", edges[0]),
            format!("{}-{} {unit}", edges[0], edges[1]),
            format!(">= {} {unit}", edges[1]),
        ];
        for (bin, (sb, sa, n)) in acc.iter().enumerate() {
            out.push(RegimeBin {
                regime: name,
                bin: labels[bin].clone(),
                samples: *n,
                load_pos_rms_m: (sb / (*n).max(1) as f64).sqrt(),
                load_pos_rms_after_m: (sa / (*n).max(1) as f64).sqrt(),
            });
        }
    }
    out
}

/// Share of the position residual's energy in a frequency band (per restart window, DFT).
#[derive(Debug, Clone, Serialize)]
pub struct Band {
    pub band: &'static str,
    pub share: f64,
}

const BANDS: [(&str, f64, f64); 3] = [
    ("below 0.5 Hz (offsets, drift)", 0.0, 0.5),
    ("0.5-2 Hz (swing)", 0.5, 2.0),
    ("above 2 Hz", 2.0, f64::INFINITY),
];

pub fn bands(flights: &[Flight], res: &Residuals) -> Vec<Band> {
    let mut energy = [0.0; 3];
    let mut start = 0;
    while start < res.samples.len() {
        let (f, w) = (res.samples[start].flight, res.samples[start].window);
        let end = res.samples[start..]
            .iter()
            .position(|r| r.flight != f || r.window != w)
            .map_or(res.samples.len(), |p| start + p);
        let window = &res.samples[start..end];
        let n = window.len();
        if n >= 4 {
            let t = &flights[f].t_s;
            let span = t[window[n - 1].sample] - t[window[0].sample];
            let dt = span / (n - 1) as f64;
            for k in 0..=n / 2 {
                let freq = k as f64 / (n as f64 * dt);
                let mut e = 0.0;
                for axis in 0..3 {
                    let (mut re, mut im) = (0.0, 0.0);
                    for (j, r) in window.iter().enumerate() {
                        let phase = -2.0 * std::f64::consts::PI * (k * j) as f64 / n as f64;
                        re += r.pos_m[axis] * phase.cos();
                        im += r.pos_m[axis] * phase.sin();
                    }
                    e += re * re + im * im;
                }
                // One-sided spectrum: interior bins stand for their negative-frequency twins too.
                let weight = if k == 0 || 2 * k == n { 1.0 } else { 2.0 };
                if let Some(b) = BANDS.iter().position(|(_, lo, hi)| freq >= *lo && freq < *hi) {
                    energy[b] += weight * e;
                }
            }
        }
        start = end;
    }
    let total: f64 = energy.iter().sum();
    BANDS
        .iter()
        .zip(energy)
        .map(|((band, _, _), e)| Band {
            band,
            share: if total > 0.0 { e / total } else { 0.0 },
        })
        .collect()
}

/// The gap a perfect model would still show, measured rather than assumed: each flight is replayed
/// again with fresh noise like its own added to every logged track (the load's and the drones'),
/// and the replay's change is the part of the residual the noise makes; the noise on the scored
/// samples themselves adds its own. The load's attitude noise is not estimated (the mocap's
/// orientation is taken as exact), so the attitude floor holds the noise the positions cause.
pub fn noise_floor(flights: &[Flight], params: &Params, clean: &Residuals, replay: &Replay) -> super::NoiseFloor {
    let load_sigma: Vec<f64> = flights.iter().map(|f| f.position_noise_m().unwrap_or(0.0)).collect();
    let drone_noise: Vec<Vec<TrackNoise>> = flights
        .iter()
        .map(|f| f.drone_tracks.iter().map(Track::noise).collect())
        .collect();
    let noisy: Vec<Flight> = flights
        .iter()
        .enumerate()
        .map(|(i, f)| f.with_noise(load_sigma[i], &drone_noise[i], NOISE_SEED + i as u64))
        .collect();
    let shaken = residuals(&noisy, params, replay);
    let (mut pos, mut att, mut force, mut thrust, mut n, mut n_force) = (0.0, 0.0, 0.0, 0.0, 0usize, 0usize);
    // The same windows start at the same samples: the targets are untouched.
    for (a, b) in clean.samples.iter().zip(&shaken.samples) {
        if (a.flight, a.sample) != (b.flight, b.sample) {
            continue;
        }
        pos += (a.pos_m - b.pos_m).norm_squared() + 3.0 * load_sigma[a.flight].powi(2);
        att += (a.att_rad - b.att_rad).norm_squared();
        // Only squared force residuals are kept: the added noise adds its square on average.
        force += b.drone_force_sq_n2 - a.drone_force_sq_n2;
        thrust += b.drone_thrust_sq_n2 - a.drone_thrust_sq_n2;
        n += 1;
        n_force += usize::from(a.force_scored);
    }
    let n = n.max(1) as f64;
    let n_force = n_force.max(1) as f64;
    let mean = |v: &[f64]| {
        if v.is_empty() {
            0.0
        } else {
            v.iter().sum::<f64>() / v.len() as f64
        }
    };
    super::NoiseFloor {
        load_pos_rms_m: (pos / n).sqrt(),
        load_att_rms_deg: (att / n).sqrt().to_degrees(),
        drone_force_rms_n: clean.has_force_channel.then(|| (force / n_force).max(0.0).sqrt()),
        drone_thrust_rms_n: clean.has_thrust_channel.then(|| (thrust / n_force).max(0.0).sqrt()),
        position_sigma_m: mean(&load_sigma),
        drone_position_sigma_m: mean(&drone_noise.concat().iter().map(|n| n.position_m).collect::<Vec<_>>()),
    }
}

/// The noise floor's draws are the same on every run.
const NOISE_SEED: u64 = 0x5eed;

#[cfg(test)]
mod tests {
    use nalgebra::Vector3;

    use super::*;
    use crate::diagnose::evaluate::Residual;
    use crate::diagnose::model::tests::hovering_flight;

    #[test]
    fn each_kind_of_residual_is_shared_out_by_channel_and_phase() {
        let p = Params::musls_rig();
        let mut flight = hovering_flight(3, 1.0, 1.0, &p);
        flight.phase[5..].fill("MISSION");
        let sample = |k: usize, north: f64, force_n: f64| Residual {
            flight: 0,
            sample: k,
            window: 0,
            pos_m: Vector3::new(north, 0.0, 0.0),
            att_rad: Vector3::new(0.0, 0.0, 0.01),
            drone_force_sq_n2: force_n * force_n,
            drone_thrust_sq_n2: 0.25 * force_n * force_n,
            force_scored: true,
        };
        let mut res = Residuals {
            samples: vec![sample(1, 0.1, 1.0), sample(6, 0.3, 3.0)],
            windows: vec![1],
            has_force_channel: true,
            has_thrust_channel: true,
        };
        let found = |out: &[Share], channel: &str, phase: &str| {
            out.iter().find(|s| s.channel == channel && s.phase == phase).cloned()
        };
        let out = shares(&[flight.clone()], &res);
        let mission = found(&out, "load_pos_north", "MISSION").unwrap();
        assert!((mission.share - 0.9).abs() < 1e-12 && (mission.rms - 0.3).abs() < 1e-12);
        let force = found(&out, "drone_force", "MISSION").unwrap();
        assert!((force.share - 0.9).abs() < 1e-12 && (force.rms - 3.0).abs() < 1e-12);
        let thrust = found(&out, "drone_thrust", "MISSION").unwrap();
        assert!((thrust.share - 0.9).abs() < 1e-12 && (thrust.rms - 1.5).abs() < 1e-12);
        let yaw = found(&out, "load_att_yaw", "HOLD").unwrap();
        assert!((yaw.share - 0.5).abs() < 1e-12 && (yaw.rms - 0.01f64.to_degrees()).abs() < 1e-9);
        // Without the thrust logged there is no thrust channel, without the drones' mass neither.
        res.has_thrust_channel = false;
        assert!(found(&shares(&[flight.clone()], &res), "drone_thrust", "MISSION").is_none());
        assert!(found(&shares(&[flight.clone()], &res), "drone_force", "MISSION").is_some());
        res.has_force_channel = false;
        assert!(found(&shares(&[flight], &res), "drone_force", "MISSION").is_none());
    }
}
