//! The core never touches the heap: a counting allocator sees no allocation during steps.
mod common;

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;

use common::Fleet;
use slung_firmware::{GroundCommand, Phase};

struct Counting;

// Per thread, because the test harness's own threads allocate while a step runs.
thread_local! {
    static ALLOCATIONS: Cell<usize> = const { Cell::new(0) };
}

fn count_allocation() {
    // A thread being torn down has no counter left; it is not the test's thread.
    let _ = ALLOCATIONS.try_with(|n| n.set(n.get() + 1));
}

fn allocations_so_far() -> usize {
    ALLOCATIONS.with(Cell::get)
}

// SAFETY: forwards to the system allocator unchanged; only counts calls.
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        count_allocation();
        // SAFETY: same layout contract as the caller's.
        unsafe { System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        // SAFETY: `ptr` came from `System.alloc` with this layout.
        unsafe { System.dealloc(ptr, layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        count_allocation();
        // SAFETY: as for `alloc` and `dealloc`.
        unsafe { System.realloc(ptr, layout, new_size) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

#[test]
fn step_makes_zero_heap_allocations_in_every_phase() {
    let before = allocations_so_far();
    std::hint::black_box(Box::new(0u64));
    assert_eq!(
        allocations_so_far() - before,
        1,
        "the counter must see this thread's allocations"
    );

    let mut fleet = Fleet::new(3);
    let mut steps = 0usize;
    let mut allocations = 0usize;
    let mut measure = |fleet: &mut Fleet, seconds: f32| {
        for _ in 0..(seconds * 100.0) as usize {
            fleet.now_us += common::TICK_US;
            for i in 0..fleet.n() {
                let inputs = fleet.inputs_for(i);
                let now = fleet.now_us;
                let before = allocations_so_far();
                let out = fleet.cores[i].step(now, &inputs);
                allocations += allocations_so_far() - before;
                steps += 1;
                if let Some(s) = out.peer_status {
                    fleet.statuses[i] = Some(s);
                }
                fleet.px4[i].receive(out);
            }
        }
    };
    measure(&mut fleet, 0.5);
    fleet.command_all(GroundCommand::Start);
    measure(&mut fleet, 40.0);
    assert!(fleet.cores.iter().all(|c| c.phase() == Phase::Hover));
    fleet.command_all(GroundCommand::Mission);
    measure(&mut fleet, 5.0);
    fleet.command_all(GroundCommand::Hold);
    measure(&mut fleet, 1.0);
    fleet.command_all(GroundCommand::Land);
    measure(&mut fleet, 40.0);
    assert!(steps > 20_000);
    assert_eq!(allocations, 0, "{allocations} allocations in {steps} steps");
}
