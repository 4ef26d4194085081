//! A [`SitlFleet`] flying on its own thread, for harnesses: truth snapshots out on a channel,
//! each drone's marker observations to its daemon, and the first error kept for the harness.

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex, mpsc};
use std::time::{Duration, Instant};

use anyhow::Context;

use super::fleet::{SitlFleet, SitlStats};
use crate::px4::{CameraFeed, Truth};

/// How a run went, once stopped.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct RunStats {
    #[serde(flatten)]
    pub steps: SitlStats,
    pub sim_s: f64,
    pub wall_s: f64,
    /// CPU time of the simulator thread (world, sensors, links), s.
    pub cpu_s: f64,
}

impl RunStats {
    /// Simulated seconds per wall second.
    pub fn speedup(&self) -> f64 {
        if self.wall_s > 0.0 {
            self.sim_s / self.wall_s
        } else {
            0.0
        }
    }
}

pub struct SitlSim {
    truth: mpsc::Receiver<Truth>,
    stop: Arc<AtomicBool>,
    stopping: Arc<AtomicBool>,
    error: Arc<Mutex<Option<String>>>,
    thread: Option<std::thread::JoinHandle<RunStats>>,
}

fn thread_cpu_s() -> f64 {
    nix::time::clock_gettime(nix::time::ClockId::CLOCK_THREAD_CPUTIME_ID)
        .map_or(0.0, |t| t.tv_sec() as f64 + t.tv_nsec() as f64 * 1e-9)
}

impl SitlSim {
    pub fn spawn(mut fleet: SitlFleet, mut camera: Option<CameraFeed>, truth_period: Duration) -> anyhow::Result<Self> {
        let (truth_tx, truth_rx) = mpsc::channel();
        let stop = Arc::new(AtomicBool::new(false));
        let stopping = Arc::new(AtomicBool::new(false));
        let error = Arc::new(Mutex::new(None));
        let (stop_thread, stopping_thread, error_thread) =
            (Arc::clone(&stop), Arc::clone(&stopping), Arc::clone(&error));
        let period_us = truth_period.as_micros() as u64;
        let thread = std::thread::Builder::new()
            .name("slung-sitl".into())
            .spawn(move || {
                let (wall0, sim0, cpu0) = (Instant::now(), fleet.time_us(), thread_cpu_s());
                let mut next_truth_us = sim0;
                while !stop_thread.load(Ordering::Relaxed) {
                    if stopping_thread.load(Ordering::Relaxed) {
                        fleet.set_stopping();
                        if fleet.all_gone() {
                            break;
                        }
                    }
                    if let Err(e) = fleet.step() {
                        *error_thread.lock().unwrap_or_else(|p| p.into_inner()) = Some(e.to_string());
                        break;
                    }
                    let now_us = fleet.time_us();
                    let markers = &mut fleet.world_mut().outputs_mut().marker;
                    match camera.as_mut() {
                        Some(feed) => markers.drain().for_each(|obs| feed.send(&obs, now_us)),
                        None => markers.clear(),
                    }
                    if now_us >= next_truth_us {
                        next_truth_us = now_us + period_us;
                        let _ = truth_tx.send(fleet.truth());
                    }
                }
                RunStats {
                    steps: fleet.stats(),
                    sim_s: (fleet.time_us() - sim0) as f64 * 1e-6,
                    wall_s: wall0.elapsed().as_secs_f64(),
                    cpu_s: thread_cpu_s() - cpu0,
                }
            })
            .context("starting the simulator thread")?;
        Ok(Self {
            truth: truth_rx,
            stop,
            stopping,
            error,
            thread: Some(thread),
        })
    }

    /// Truth snapshots, oldest first.
    pub fn truth(&self) -> &mpsc::Receiver<Truth> {
        &self.truth
    }

    /// What stopped the simulator, if something did (an autopilot gone or silent).
    pub fn error(&self) -> Option<String> {
        self.error.lock().unwrap_or_else(|p| p.into_inner()).clone()
    }

    /// The autopilots are about to be shut down: keep their clocks running while they do, and
    /// let each drop out as its link closes (the thread ends once all have).
    pub fn autopilots_stopping(&self) {
        self.stopping.store(true, Ordering::Relaxed);
    }

    /// Stops the thread and says how the run went.
    pub fn stop(mut self) -> Option<RunStats> {
        self.stop.store(true, Ordering::Relaxed);
        self.thread.take().and_then(|t| t.join().ok())
    }
}

impl Drop for SitlSim {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}
