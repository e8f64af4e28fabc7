//! Per-tree statistics the algorithm keeps besides the tree itself: the return normalizer (3-4 to
//! 3-8), the variance baseline of adaptive search (4-1), the decision counter behind the c schedule,
//! and the accumulators of the search in progress.

use super::config::{Baseline, SearchConfig};
use serde::{Deserialize, Serialize};

/// One tree's statistics (a plain record, so a GPU executor can hold the same fields per tree).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct TreeStat {
    /// Stream key of this tree for every random draw (tie-breaks, root noise, rollouts): results do
    /// not depend on which batch a tree is searched in.
    pub key: u64,
    /// t: decisions finished by this tree (drives the c schedule and the moments' bias correction).
    pub decisions: u32,
    /// Episodes this tree has started after its first (`Planner::reset_tree`): the c schedule's
    /// clock where it decays per episode (`CSchedule::per`).
    #[serde(default)]
    pub episodes: u32,
    /// Decisions taken in the tree's current episode (`Planner::advance` counts them; a new root
    /// from `set_roots` or `reset_tree` starts at 0, `Planner::set_episode_steps` sets them):
    /// where the search knows the steps left (`SearchConfig::knows_steps_left`), the episode
    /// ends `episode_limit - episode_steps` transitions below the root.
    #[serde(default)]
    pub episode_steps: u32,
    /// `sum_i w_i R_i`: exponential first moment of the per-decision mean root return R_i with
    /// weights `w_i = beta (1 - beta)^(t - i)`, started from 0 (the prior eta enters in
    /// [`TreeStat::normalizer`]; updated by (3-5)).
    #[serde(with = "crate::report::json_f32")]
    pub moment1: f32,
    /// `sum_i w_i R_i^2`: the second moment, with the same weights (3-6).
    #[serde(with = "crate::report::json_f32")]
    pub moment2: f32,
    /// Variance baseline R~_roll (4-1).
    #[serde(with = "crate::report::json_f32")]
    pub baseline: f32,
    /// How many variances the baseline has seen.
    pub baseline_count: u32,
    /// This tree's own simulations per search, in place of the config's n_MCTS (or n_base when
    /// adaptive); 0 takes the config's ([`crate::Planner::set_budgets`]).
    #[serde(default)]
    pub budget: u32,

    // ----- the search in progress -----
    /// c for this search (from the schedule at `decisions`).
    #[serde(with = "crate::report::json_f32")]
    pub c: f32,
    /// mu of the moment normalizer for this search (3-7; fixed while it runs).
    #[serde(with = "crate::report::json_f32")]
    pub norm_mu: f32,
    /// sigma of the moment normalizer for this search (3-7; fixed while it runs, at least 1e-6).
    #[serde(with = "crate::report::json_f32")]
    pub norm_sigma: f32,
    /// Simulations to run in this search (n_MCTS, or n_base plus n_adt when adaptive).
    pub sims_wanted: u32,
    /// Simulations run so far in this search.
    pub sims_done: u32,
    /// Welford accumulator over this search's root returns R_i: their mean.
    #[serde(with = "crate::report::json_f32")]
    pub return_mean: f32,
    /// Welford accumulator over this search's root returns R_i: the sum of squared deviations from
    /// the mean.
    #[serde(with = "crate::report::json_f32")]
    pub return_m2: f32,
    /// R~_t (4-1): variance of the first n_base root returns (adaptive simulations) or of all of them
    /// (fixed simulations with adaptive temperature); 0 when neither is adaptive.
    #[serde(with = "crate::report::json_f32")]
    pub variance: f32,
    /// R~_t / R~_roll after this decision's baseline update (1 when no baseline).
    #[serde(with = "crate::report::json_f32")]
    pub variance_ratio: f32,
    /// Additional simulations granted by (4-1) this search (0 when none).
    pub n_adt: u32,
    /// Min of the edge Q values of this search: the root's visited edges at its start and every
    /// edge a backup updates (min-max normalization; +inf before any).
    #[serde(with = "crate::report::json_f32")]
    pub q_min: f32,
    /// Max of the same Q values as `q_min` (-inf before any).
    #[serde(with = "crate::report::json_f32")]
    pub q_max: f32,
    /// Simulations of this search that found the tree full and stored no node.
    pub overflow: u32,
    /// Adaptive simulations: the n_base phase is over and n_adt is decided.
    pub base_done: bool,
}

