//! Per-tree results of a search (the root summary), stored as flat arrays `[B]` and `[B, A]`.

use super::config::{Formula, SearchConfig, TieBreak};
use super::gumbel::{self, Edge, RootPlan};
use super::policy::{TreePolicy, mean_value};
use super::stats::TreeStat;
use crate::forest::Trees;
use crate::rng;
use serde::Serialize;

/// Calls `$callback!` with the one list of the result columns: per column its Rust name, its
/// Python name, its element type (`u32` or `f32`), its width per tree (`tree`: `[B]`, `action`:
/// `[B, A]`) and its documentation. [`Results`], [`TreeResult`], [`RESULT_COLUMNS`] and the Python
/// bindings' `PlanResult` (getters, `tree(t)`) are all generated from it, so a new column is added
/// here and nowhere else.
#[macro_export]
macro_rules! with_result_columns {
    ($callback:ident) => {
        $callback! {
            action, action, u32, tree,
                "the action taken: most root visits (ties by the tie-break rule); Gumbel: Sequential Halving's survivor";
            policy, policy, f32, action,
                "policy target pi_hat = n^tau / sum n^tau (2-13); Gumbel: the improved policy softmax(logits + sigma(completed Q))";
            visits, visit_counts, u32, action,
                "root visit counts n(root, a), what tree reuse carried over included";
            q, q, f32, action,
                "root Q, raw (the initial value where unvisited; Gumbel: the completed Q, v_mix where unvisited)";
            q_norm, q_norm, f32, action,
                "root Q normalized as the tree policy saw it ((Q - shift) * inv_scale; Gumbel: sigma of the completed Q)";
            explore, explore, f32, action,
                "exploration term per root action at the end of the search (+inf where unvisited under UCT or (3-3)); q_norm + explore is the upper bound of Fig. 3-8; Gumbel: g + ln pi";
            prior, prior, f32, action,
                "the evaluator's root prior (its argmax is the network's choice)";
            network_value, network_value, f32, tree,
                "the evaluator's value of the root, V(root)";
            root_value, root_value, f32, tree,
                "root mean value estimate V_hat (the value target)";
            return_mean, return_mean, f32, tree,
                "mean of this search's root returns R_i";
            return_var, return_var, f32, tree,
                "population variance of this search's root returns R_i";
            simulations, simulations, u32, tree,
                "simulations run by this search (differs per tree with adaptive n_MCTS)";
            n_adt, n_adt, u32, tree,
                "additional simulations of (4-1) (0 when none)";
            variance, variance, f32, tree,
                "R~_t, the root-return variance of (4-1)";
            baseline, baseline, f32, tree,
                "R~_roll, the variance baseline (4-1)";
            variance_ratio, variance_ratio, f32, tree,
                "R~_t / R~_roll";
            tau, tau, f32, tree,
                "tau used for the policy target";
            c, c, f32, tree,
                "the exploration constant c of this search";
            entropy, entropy, f32, tree,
                "H(pi_hat) in nats";
            overflow, overflow, u32, tree,
                "simulations that found the tree full";
            tree_nodes, tree_nodes, u32, tree,
                "nodes in the tree after the search";
        }
    };
}

/// A column's values per tree in [`TreeResult`]: one value, or `[A]` of them.
macro_rules! row_type {
    (tree, $t:ty) => {
        $t
    };
    (action, $t:ty) => {
        Vec<$t>
    };
}

/// The shape of a column, in symbols.
macro_rules! shape_of {
    (tree) => {
        "[B]"
    };
    (action) => {
        "[B, A]"
    };
}

/// Values per tree of a column (1 or A).
macro_rules! width_of {
    (tree, $a:expr) => {
        1
    };
    (action, $a:expr) => {
        $a
    };
}

