//! The algorithm, per tree: the one place it is written down. Executors (`backend::cpu`, and the
//! WGSL passes of the GPU backend) run these steps for all trees at once.
//!
//! One search of one tree:
//! 1. [`begin_search`]: c from the schedule, the simulation target (n_MCTS, or n_base when adaptive),
//!    fresh accumulators, optional root noise;
//! 2. simulations, each the four phases: [`policy::TreePolicy::select`] (walk to a leaf),
//!    [`expand::expand`] (store the environment step), evaluate (batched by the executor, stored by
//!    [`expand::store_evaluation`]), [`backup::backup`] (returns up to the root);
//! 3. [`end_of_phase`] when a tree has run its target: adaptive search (4-1) decides n_adt once and
//!    may extend the target;
//! 4. [`finish_search`]: temperature (fixed or 4-2), the root summary into [`results::Results`], the
//!    return-normalizer update (3-4 to 3-6), and the decision count.
//!
//! Tree reuse between decisions is `forest::Trees::reroot`.

pub mod backup;
pub mod config;
pub mod expand;
pub mod gumbel;
pub mod policy;
pub mod results;
pub mod stats;

pub use config::{
    Baseline, CSchedule, DecayUnit, Formula, GumbelParams, QInit, QNorm, RootNoise, SearchConfig,
    Simulations, Temperature, TieBreak,
};
pub use policy::{Leaf, LeafKind, TreePolicy};
pub use results::{RESULT_COLUMNS, ResultColumn, Results, TreeResult, draw_by_visits};
pub use stats::{ForestStats, TreeStat, TreeStatMut};

use crate::forest::Trees;
use crate::rng;

/// Step 1, the half that needs no tree (an executor that keeps its trees elsewhere, e.g. on a GPU,
/// runs this on the host): c from the schedule, the normalizer of this search, fresh accumulators
/// and the simulation target (n_MCTS, or n_base when adaptive).
pub fn begin_stat(stat: &mut TreeStat, cfg: &SearchConfig) {
    stat.c = cfg.c.at_tree(stat.decisions, stat.episodes);
    (stat.norm_mu, stat.norm_sigma) = stat.normalizer(cfg);
    stat.sims_done = 0;
    stat.return_mean = 0.0;
    stat.return_m2 = 0.0;
    stat.variance = 0.0;
    stat.variance_ratio = 1.0;
    stat.n_adt = 0;
    stat.overflow = 0;
    stat.base_done = false;
    stat.sims_wanted = cfg.simulations.first_phase(stat.budget);
    stat.q_min = f32::INFINITY;
    stat.q_max = f32::NEG_INFINITY;
}

/// Step 1 for one tree (a single-tree range) whose root has been evaluated.
pub fn begin_search(tree: &mut Trees, s: &mut TreeStatMut, cfg: &SearchConfig) {
    let stat = &mut *s.stat;
    begin_stat(stat, cfg);
    // Min-max normalization starts from the root's visited edges (reuse carries Q values over).
    let a = tree.actions;
    (stat.q_min, stat.q_max) = policy::visited_q_range(tree, 0, stat.q_min, stat.q_max);
    if cfg.formula == Formula::Gumbel {
        gumbel::noise(stat, cfg.seed, cfg.gumbel.noise_scale, s.gumbel);
        s.phase_start.copy_from_slice(&tree.edge_visits[..a]);
    }
    if let Some(eta) = root_noise(stat, cfg, a) {
        s.saved_prior.copy_from_slice(&tree.prior[..a]);
        let fraction = cfg.root_noise.map_or(0.0, |n| n.fraction);
        for (p, e) in tree.prior[..a].iter_mut().zip(eta) {
            *p = mix_noise(*p, e, fraction);
        }
        // Noise is zero on illegal actions (renormalized over the legal ones).
        if tree.child[..a].contains(&crate::forest::ILLEGAL) {
            let legal: Vec<bool> = tree.child[..a]
                .iter()
                .map(|&c| c != crate::forest::ILLEGAL)
                .collect();
            expand::apply_mask(tree, 0, &legal);
        }
    }
}

/// This search's Dirichlet root noise eta `[A]` for the tree of `stat` (`None` without
/// `root_noise`): one stream per (tree key, decision), so a tree draws the same noise in any batch
/// and on either executor (the GPU executor uploads it; `shaders/summary.wgsl` `begin` mixes it).
pub fn root_noise(stat: &TreeStat, cfg: &SearchConfig, a: usize) -> Option<Vec<f32>> {
    let noise = cfg.root_noise?;
    let mut draw = rng::Stream::new(
        cfg.seed ^ 0xd1e7,
        stat.key.wrapping_mul(1 << 20) ^ stat.decisions as u64,
    );
    let mut eta = vec![0.0f32; a];
    draw.dirichlet(noise.alpha as f64, &mut eta);
    Some(eta)
}