impl TreeStat {
    /// Statistics of a tree that has made no decision yet, drawing from stream `key`.
    pub fn new(key: u64) -> Self {
        TreeStat {
            key,
            decisions: 0,
            episodes: 0,
            episode_steps: 0,
            moment1: 0.0,
            moment2: 0.0,
            baseline: 0.0,
            baseline_count: 0,
            budget: 0,
            c: 0.0,
            norm_mu: 0.0,
            norm_sigma: 1.0,
            sims_wanted: 0,
            sims_done: 0,
            return_mean: 0.0,
            return_m2: 0.0,
            variance: 0.0,
            variance_ratio: 1.0,
            n_adt: 0,
            q_min: f32::INFINITY,
            q_max: f32::NEG_INFINITY,
            overflow: 0,
            base_done: false,
        }
    }

    /// Adds one root return R_i to this search's accumulators (Welford).
    #[inline]
    pub fn record_return(&mut self, r: f32) {
        self.sims_done += 1;
        let n = self.sims_done as f32;
        let d = r - self.return_mean;
        self.return_mean += d / n;
        self.return_m2 += d * (r - self.return_mean);
    }

    /// Population variance of this search's root returns so far.
    pub fn return_variance(&self) -> f32 {
        if self.sims_done == 0 {
            0.0
        } else {
            (self.return_m2 / self.sims_done as f32).max(0.0)
        }
    }

    /// `(mu, sigma)` of the return normalizer before this decision's update (3-7).
    ///
    /// With bias correction, the weights seen so far sum to `W = 1 - (1 - beta)^t`; the corrected
    /// moments are `m = moment1 / W`, `v = moment2 / W`, and the prior second moment eta fills the
    /// missing weight: `sigma^2 = W (v - m^2) + (1 - W) eta`. Without it, (3-5)-(3-7) as written from
    /// `mu_0 = 0`, `nu_0 = eta`: `mu = moment1`, `nu = moment2 + (1 - beta)^t eta`.
    pub fn normalizer(&self, cfg: &SearchConfig) -> (f32, f32) {
        let decay = (1.0 - cfg.beta as f64).powi(self.decisions as i32);
        let (m1, m2, eta) = (self.moment1 as f64, self.moment2 as f64, cfg.eta as f64);
        let (mu, var) = if cfg.bias_correction {
            let w = 1.0 - decay;
            if w <= 0.0 {
                (0.0, eta)
            } else {
                let (m, v) = (m1 / w, m2 / w);
                (m, w * (v - m * m).max(0.0) + (1.0 - w) * eta)
            }
        } else {
            (m1, (m2 + decay * eta - m1 * m1).max(0.0))
        };
        (mu as f32, (var.sqrt() as f32).max(1e-6))
    }

    /// (3-4)-(3-6): folds this search's mean root return R_t into the moments.
    pub fn update_moments(&mut self, beta: f32) {
        let r = self.return_mean;
        self.moment1 = (1.0 - beta) * self.moment1 + beta * r;
        self.moment2 = (1.0 - beta) * self.moment2 + beta * r * r;
    }
}

/// Statistics of every tree of a forest: `trees` `[B]`, the windows of windowed baselines `[B, k]`
/// (empty otherwise), and the clean root priors `[B, A]` kept while root noise is mixed in.
#[derive(Clone, Debug)]
pub struct ForestStats {
    /// `[B]` each tree's statistics.
    pub trees: Vec<TreeStat>,
    /// `[B, k]` each tree's ring of its last k variances (window baseline; empty otherwise).
    pub window: Vec<f32>,
    /// k: variances per window (0 without a window baseline).
    pub window_len: usize,
    /// `[B, A]` the root priors without noise, kept while root noise is mixed in.
    pub saved_prior: Vec<f32>,
    /// `[B, A]` this search's scaled Gumbel noise g (`Formula::Gumbel`; empty otherwise).
    pub gumbel: Vec<f32>,
    /// `[B, A]` the root's visit counts when this search's Sequential Halving phase began
    /// (`Formula::Gumbel`; empty otherwise).
    pub phase_start: Vec<u32>,
    /// A: actions per node.
    pub actions: usize,
}

