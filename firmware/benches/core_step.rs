//! Step time of one drone's core in the Mission phase (circle), for 3 and 8 drones.
//!
//! `cargo bench -p slung-firmware --bench core_step`; goal: at most 20 us per tick.
//! `core_step -- --callgrind N` runs N steps of the 8-drone case without criterion, for
//! `valgrind --tool=callgrind` instruction counts.
#[path = "../tests/common/mod.rs"]
mod common;

use std::hint::black_box;

use common::{Fleet, TICK_US};
use criterion::{Criterion, criterion_group};
use slung_firmware::{Core, GroundCommand, Inputs, Phase};

/// A fleet flown into its mission; returns drone 1's core and a tick of its inputs.
fn in_mission(drones: u8) -> (Core, Inputs, u64) {
    // A circle that never ends: criterion runs millions of 10 ms ticks.
    let mut f = Fleet::with(drones, |n, id| {
        let mut c = common::config(n, id);
        c.trajectory.duration_s = 1e9;
        c
    });
    assert!(f.fly_to_hover(), "the fleet reaches Hover");
    f.command_all(GroundCommand::Mission);
    assert!(f.run_until(Phase::Mission, 1.0));
    f.run(1.0);
    let inputs = f.inputs_for(0);
    (f.cores[0].clone(), inputs, f.now_us)
}

/// One tick: peers' sequences move on so their statuses are taken, not dropped as duplicates.
fn tick(core: &mut Core, inputs: &mut Inputs, now_us: &mut u64) -> usize {
    *now_us += TICK_US;
    for p in inputs.peers.iter_mut() {
        p.sequence = p.sequence.wrapping_add(1);
    }
    if let Some(l) = inputs.local_position.as_mut() {
        l.timestamp += TICK_US;
    }
    if let Some(a) = inputs.attitude.as_mut() {
        a.timestamp += TICK_US;
    }
    let out = core.step(*now_us, inputs);
    out.vehicle_commands.len() + usize::from(out.trajectory_setpoint.is_some())
}

fn bench(c: &mut Criterion) {
    for drones in [3u8, 8] {
        let (mut core, mut inputs, mut now) = in_mission(drones);
        c.bench_function(&format!("core_step_mission_{drones}_drones"), |b| {
            b.iter(|| black_box(tick(&mut core, &mut inputs, &mut now)))
        });
        assert_eq!(core.phase(), Phase::Mission);
    }
}

criterion_group!(benches, bench);

fn main() {
    let args: Vec<String> = std::env::args().collect();
    if let Some(i) = args.iter().position(|a| a == "--callgrind") {
        let n: usize = args.get(i + 1).and_then(|s| s.parse().ok()).unwrap_or(10_000);
        let (mut core, mut inputs, mut now) = in_mission(8);
        let mut sink = 0;
        for _ in 0..n {
            sink += tick(&mut core, &mut inputs, &mut now);
        }
        println!("{n} steps, {sink} messages, phase {:?}", core.phase());
        return;
    }
    benches();
    Criterion::default().configure_from_args().final_summary();
}