/// Tree t's part of a column: its value, or its `[A]` row copied out.
macro_rules! row_of {
    (tree, $v:expr, $t:expr, $a:expr) => {
        $v[$t]
    };
    (action, $v:expr, $t:expr, $a:expr) => {
        $v[$t * $a..($t + 1) * $a].to_vec()
    };
}

/// What [`RESULT_COLUMNS`] says of a column.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct ResultColumn {
    /// The field of [`Results`] and [`TreeResult`].
    pub name: &'static str,
    /// Its name in Python (`PlanResult`, `tree(t)`).
    pub python: &'static str,
    /// `u32` or `f32` (int64 and float32 in Python).
    pub dtype: &'static str,
    /// `[B]` or `[B, A]`.
    pub shape: &'static str,
    /// What it holds.
    pub doc: &'static str,
}

macro_rules! declare_results {
    ($( $name:ident, $py:ident, $ty:ident, $w:ident, $doc:literal; )*) => {
        /// Results of one search over B trees with A actions. Row t of a `[B, A]` array is tree
        /// t. The columns are declared once, in [`with_result_columns!`].
        #[derive(Clone, Debug, Default)]
        pub struct Results {
            /// B: trees.
            pub trees: usize,
            /// A: actions per node.
            pub actions: usize,
            $(
                #[doc = concat!("`", shape_of!($w), "` ", $doc, ".")]
                pub $name: Vec<$ty>,
            )*
        }

        /// One tree's row of [`Results`] (each `[A]` array its row).
        #[derive(Clone, Debug, PartialEq, Serialize)]
        pub struct TreeResult {
            $(
                #[doc = concat!($doc, ".")]
                pub $name: row_type!($w, $ty),
            )*
        }

        /// Every result column: name, Python name, type, shape and meaning.
        pub const RESULT_COLUMNS: &[ResultColumn] = &[
            $(
                ResultColumn {
                    name: stringify!($name),
                    python: stringify!($py),
                    dtype: stringify!($ty),
                    shape: shape_of!($w),
                    doc: $doc,
                },
            )*
        ];

        impl Results {
            /// Zeroed results for B trees and A actions.
            pub fn new(trees: usize, actions: usize) -> Self {
                Results {
                    trees,
                    actions,
                    $( $name: vec![Default::default(); trees * width_of!($w, actions)], )*
                }
            }

            /// Every array with its values per tree (1 or A).
            fn columns_mut(&mut self) -> Vec<Column<'_>> {
                let a = self.actions;
                vec![ $( Column::from((&mut self.$name, width_of!($w, a))), )* ]
            }

            /// These results over the first `a` actions only (each `[B, A]` array cut to
            /// `[B, a]`): a search with chance nodes has W = max(A, C) edges per node, and its
            /// results are over its A actions.
            pub fn narrowed(&self, a: usize) -> Results {
                let w = self.actions;
                Results {
                    trees: self.trees,
                    actions: a,
                    $( $name: narrow_rows(&self.$name, width_of!($w, w), width_of!($w, a)), )*
                }
            }

            /// Tree t's row, copied out.
            pub fn tree(&self, t: usize) -> TreeResult {
                let a = self.actions;
                TreeResult {
                    $( $name: row_of!($w, self.$name, t, a), )*
                }
            }
        }
    };
}

with_result_columns!(declare_results);

/// The first `to` of every row of `from` values.
fn narrow_rows<T: Copy>(v: &[T], from: usize, to: usize) -> Vec<T> {
    v.chunks(from)
        .flat_map(|r| r[..to].iter().copied())
        .collect()
}

/// One array of [`Results`] and its values per tree.
enum Column<'a> {
    U32(&'a mut Vec<u32>, usize),
    F32(&'a mut Vec<f32>, usize),
}

impl<'a> From<(&'a mut Vec<u32>, usize)> for Column<'a> {
    fn from((v, w): (&'a mut Vec<u32>, usize)) -> Self {
        Column::U32(v, w)
    }
}