/// `v` in ranges of `per` rows of `width` values, as many ranges as `rows` trees make (empty
/// slices when `v` is empty: an array the configuration does not use).
fn row_chunks<T>(v: &mut [T], rows: usize, per: usize, width: usize) -> Vec<&mut [T]> {
    if v.is_empty() {
        (0..rows.div_ceil(per)).map(|_| &mut [][..]).collect()
    } else {
        v.chunks_mut(per * width).collect()
    }
}

/// Row `t` of `width` values of `v` (empty when `v` is).
fn row<T>(v: &mut [T], t: usize, width: usize) -> &mut [T] {
    if v.is_empty() {
        &mut []
    } else {
        &mut v[t * width..(t + 1) * width]
    }
}

impl ForestStats {
    /// Fresh statistics for B trees with stream keys `keys`, A actions.
    pub fn new(keys: impl IntoIterator<Item = u64>, actions: usize, cfg: &SearchConfig) -> Self {
        let trees: Vec<TreeStat> = keys.into_iter().map(TreeStat::new).collect();
        let window_len = match cfg.variance_baseline() {
            Some(Baseline::Window { k }) => k as usize,
            _ => 0,
        };
        let gumbel_len = if cfg.formula == super::Formula::Gumbel {
            trees.len() * actions
        } else {
            0
        };
        ForestStats {
            window: vec![0.0; trees.len() * window_len],
            saved_prior: vec![0.0; trees.len() * actions],
            gumbel: vec![0.0; gumbel_len],
            phase_start: vec![0; gumbel_len],
            trees,
            window_len,
            actions,
        }
    }

    /// Tree `t`'s statistics, window of past variances (`[k]`, a ring indexed by
    /// `(baseline_count - 1) % k`), saved root prior (`[A]`) and Gumbel root state (`[A]` each).
    pub fn tree_mut(&mut self, t: usize) -> TreeStatMut<'_> {
        let (k, a) = (self.window_len, self.actions);
        TreeStatMut {
            stat: &mut self.trees[t],
            window: row(&mut self.window, t, k),
            saved_prior: row(&mut self.saved_prior, t, a),
            gumbel: row(&mut self.gumbel, t, a),
            phase_start: row(&mut self.phase_start, t, a),
        }
    }

    /// Every tree's statistics as one range.
    pub fn all_mut(&mut self) -> StatsChunk<'_> {
        StatsChunk {
            trees: &mut self.trees,
            window: &mut self.window,
            saved_prior: &mut self.saved_prior,
            gumbel: &mut self.gumbel,
            phase_start: &mut self.phase_start,
            window_len: self.window_len,
            actions: self.actions,
        }
    }

    /// Splits into ranges of at most `per` trees, matching `Trees::chunks(per)`.
    pub fn chunks_mut(&mut self, per: usize) -> Vec<StatsChunk<'_>> {
        self.all_mut().chunks(per)
    }
}

/// One tree's statistics with its window, saved prior and Gumbel root state.
pub struct TreeStatMut<'a> {
    /// The tree's statistics.
    pub stat: &'a mut TreeStat,
    /// `[k]` its ring of past variances (empty without a window baseline).
    pub window: &'a mut [f32],
    /// `[A]` its root prior without noise.
    pub saved_prior: &'a mut [f32],
    /// `[A]` this search's scaled Gumbel noise (empty unless `Formula::Gumbel`).
    pub gumbel: &'a mut [f32],
    /// `[A]` the root's visits at the start of the Sequential Halving phase (empty unless
    /// `Formula::Gumbel`).
    pub phase_start: &'a mut [u32],
}

/// A range of trees' statistics (see [`ForestStats::chunks_mut`]).
pub struct StatsChunk<'a> {
    /// `[len]` the range's statistics.
    pub trees: &'a mut [TreeStat],
    /// `[len, k]` their rings of past variances (empty without a window baseline).
    pub window: &'a mut [f32],
    /// `[len, A]` their root priors without noise.
    pub saved_prior: &'a mut [f32],
    /// `[len, A]` their Gumbel noise (empty unless `Formula::Gumbel`).
    pub gumbel: &'a mut [f32],
    /// `[len, A]` their roots' visits at the phase start (empty unless `Formula::Gumbel`).
    pub phase_start: &'a mut [u32],
    window_len: usize,
    actions: usize,
}

impl<'a> StatsChunk<'a> {
    /// Number of trees in this range.
    pub fn len(&self) -> usize {
        self.trees.len()
    }

    /// No trees in this range.
    pub fn is_empty(&self) -> bool {
        self.trees.is_empty()
    }

