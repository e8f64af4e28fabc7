//! Per-tree results of a search (the root summary), stored as flat arrays `[B]` and `[B, A]`.

use super::config::{Formula, SearchConfig, TieBreak};
use super::gumbel::{self, Edge, RootPlan};
use super::policy::{TreePolicy, mean_value};
use super::stats::TreeStat;
use crate::forest::Trees;
use crate::rng;
use serde::Serialize;

/// Results of one search over B trees with A actions. Row t of a `[B, A]` array is tree t.
#[derive(Clone, Debug, Default)]
pub struct Results {
    /// B: trees.
    pub trees: usize,
    /// A: actions per node.
    pub actions: usize,
    /// `[B]` the action taken: most root visits (ties by the tie-break rule); Gumbel: Sequential
    /// Halving's survivor.
    pub action: Vec<u32>,
    /// `[B, A]` policy target pi_hat = n^tau / sum n^tau (2-13); Gumbel: the improved policy
    /// softmax(logits + sigma(completed Q)).
    pub policy: Vec<f32>,
    /// `[B, A]` root visit counts n(root, a), what reuse carried over included.
    pub visits: Vec<u32>,
    /// `[B, A]` root Q, raw (the initial value where unvisited; Gumbel: the completed Q, v_mix
    /// where unvisited).
    pub q: Vec<f32>,
    /// `[B, A]` root Q normalized as the tree policy saw it (`(Q - shift) * inv_scale`; Gumbel:
    /// sigma of the completed Q).
    pub q_norm: Vec<f32>,
    /// `[B, A]` exploration term per root action at the end of the search (+inf where unvisited
    /// under UCT or (3-3)); `q_norm + explore` is the upper bound of Fig. 3-8. Gumbel: `g + ln pi`,
    /// so `q_norm + explore` is Sequential Halving's score.
    pub explore: Vec<f32>,
    /// `[B, A]` the evaluator's root prior (its argmax is the network's choice).
    pub prior: Vec<f32>,
    /// `[B]` the evaluator's value of the root, V(root).
    pub network_value: Vec<f32>,
    /// `[B]` root mean value estimate V_hat (the value target).
    pub root_value: Vec<f32>,
    /// `[B]` mean of this search's root returns R_i.
    pub return_mean: Vec<f32>,
    /// `[B]` population variance of this search's root returns R_i.
    pub return_var: Vec<f32>,
    /// `[B]` simulations run by this search.
    pub simulations: Vec<u32>,
    /// `[B]` additional simulations of (4-1) (0 when none).
    pub n_adt: Vec<u32>,
    /// `[B]` R~_t, the root-return variance of (4-1).
    pub variance: Vec<f32>,
    /// `[B]` R~_roll, the variance baseline.
    pub baseline: Vec<f32>,
    /// `[B]` R~_t / R~_roll.
    pub variance_ratio: Vec<f32>,
    /// `[B]` tau used for the policy target.
    pub tau: Vec<f32>,
    /// `[B]` c used by this search.
    pub c: Vec<f32>,
    /// `[B]` H(pi_hat) in nats.
    pub entropy: Vec<f32>,
    /// `[B]` simulations that found the tree full.
    pub overflow: Vec<u32>,
    /// `[B]` nodes in the tree after the search.
    pub tree_nodes: Vec<u32>,
}