/// The root prior with noise: `(1 - fraction) p + fraction eta` (in this operation order on both
/// executors).
#[inline]
pub fn mix_noise(p: f32, eta: f32, fraction: f32) -> f32 {
    (1.0 - fraction) * p + fraction * eta
}

/// The stream key of a leaf for randomized evaluators ([`crate::eval::Leaves::keys`]): unique per
/// (tree key, decision, simulation), `sim = u32::MAX` for the root's own evaluation, so a tree's
/// evaluations do not depend on its batch or its executor.
#[inline]
pub fn leaf_key(tree_key: u64, decision: u32, sim: u32) -> u64 {
    rng::mix64(tree_key ^ rng::mix64(((decision as u64) << 32) | sim as u64))
}

/// The most simulations any tree of `stats` can run in one search: its budget (or the config's
/// n_MCTS or n_base), plus n_max when adaptive. An executor that plans its passes ahead (the GPU's)
/// runs this many.
pub fn max_simulations(stats: &ForestStats, cfg: &SearchConfig) -> u32 {
    let sims = cfg.simulations;
    let first = stats.trees.iter().map(|s| sims.first_phase(s.budget)).max();
    first.unwrap_or_else(|| sims.first_phase(0)) + sims.extension_max()
}

/// The tree still has simulations to run in this search.
#[inline]
pub fn wants_simulation(stat: &TreeStat) -> bool {
    stat.sims_done < stat.sims_wanted
}

/// Step 3: called when a tree has run `sims_wanted`. With adaptive simulations and the n_base phase
/// just over, computes R~_t, updates the baseline and grants n_adt more (4-1); a Gumbel search
/// then starts a new Sequential Halving phase from the root's visits now. Returns `true` when the
/// tree has more simulations to run.
pub fn end_of_phase(tree: &Trees, s: &mut TreeStatMut, cfg: &SearchConfig) -> bool {
    let stat = &mut *s.stat;
    if let Simulations::Adaptive {
        n_min,
        n_max,
        baseline,
        ..
    } = cfg.simulations
        && !stat.base_done
    {
        stat.base_done = true;
        stat.variance = stat.return_variance();
        let roll = stats::update_baseline(stat, s.window, baseline, stat.variance);
        stat.variance_ratio = stats::variance_ratio(stat.variance, roll);
        let (_, extra) = stats::adaptive_simulations(stat.variance_ratio, n_min, n_max);
        stat.n_adt = extra;
        stat.sims_wanted += extra;
        if extra > 0 && cfg.formula == Formula::Gumbel {
            s.phase_start
                .copy_from_slice(&tree.edge_visits[..tree.actions]);
        }
        return extra > 0;
    }
    false
}

/// Step 4, the temperature: fixed, or (4-2) from the variance ratio; with fixed simulations the
/// variance of this search's returns updates the baseline here (adaptive ones did at step 3).
pub fn temperature(s: &mut TreeStatMut, cfg: &SearchConfig) -> f32 {
    let stat = &mut *s.stat;
    match cfg.temperature {
        Temperature::Fixed { tau } => tau,
        Temperature::Adaptive { baseline } => {
            if !matches!(cfg.simulations, Simulations::Adaptive { .. }) {
                stat.variance = stat.return_variance();
                let roll = stats::update_baseline(stat, s.window, baseline, stat.variance);
                stat.variance_ratio = stats::variance_ratio(stat.variance, roll);
            }
            stats::adaptive_tau(stat.variance_ratio)
        }
    }
}

/// Step 4, after the root summary: the return-normalizer update (3-4 to 3-6) and the decision count.
pub fn end_decision(stat: &mut TreeStat, cfg: &SearchConfig) {
    if stat.sims_done > 0 {
        stat.update_moments(cfg.beta);
    }
    stat.decisions += 1;
}

/// Step 4 for one tree: writes row `t` of `results`, updates the normalizer and counts the decision.
pub fn finish_search(
    tree: &mut Trees,
    s: &mut TreeStatMut,
    cfg: &SearchConfig,
    results: &mut Results,
    t: usize,
) {
    let a = tree.actions;
    let tau = temperature(s, cfg);
    if cfg.root_noise.is_some() {
        tree.prior[..a].copy_from_slice(s.saved_prior);
    }
    let plan = gumbel::RootPlan {
        noise: s.gumbel,
        phase_start: s.phase_start,
    };
    results.summarize(t, tree, s.stat, cfg, tau, plan);
    end_decision(s.stat, cfg);
}