    /// A shorter-lived borrow of the same range.
    pub fn reborrow(&mut self) -> StatsChunk<'_> {
        StatsChunk {
            trees: self.trees,
            window: self.window,
            saved_prior: self.saved_prior,
            gumbel: self.gumbel,
            phase_start: self.phase_start,
            window_len: self.window_len,
            actions: self.actions,
        }
    }

    /// Splits into consecutive ranges of at most `per` trees, matching `Trees::chunks(per)`.
    pub fn chunks(self, per: usize) -> Vec<StatsChunk<'a>> {
        let per = per.max(1);
        let (b, k, a) = (self.trees.len(), self.window_len, self.actions);
        self.trees
            .chunks_mut(per)
            .zip(row_chunks(self.window, b, per, k))
            .zip(row_chunks(self.saved_prior, b, per, a))
            .zip(row_chunks(self.gumbel, b, per, a))
            .zip(row_chunks(self.phase_start, b, per, a))
            .map(
                |((((trees, window), saved_prior), gumbel), phase_start)| StatsChunk {
                    trees,
                    window,
                    saved_prior,
                    gumbel,
                    phase_start,
                    window_len: k,
                    actions: a,
                },
            )
            .collect()
    }

    /// Tree `t` of this range.
    pub fn tree_mut(&mut self, t: usize) -> TreeStatMut<'_> {
        let (k, a) = (self.window_len, self.actions);
        TreeStatMut {
            stat: &mut self.trees[t],
            window: row(self.window, t, k),
            saved_prior: row(self.saved_prior, t, a),
            gumbel: row(self.gumbel, t, a),
            phase_start: row(self.phase_start, t, a),
        }
    }

    /// Tree `t`'s Gumbel root plan (empty slices unless `Formula::Gumbel`).
    pub fn root_plan(&self, t: usize) -> super::gumbel::RootPlan<'_> {
        let r = if self.gumbel.is_empty() {
            0..0
        } else {
            t * self.actions..(t + 1) * self.actions
        };
        super::gumbel::RootPlan {
            noise: &self.gumbel[r.clone()],
            phase_start: &self.phase_start[r],
        }
    }
}

/// Folds the variance `v` into the baseline R~_roll (4-1) and returns it.
/// All-history: `roll = (t-1)/t roll + v/t`; window: mean of the last k; exponential:
/// `roll = (1 - rate) roll + rate v` (the first variance sets it).
pub fn update_baseline(stat: &mut TreeStat, window: &mut [f32], baseline: Baseline, v: f32) -> f32 {
    stat.baseline_count += 1;
    let t = stat.baseline_count;
    stat.baseline = match baseline {
        Baseline::AllHistory => stat.baseline + (v - stat.baseline) / t as f32,
        Baseline::Exponential { rate } => {
            if t == 1 {
                v
            } else {
                (1.0 - rate) * stat.baseline + rate * v
            }
        }
        Baseline::Window { k } => {
            let k = k as usize;
            window[(t as usize - 1) % k] = v;
            let filled = (t as usize).min(k);
            window[..filled].iter().sum::<f32>() / filled as f32
        }
    };
    stat.baseline
}

/// R~_t / R~_roll, with 1 where the baseline is zero (nothing to compare against yet).
pub fn variance_ratio(variance: f32, baseline: f32) -> f32 {
    if baseline > f32::MIN_POSITIVE {
        variance / baseline
    } else if variance > f32::MIN_POSITIVE {
        f32::INFINITY
    } else {
        1.0
    }
}

/// (4-1): `n_adt = clamp(n_min * ratio, n_min, n_max)`; the additional simulations run are `n_adt`
/// only where `n_min * ratio` exceeds `n_min`, else 0. Returns `(n_adt, additional)`.
pub fn adaptive_simulations(ratio: f32, n_min: u32, n_max: u32) -> (u32, u32) {
    let raw = n_min as f32 * ratio;
    let n_adt = if raw.is_nan() {
        n_min
    } else {
        raw.clamp(n_min as f32, n_max as f32).round() as u32
    };
    let additional = if raw > n_min as f32 { n_adt } else { 0 };
    (n_adt, additional)
}

/// (4-2): `tau = exp(1 - r)` where `r < 1`, else 1.
pub fn adaptive_tau(ratio: f32) -> f32 {
    if ratio < 1.0 {
        (1.0 - ratio).exp()
    } else {
        1.0
    }
}
