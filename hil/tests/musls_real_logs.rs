//! The musls reader on the real and simulated flights in ../shared/data/musls.

use std::path::PathBuf;

use slung_hil::logs::musls::{self, StageName};

fn data(name: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("../../shared/data/musls")
        .join(name)
}

#[test]
fn every_log_reads_with_the_spans_format_md_gives() {
    // (file, data lines, first and last time, stages) from FORMAT.md.
    let expected = [
        ("real_2025_07_30_01_19_58.txt", 689, 267.768, 336.559, true),
        ("real_2025_07_30_20_44_05.txt", 315, 304.235, 335.631, false),
        ("sim_2025_08_25_21_36_55.txt", 503, 382.073, 431.929, true),
        ("sim_2025_08_26_20_49_51.txt", 331, 397.685, 430.313, false),
    ];
    for (name, lines, first, last, has_lift) in expected {
        let log = musls::read(&data(name)).unwrap_or_else(|e| panic!("{e}"));
        assert_eq!(log.samples.len(), lines, "{name}");
        assert_eq!(
            (log.samples[0].t_s, log.samples[lines - 1].t_s),
            (first, last),
            "{name}"
        );
        assert_eq!(log.simulated, name.starts_with("sim"));
        assert!(
            log.in_stage(StageName::LinearShm).count() > 200,
            "{name}: 30 s of LINEAR_SHM at 10 Hz"
        );
        assert_eq!(
            log.in_stage(StageName::Linear).next().is_some(),
            has_lift,
            "{name}: the lift stage"
        );
        // NED: the drones fly above the load, so their z is more negative.
        let s = &log.samples[lines / 2];
        for drone in &s.drone_truth {
            assert!(
                drone.pos_ned_m.z < s.load_truth.pos_ned_m.z - 1.0,
                "{name}: drones above the load"
            );
        }
    }
}

#[test]
fn lift_raises_the_load_by_about_a_metre() {
    let log = musls::read(&data("real_2025_07_30_01_19_58.txt")).expect("reads");
    let lift: Vec<_> = log.in_stage(StageName::Linear).collect();
    let rise = lift[0].load_truth.pos_ned_m.z - lift[lift.len() - 1].load_truth.pos_ned_m.z;
    assert!((0.7..1.3).contains(&rise), "load rose {rise} m during the lift");
}

#[test]
fn quasi_static_error_matches_the_figures_format_md_gives() {
    // FORMAT.md: "The quasi-static estimate is 252-381 mm RMS from the truth" over LINEAR_SHM.
    let real_a = musls::read(&data("real_2025_07_30_01_19_58.txt")).expect("reads");
    let real_b = musls::read(&data("real_2025_07_30_20_44_05.txt")).expect("reads");
    let a = real_a.quasi_static_rms_m(StageName::LinearShm).expect("has LINEAR_SHM");
    let b = real_b.quasi_static_rms_m(StageName::LinearShm).expect("has LINEAR_SHM");
    assert!((a - 0.381).abs() < 0.0005, "{a}");
    assert!((b - 0.252).abs() < 0.0005, "{b}");
    assert_eq!(real_a.quasi_static_rms_m(StageName::Circle), None);
}
