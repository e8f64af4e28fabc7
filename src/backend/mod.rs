//! Executors of the search phases over the forest layout. `cpu` runs them as rayon loops over
//! ranges of trees with one batched evaluator call per simulation wave.

pub mod cpu;
pub mod gpu;

pub use cpu::CpuBackend;

/// Seconds spent in each phase of the searches run while profiling was on (summed over searches;
/// wall clock of the whole forest, so the parts add up to the search time).
#[derive(Clone, Copy, Debug, Default, PartialEq, serde::Serialize)]
pub struct PhaseTimes {
    /// Tree policy down to a leaf (step 2).
    pub select: f64,
    /// Environment step of the leaf edges and the new nodes.
    pub expand: f64,
    /// The evaluator calls (roots and leaves), with gathering their inputs and scattering outputs.
    pub evaluate: f64,
    /// Value backup along the paths (step 3), with the adaptive-n_MCTS bookkeeping.
    pub backup: f64,
    /// Everything else: steps 1 and 4 per tree, uploads and readbacks.
    pub other: f64,
}

impl PhaseTimes {
    pub fn total(&self) -> f64 {
        self.select + self.expand + self.evaluate + self.backup + self.other
    }

    /// Closes one search that took `elapsed` seconds and began when the times were `before`: what
    /// the timed phases since then do not account for goes to `other`.
    pub fn close_search(&mut self, before: PhaseTimes, elapsed: f64) {
        let timed = self.total() - before.total();
        self.other += (elapsed - timed).max(0.0);
    }

    /// Each phase's share of the total, in the order select, expand, evaluate, backup, other.
    pub fn shares(&self) -> [f64; 5] {
        let t = self.total().max(f64::MIN_POSITIVE);
        [
            self.select / t,
            self.expand / t,
            self.evaluate / t,
            self.backup / t,
            self.other / t,
        ]
    }
}
