//! The host halves of a GPU search, per tree, in ranges of [`HOST_RANGE`] trees in parallel:
//! step 1 (`search::begin_search`: c, the normalizer, the simulation target, the root noise) before
//! the device runs, and steps 3 and 4 (`end_of_phase`, `finish_search`: the statistics and the
//! result rows) from what it read back, with the same functions as the CPU backend.

use super::layout::{self as code, SummaryRow, TreeGpu};
use crate::backend::{each_part, results_by_parts};
use crate::search::{self, ForestStats, Formula, QNorm, Results, SearchConfig, gumbel};

/// Trees per range of the host's per-tree loops around a search (one rayon task each).
pub(super) const HOST_RANGE: usize = 4096;

/// Tree `stat`'s record for a search (`search::begin_search`, the host half): c, the normalizer,
/// the simulation target, its stream for random tie-breaks; the accumulators zeroed.
fn begin_tree(stat: &mut search::TreeStat, cfg: &SearchConfig) -> TreeGpu {
    search::begin_stat(stat, cfg);
    let base = crate::rng::stream_base(cfg.seed, stat.key);
    let (shift, inv_scale) = match cfg.q_norm {
        QNorm::Moments => (stat.norm_mu, 1.0 / stat.norm_sigma),
        _ => (0.0, 1.0),
    };
    TreeGpu {
        c: stat.c,
        shift,
        inv_scale,
        sims_wanted: stat.sims_wanted,
        variance_ratio: 1.0,
        baseline: stat.baseline,
        baseline_count: stat.baseline_count,
        q_min: f32::INFINITY,
        q_max: f32::NEG_INFINITY,
        decisions: stat.decisions,
        rng_lo: base as u32,
        rng_hi: (base >> 32) as u32,
        ..TreeGpu::default()
    }
}

/// Step 1 (begin_search), the host half, for every tree: `trees[t]`, the record the device
/// starts tree `t`'s search from.
pub(super) fn begin_trees(stats: &mut ForestStats, trees: &mut [TreeGpu], cfg: &SearchConfig) {
    let parts: Vec<_> = stats
        .trees
        .chunks_mut(HOST_RANGE)
        .zip(trees.chunks_mut(HOST_RANGE))
        .collect();
    each_part(parts, |_, (stats, trees)| {
        for (stat, tr) in stats.iter_mut().zip(trees) {
            *tr = begin_tree(stat, cfg);
        }
    });
}

/// The root noise of this search for `b` trees of A = `a`, drawn on the host as the CPU draws it
/// (`begin` mixes it into the root priors and `summary` restores them): rows [eta (A), saved
/// prior (A)]. A Gumbel search's noise g goes the same way (rows [g (A), phase-start visits
/// (A)], the second half written by `begin`; kept in `stats` too). `None` for a search with
/// neither.
pub(super) fn root_noise_rows(
    stats: &mut ForestStats,
    cfg: &SearchConfig,
    b: usize,
    a: usize,
) -> Option<Vec<f32>> {
    if cfg.root_noise.is_none() && cfg.formula != Formula::Gumbel {
        return None;
    }
    let mut rows = vec![0.0f32; b * 2 * a];
    let parts: Vec<_> = rows
        .chunks_mut(HOST_RANGE * 2 * a)
        .zip(stats.chunks_mut(HOST_RANGE))
        .collect();
    each_part(parts, |_, (rows, st)| {
        for (j, stat) in st.trees.iter().enumerate() {
            let row = &mut rows[j * 2 * a..j * 2 * a + a];
            if cfg.formula == Formula::Gumbel {
                let g = &mut st.gumbel[j * a..(j + 1) * a];
                gumbel::noise(stat, cfg.seed, cfg.gumbel.noise_scale, g);
                row.copy_from_slice(g);
            } else {
                row.copy_from_slice(&search::root_noise(stat, cfg, a).unwrap_or_default());
            }
        }
    });
    Some(rows)
}

