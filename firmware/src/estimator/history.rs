//! A fixed-capacity ring of past prediction steps, for measurements that arrive late.
//!
//! Each step keeps the state before it and the input that drove it, so a late measurement can
//! be applied where it was captured and the steps after it replayed.

use super::predict::PredictInput;
use super::state::{Cov, LoadState};

/// The filter at one instant.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Snapshot {
    pub time_us: u64,
    pub x: LoadState,
    pub p: Cov,
}

/// One prediction step: from `before.time_us` to `input.timestamp_us()`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Step {
    pub before: Snapshot,
    pub input: PredictInput,
}

/// Ring buffer of the last `H` steps, oldest first.
#[derive(Clone, Debug)]
pub struct History<const H: usize> {
    steps: [Option<Step>; H],
    start: usize,
    len: usize,
}

impl<const H: usize> Default for History<H> {
    fn default() -> Self {
        Self {
            steps: [None; H],
            start: 0,
            len: 0,
        }
    }
}

impl<const H: usize> History<H> {
    pub fn len(&self) -> usize {
        self.len
    }

    pub fn is_empty(&self) -> bool {
        self.len == 0
    }

    pub fn clear(&mut self) {
        *self = Self::default();
    }

    /// Appends a step, dropping the oldest when full.
    pub fn push(&mut self, step: Step) {
        if H == 0 {
            return;
        }
        if self.len == H {
            self.start = (self.start + 1) % H;
            self.len -= 1;
        }
        self.steps[(self.start + self.len) % H] = Some(step);
        self.len += 1;
    }

    /// The `i`-th oldest step.
    pub fn get(&self, i: usize) -> Option<&Step> {
        if i >= self.len {
            return None;
        }
        self.steps[(self.start + i) % H].as_ref()
    }

    pub fn get_mut(&mut self, i: usize) -> Option<&mut Step> {
        if i >= self.len {
            return None;
        }
        self.steps[(self.start + i) % H].as_mut()
    }

    /// The step boundary nearest to `time_us`: `Some(i)` means just before step `i`; `None`
    /// when `time_us` is older than the whole history. `Some(len)` means the present.
    pub fn nearest_boundary(&self, time_us: u64) -> Option<usize> {
        let oldest = self.get(0)?;
        if time_us < oldest.before.time_us {
            return None;
        }
        for i in 0..self.len {
            let step = self.get(i)?;
            let end = step.input.timestamp_us();
            if time_us < end {
                let nearer_start = time_us - step.before.time_us <= end - time_us;
                return Some(if nearer_start { i } else { i + 1 });
            }
        }
        Some(self.len)
    }
}