impl<'a> From<(&'a mut Vec<f32>, usize)> for Column<'a> {
    fn from((v, w): (&'a mut Vec<f32>, usize)) -> Self {
        Column::F32(v, w)
    }
}

impl Results {
    /// Copies every row of `part` (results of the same A) into rows `start..start + part.trees`:
    /// an executor fills ranges of trees in parallel, each into a `Results` of its own.
    pub fn copy_rows(&mut self, start: usize, part: &mut Results) {
        assert!(
            part.actions == self.actions && start + part.trees <= self.trees,
            "copy_rows: {} rows of A = {} at row {start} do not fit {} rows of A = {}",
            part.trees,
            part.actions,
            self.trees,
            self.actions
        );
        fn copy<T: Copy>(dst: &mut [T], src: &[T], start: usize, len: usize, w: usize) {
            dst[start * w..(start + len) * w].copy_from_slice(&src[..len * w]);
        }
        let len = part.trees;
        for (dst, src) in self.columns_mut().into_iter().zip(part.columns_mut()) {
            match (dst, src) {
                (Column::U32(d, w), Column::U32(s, _)) => copy(d, s, start, len, w),
                (Column::F32(d, w), Column::F32(s, _)) => copy(d, s, start, len, w),
                _ => unreachable!("both lists come from columns_mut"),
            }
        }
    }

    /// Writes tree `t`'s root summary from its tree (a single-tree range), statistics and, for
    /// Gumbel, its root plan.
    pub fn summarize(
        &mut self,
        t: usize,
        tree: &Trees,
        stat: &TreeStat,
        cfg: &SearchConfig,
        tau: f32,
        plan: RootPlan,
    ) {
        let a = self.actions;
        let (policy, q_init) = TreePolicy::new(cfg, stat).at_node(tree, 0);
        let n_s = tree.node_visits[0];
        for k in 0..a {
            let (n_sa, w, p) = (tree.edge_visits[k], tree.edge_value_sum[k], tree.prior[k]);
            let (q, qn, u) = policy.edge_terms(n_s, n_sa, w, p, q_init);
            self.visits[t * a + k] = n_sa;
            self.q[t * a + k] = q;
            self.q_norm[t * a + k] = qn;
            self.explore[t * a + k] = u;
            self.prior[t * a + k] = p;
        }
        self.network_value[t] = tree.raw_value[0];
        self.finish_row(
            t,
            stat,
            cfg,
            tau,
            mean_value(tree, 0),
            tree.next_free[0],
            plan,
        );
    }

    /// The rest of row `t` once its per-action arrays (visits, Q, ..., prior) and `network_value`
    /// are written: the action, pi_hat (2-13) or Gumbel's improved policy, its entropy, and the
    /// tree's statistics. Shared by every executor.
    #[allow(clippy::too_many_arguments)]
    pub fn finish_row(
        &mut self,
        t: usize,
        stat: &TreeStat,
        cfg: &SearchConfig,
        tau: f32,
        root_value: f32,
        nodes: u32,
        plan: RootPlan,
    ) {
        let row = t * self.actions..(t + 1) * self.actions;
        if cfg.formula == Formula::Gumbel {
            self.gumbel_row(t, cfg, plan);
        } else {
            let visits = &self.visits[row.clone()];
            self.action[t] =
                most_visited(visits, cfg.tie_break, cfg.seed, stat.key, stat.decisions);
            policy_target(visits, tau, &mut self.policy[row.clone()]);
        }
        self.entropy[t] = entropy(&self.policy[row]);
        self.root_value[t] = root_value;
        self.return_mean[t] = stat.return_mean;
        self.return_var[t] = stat.return_variance();
        self.simulations[t] = stat.sims_done;
        self.n_adt[t] = stat.n_adt;
        self.variance[t] = stat.variance;
        self.baseline[t] = stat.baseline;
        self.variance_ratio[t] = stat.variance_ratio;
        self.tau[t] = tau;
        self.c[t] = stat.c;
        self.overflow[t] = stat.overflow;
        self.tree_nodes[t] = nodes;
    }
}