/// What a search read back: the root summary `[B, 6A + 2]` (`row` = 6A + 2 floats per tree),
/// the tree records `[B]` and `next_free` `[B]`.
pub(super) struct Finished<'a> {
    pub(super) out: &'a [f32],
    pub(super) dev: &'a [TreeGpu],
    pub(super) next_free: &'a [u32],
    pub(super) row: usize,
    /// Adaptive n_MCTS (4-1) ran on the device.
    pub(super) adaptive: bool,
    /// k of the window baseline's rings (0 without).
    pub(super) window_len: usize,
}

impl Finished<'_> {
    /// Steps 3 and 4 (end_of_phase, finish_search), the host half, for all `b` trees of A = `a`:
    /// `res` (made `[B, A]` if it is not) and `stats` from what the device read back, in ranges
    /// of trees in parallel, each into results of its own in `scratch`, then gathered.
    pub(super) fn finish(
        &self,
        stats: &mut ForestStats,
        scratch: &mut Vec<Results>,
        res: &mut Results,
        cfg: &SearchConfig,
        b: usize,
        a: usize,
    ) {
        if res.trees != b || res.actions != a {
            *res = Results::new(b, a);
        }
        let parts = stats.chunks_mut(HOST_RANGE);
        results_by_parts(parts, HOST_RANGE, scratch, res, |i, mut st, part| {
            for j in 0..st.trees.len() {
                self.finish_tree(i * HOST_RANGE + j, &mut st, j, part, cfg);
            }
        });
    }

    /// Steps 3 and 4 (end_of_phase, finish_search), the host half, for tree `t`: its statistics
    /// (`st`'s tree `j`) from the device's record, and row `j` of `res`.
    fn finish_tree(
        &self,
        t: usize,
        st: &mut search::stats::StatsChunk,
        j: usize,
        res: &mut Results,
        cfg: &SearchConfig,
    ) {
        let a = res.actions;
        let o = &self.out[t * self.row..(t + 1) * self.row];
        let d = &self.dev[t];
        let stat = &mut st.trees[j];
        stat.sims_done = d.sims_done;
        stat.return_mean = d.return_mean;
        stat.return_m2 = d.return_m2;
        stat.overflow = d.overflow;
        if self.adaptive {
            // The device's baseline update put this search's variance in the ring's next slot
            // (search::stats::update_baseline); the host's copy of the ring follows.
            let k = self.window_len;
            if k > 0 && d.baseline_count > stat.baseline_count {
                let slot = (d.baseline_count as usize - 1) % k;
                st.window[j * k + slot] = d.variance;
            }
            stat.base_done = d.base_done != 0;
            stat.variance = d.variance;
            stat.variance_ratio = d.variance_ratio;
            stat.n_adt = d.n_adt;
            stat.baseline = d.baseline;
            stat.baseline_count = d.baseline_count;
            stat.sims_wanted = d.sims_wanted;
        }
        let tau = search::temperature(&mut st.tree_mut(j), cfg);
        let row = SummaryRow { a };
        for k in 0..a {
            res.visits[j * a + k] = o[row.at(code::SUM_VISITS, k)] as u32;
            res.q[j * a + k] = o[row.at(code::SUM_Q, k)];
            res.q_norm[j * a + k] = o[row.at(code::SUM_Q_NORM, k)];
            res.explore[j * a + k] = o[row.at(code::SUM_EXPLORE, k)];
            res.prior[j * a + k] = o[row.at(code::SUM_PRIOR, k)];
        }
        res.network_value[j] = o[row.network_value()];
        let s = st.tree_mut(j);
        for (k, start) in s.phase_start.iter_mut().enumerate().take(a) {
            *start = o[row.phase_start(k)] as u32;
        }
        let plan = gumbel::RootPlan {
            noise: s.gumbel,
            phase_start: s.phase_start,
        };
        res.finish_row(
            j,
            s.stat,
            cfg,
            tau,
            o[row.root_value()],
            self.next_free[t],
            plan,
        );
        search::end_decision(s.stat, cfg);
    }
}