/// One array of [`Results`] and its values per tree.
enum Column<'a> {
    U32(&'a mut Vec<u32>, usize),
    F32(&'a mut Vec<f32>, usize),
}

/// One tree's row of [`Results`].
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct TreeResult {
    /// The action taken ([`Results::action`]).
    pub action: u32,
    /// `[A]` policy target pi_hat (2-13).
    pub policy: Vec<f32>,
    /// `[A]` root visit counts.
    pub visits: Vec<u32>,
    /// `[A]` root Q, raw.
    pub q: Vec<f32>,
    /// `[A]` root Q, normalized.
    pub q_norm: Vec<f32>,
    /// `[A]` exploration term per root action.
    pub explore: Vec<f32>,
    /// `[A]` the evaluator's root prior.
    pub prior: Vec<f32>,
    /// The evaluator's value of the root.
    pub network_value: f32,
    /// Root mean value estimate V_hat.
    pub root_value: f32,
    /// Mean of the root returns R_i.
    pub return_mean: f32,
    /// Population variance of the root returns R_i.
    pub return_var: f32,
    /// Simulations run.
    pub simulations: u32,
    /// Additional simulations of (4-1).
    pub n_adt: u32,
    /// R~_t (4-1).
    pub variance: f32,
    /// R~_roll (4-1).
    pub baseline: f32,
    /// R~_t / R~_roll.
    pub variance_ratio: f32,
    /// tau used.
    pub tau: f32,
    /// c used.
    pub c: f32,
    /// H(pi_hat) in nats.
    pub entropy: f32,
    /// Simulations that found the tree full.
    pub overflow: u32,
    /// Nodes in the tree after the search.
    pub tree_nodes: u32,
}

impl Results {
    /// Zeroed results for B trees and A actions.
    pub fn new(trees: usize, actions: usize) -> Self {
        let ba = trees * actions;
        Results {
            trees,
            actions,
            action: vec![0; trees],
            policy: vec![0.0; ba],
            visits: vec![0; ba],
            q: vec![0.0; ba],
            q_norm: vec![0.0; ba],
            explore: vec![0.0; ba],
            prior: vec![0.0; ba],
            network_value: vec![0.0; trees],
            root_value: vec![0.0; trees],
            return_mean: vec![0.0; trees],
            return_var: vec![0.0; trees],
            simulations: vec![0; trees],
            n_adt: vec![0; trees],
            variance: vec![0.0; trees],
            baseline: vec![0.0; trees],
            variance_ratio: vec![0.0; trees],
            tau: vec![0.0; trees],
            c: vec![0.0; trees],
            entropy: vec![0.0; trees],
            overflow: vec![0; trees],
            tree_nodes: vec![0; trees],
        }
    }

    /// Every array with its values per tree (1 or A). The destructuring names every field, so a
    /// new array that is not listed here does not compile.
    fn columns_mut(&mut self) -> [Column<'_>; 21] {
        let Results {
            trees: _,
            actions,
            action,
            policy,
            visits,
            q,
            q_norm,
            explore,
            prior,
            network_value,
            root_value,
            return_mean,
            return_var,
            simulations,
            n_adt,
            variance,
            baseline,
            variance_ratio,
            tau,
            c,
            entropy,
            overflow,
            tree_nodes,
        } = self;
        let a = *actions;
        use Column::{F32, U32};
        [
            U32(action, 1),
            F32(policy, a),
            U32(visits, a),
            F32(q, a),
            F32(q_norm, a),
            F32(explore, a),
            F32(prior, a),
            F32(network_value, 1),
            F32(root_value, 1),
            F32(return_mean, 1),
            F32(return_var, 1),
            U32(simulations, 1),
            U32(n_adt, 1),
            F32(variance, 1),
            F32(baseline, 1),
            F32(variance_ratio, 1),
            F32(tau, 1),
            F32(c, 1),
            F32(entropy, 1),
            U32(overflow, 1),
            U32(tree_nodes, 1),
        ]
    }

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

    /// Tree t's row, copied out.
    pub fn tree(&self, t: usize) -> TreeResult {
        let r = t * self.actions..(t + 1) * self.actions;
        TreeResult {
            action: self.action[t],
            policy: self.policy[r.clone()].to_vec(),
            visits: self.visits[r.clone()].to_vec(),
            q: self.q[r.clone()].to_vec(),
            q_norm: self.q_norm[r.clone()].to_vec(),
            explore: self.explore[r.clone()].to_vec(),
            prior: self.prior[r].to_vec(),
            network_value: self.network_value[t],
            root_value: self.root_value[t],
            return_mean: self.return_mean[t],
            return_var: self.return_var[t],
            simulations: self.simulations[t],
            n_adt: self.n_adt[t],
            variance: self.variance[t],
            baseline: self.baseline[t],
            variance_ratio: self.variance_ratio[t],
            tau: self.tau[t],
            c: self.c[t],
            entropy: self.entropy[t],
            overflow: self.overflow[t],
            tree_nodes: self.tree_nodes[t],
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
        let policy = TreePolicy::new(cfg, stat);
        let q_init = policy.initial_q(tree, 0);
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

/// Shannon entropy in nats, `-sum p ln p`.
pub fn entropy(p: &[f32]) -> f32 {
    -p.iter()
        .filter(|&&x| x > 0.0)
        .map(|&x| x * x.ln())
        .sum::<f32>()
}