impl Results {
    /// Row `t` of a Gumbel search, from its visits, raw Q (read where visited), priors and network
    /// value: the survivor, the improved policy, and the completed Q, sigma and `g + ln pi` in place
    /// of Q, normalized Q and the exploration term.
    fn gumbel_row(&mut self, t: usize, cfg: &SearchConfig, plan: RootPlan) {
        let a = self.actions;
        let row = t * a..(t + 1) * a;
        let (p, v_hat) = (&cfg.gumbel, self.network_value[t]);
        let (visits, q, prior) = (
            &self.visits[row.clone()],
            &self.q[row.clone()],
            &self.prior[row.clone()],
        );
        let edge = |k: usize| Edge {
            visits: visits[k],
            q: q[k],
            prior: prior[k],
            legal: true,
        };
        let (policy, q_out) = (&mut self.policy[row.clone()], &mut self.q_norm[row.clone()]);
        let (explore, action) = (&mut self.explore[row.clone()], &mut self.action[t]);
        let completed = gumbel::with_edges(a, edge, |edges| {
            let c = gumbel::Completed::new(edges, v_hat, p);
            *action = gumbel::chosen_action(edges, &c, plan);
            gumbel::improved_policy(edges, &c, policy);
            for (k, &e) in edges.iter().enumerate() {
                q_out[k] = c.sigma(e);
                explore[k] = plan.g(k) + gumbel::logit(e.prior);
            }
            c
        });
        for k in row {
            let e = Edge {
                visits: self.visits[k],
                q: self.q[k],
                prior: self.prior[k],
                legal: true,
            };
            self.q[k] = completed.completed(e);
        }
    }
}

/// The most visited action; ties go to the lowest index or, with `TieBreak::Random`, a seeded draw.
pub fn most_visited(visits: &[u32], tie: TieBreak, seed: u64, key: u64, decision: u32) -> u32 {
    let max = visits.iter().copied().max().unwrap_or(0);
    let tied = visits.iter().filter(|&&v| v == max).count() as u32;
    let pick = match tie {
        TieBreak::Lowest => 0,
        TieBreak::Random => rng::below(seed, key ^ 0x5bd1_e995, decision as u64, tied),
    };
    visits
        .iter()
        .enumerate()
        .filter(|&(_, &v)| v == max)
        .nth(pick as usize)
        .map_or(0, |(a, _)| a as u32)
}

/// (2-13): `pi_hat(a) = n(a)^tau / sum_b n(b)^tau`, computed as `exp(tau ln(n / n_max))` so large
/// tau cannot overflow. All-zero counts give a uniform target.
pub fn policy_target(visits: &[u32], tau: f32, out: &mut [f32]) {
    let max = visits.iter().copied().max().unwrap_or(0);
    if max == 0 {
        out.fill(1.0 / out.len() as f32);
        return;
    }
    let mut sum = 0.0f32;
    for (o, &n) in out.iter_mut().zip(visits) {
        *o = if n == 0 {
            0.0
        } else if tau == 1.0 {
            n as f32
        } else {
            (tau * (n as f32 / max as f32).ln()).exp()
        };
        sum += *o;
    }
    for o in out.iter_mut() {
        *o /= sum;
    }
}

/// An action per tree drawn from its root visit counts at `temperature` (mctx's `muzero_policy`:
/// `p(a) = n(a)^(1/T) / sum_b n(b)^(1/T)`, its softmax of `log n / T`): `visits` `[B, A]`, one
/// uniform draw per tree t (53 bits of `rng::bits(seed, t, 0)`) against the row's cumulative sums
/// (an unvisited action is never drawn). `temperature` 0: the most visited action, the first of
/// ties ([`most_visited`]). A row without visits gives action 0. Returns `[B]`; a temperature
/// that is negative or not finite is an error.
pub fn draw_by_visits(
    visits: &[u32],
    a: usize,
    temperature: f64,
    seed: u64,
) -> crate::error::Result<Vec<u32>> {
    if !(temperature >= 0.0 && temperature.is_finite()) {
        return Err(crate::error::Error::config(format!(
            "temperature must be a finite number >= 0, got {temperature}"
        )));
    }
    let a = a.max(1);
    let mut cum = vec![0.0f64; a];
    Ok(visits
        .chunks_exact(a)
        .enumerate()
        .map(|(t, row)| {
            let max = row.iter().copied().max().unwrap_or(0);
            if temperature == 0.0 || max == 0 {
                return most_visited(row, TieBreak::Lowest, seed, 0, 0);
            }
            let mut total = 0.0f64;
            for (c, &n) in cum.iter_mut().zip(row) {
                // n^(1/T) scaled by max^(1/T), so a large count at a small T cannot overflow.
                total += match (n, temperature == 1.0) {
                    (0, _) => 0.0,
                    (_, true) => n as f64,
                    _ => (n as f64 / max as f64).powf(1.0 / temperature),
                };
                *c = total;
            }
            let u = (rng::bits(seed, t as u64, 0) >> 11) as f64 / (1u64 << 53) as f64 * total;
            cum.iter().position(|&c| c > u).unwrap_or(a - 1) as u32
        })
        .collect())
}

/// Shannon entropy in nats, `-sum p ln p`.
pub fn entropy(p: &[f32]) -> f32 {
    -p.iter()
        .filter(|&&x| x > 0.0)
        .map(|&x| x * x.ln())
        .sum::<f32>()
}

#[cfg(test)]
mod tests {
    use super::draw_by_visits;

    /// Frequencies of the drawn actions over `b` copies of `row` at `temperature`.
    fn frequencies(row: &[u32], temperature: f64, b: usize) -> Vec<f64> {
        let visits: Vec<u32> = (0..b).flat_map(|_| row.iter().copied()).collect();
        let mut f = vec![0.0; row.len()];
        for k in draw_by_visits(&visits, row.len(), temperature, 11).unwrap() {
            f[k as usize] += 1.0 / b as f64;
        }
        f
    }

    #[test]
    fn draws_follow_the_visits_at_the_temperature() {
        let row = [0, 1, 3, 0, 6];
        let b = 40_000;
        for (temperature, power) in [(1.0, 1.0), (0.5, 2.0), (2.0, 0.5)] {
            let w: Vec<f64> = row.iter().map(|&n| (n as f64).powf(power)).collect();
            let sum: f64 = w.iter().sum();
            for (k, f) in frequencies(&row, temperature, b).into_iter().enumerate() {
                let p = w[k] / sum;
                // Four standard errors of a frequency over b draws.
                let tol = 4.0 * (p * (1.0 - p) / b as f64).sqrt();
                assert!(
                    (f - p).abs() <= tol,
                    "T {temperature}, action {k}: {f} against {p}"
                );
                if row[k] == 0 {
                    assert_eq!(f, 0.0, "an unvisited action was drawn");
                }
            }
        }
    }

    #[test]
    fn temperature_zero_takes_the_first_most_visited_and_no_visits_give_action_0() {
        let visits = [2, 5, 5, 1, /* */ 0, 0, 0, 0, /* */ 0, 0, 0, 9];
        assert_eq!(draw_by_visits(&visits, 4, 0.0, 3).unwrap(), vec![1, 0, 3]);
        assert_eq!(draw_by_visits(&visits, 4, 1.0, 3).unwrap()[1..], [0, 3]);
        for bad in [-1.0, f64::NAN, f64::INFINITY] {
            let err = draw_by_visits(&visits, 4, bad, 3).unwrap_err().to_string();
            assert!(
                err.contains("temperature must be a finite number >= 0"),
                "{err}"
            );
        }
    }
}
