//! The Gumbel tree policy ([`Formula::Gumbel`](super::Formula::Gumbel)): Danihelka, Guez,
//! Schrittwieser and Silver, "Policy improvement by planning with Gumbel" (ICLR 2022), for one tree.
//! `shaders/gumbel.wgsl` is its device twin, operation for operation.
//!
//! At a node s with edges a (prior pi(a), visits N(a), Q(a) = W(a) / N(a)) and network value
//! v_hat = V(s):
//! - **completed Q** (paper eq. 33, mctx `qtransform_completed_by_mix_value`): visited edges keep
//!   Q(a); unvisited ones take the mixed value
//!   `v_mix = (v_hat + sum_b N(b) * sum_{a: N(a)>0} pi(a) Q(a) / sum_{a: N(a)>0} pi(a)) / (1 + sum_b N(b))`;
//! - **sigma** (eq. 8): the completed values rescaled to [0, 1] by their min and max over the node
//!   (`(q - min) / max(max - min, 1e-8)`), then `sigma(q) = (c_visit + max_b N(b)) * c_scale * q`;
//! - **improved policy** (eq. 11): `pi'(a) = softmax(logits + sigma)(a)`, computed as
//!   `pi(a) exp(sigma(a) - max sigma) / sum_b pi(b) exp(sigma(b) - max sigma)` (logits = ln pi up
//!   to a constant, so no logarithm is needed);
//! - **interior selection** (eq. 14): `argmax_a pi'(a) - N(a) / (1 + sum_b N(b))`, ties to the
//!   lowest action;
//! - **root selection**: Sequential Halving. At simulation i of a phase of n, only actions whose
//!   visits in this phase equal [`considered_visit`]`(m, n, i)` compete, by `g(a) + ln pi(a) +
//!   sigma(a)` with g the search's Gumbel(0, 1) noise (times `noise_scale`). The first round
//!   therefore visits the Gumbel-Top-m actions (m = min(A, m_max)); each later round keeps the
//!   better half by the same score. The chosen action is the best-scored of the most visited.
//!
//! grove's readings (docs/thesis-reading.md, "Gumbel"): with tree reuse the root arrives with
//! visits, so Sequential Halving counts only this phase's visits (the root's visit counts at the
//! phase start are kept); with adaptive n_MCTS (4-1) each phase (n_base, then n_adt) is its own
//! Sequential Halving over its own budget. `exp` and `ln` are Cephes' polynomials in plain IEEE
//! arithmetic ([`exp`], [`ln`]), so both executors compute the same bits.

use super::config::GumbelParams;
use super::stats::TreeStat;
use crate::rng;

/// The rescaling's floor on `max - min` (mctx's epsilon).
pub const RESCALE_EPSILON: f32 = 1e-8;

/// One edge as the Gumbel formulas read it.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Edge {
    /// N(s, a).
    pub visits: u32,
    /// Q(s, a) = W / N (read only where `visits > 0`).
    pub q: f32,
    /// pi(a | s), the evaluator's prior.
    pub prior: f32,
    /// The action is legal at the node (`forest::ILLEGAL` marks the others): an illegal edge is
    /// never selected nor counted among the m considered root actions; it completes Q like an
    /// unvisited edge (as mctx's masked root does).
    pub legal: bool,
}

/// Sequential Halving's schedule: the visits (within the phase) an action must have to compete at
/// simulation `i` (0-based) of a phase of `n` simulations over `m` considered actions. Rounds give
/// each of the k remaining actions `max(1, floor(n / (ceil(log2 m) k)))` visits, then halve k (to
/// at least 2). With `m <= 1` it is `i` (one action takes every visit).
pub fn considered_visit(m: u32, n: u32, i: u32) -> u32 {
    if m <= 1 {
        return i;
    }
    let log2m = 32 - (m - 1).leading_zeros();
    let (mut k, mut base, mut start) = (m, 0u32, 0u32);
    loop {
        let extra = (n / (log2m * k)).max(1);
        let len = extra * k;
        if i < start + len {
            return base + (i - start) / k;
        }
        start += len;
        base += extra;
        k = (k / 2).max(2);
    }
}

/// This search's Gumbel noise `[A]` for the tree of `stat` (one stream per (tree key, decision),
/// so a tree draws the same noise in any batch and on either executor): `scale * g`, g =
/// `-ln(-ln u)`, u uniform in (0, 1) from 53 random bits.
pub fn noise(stat: &TreeStat, seed: u64, scale: f32, out: &mut [f32]) {
    let mut draw = rng::Stream::new(
        seed ^ 0x6a09_e667,
        stat.key.wrapping_mul(1 << 20) ^ stat.decisions as u64,
    );
    for g in out.iter_mut() {
        let u = ((draw.next_u64() >> 11) as f64 + 0.5) / (1u64 << 53) as f64;
        *g = scale * (-(-u.ln()).ln()) as f32;
    }
}

/// The most edges a node's Gumbel formulas gather on the stack; wider nodes use the heap.
pub const STACK_EDGES: usize = 16;

/// Calls `f` with the node's `a` edges gathered once (`edge(k)` for k in 0..a): on the stack up to
/// [`STACK_EDGES`], so the formulas read each Q once and allocate nothing.
#[inline]
pub fn with_edges<R>(a: usize, edge: impl Fn(usize) -> Edge, f: impl FnOnce(&[Edge]) -> R) -> R {
    if a <= STACK_EDGES {
        let mut buf = [Edge {
            visits: 0,
            q: 0.0,
            prior: 0.0,
            legal: true,
        }; STACK_EDGES];
        for (k, e) in buf[..a].iter_mut().enumerate() {
            *e = edge(k);
        }
        f(&buf[..a])
    } else {
        f(&(0..a).map(edge).collect::<Vec<_>>())
    }
}

/// The completed-Q transform of one node: `sigma(q_hat(a))` for each edge (see the module docs).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Completed {
    /// v_mix, the value of unvisited edges.
    pub v_mix: f32,
    /// The smallest completed value.
    pub lo: f32,
    /// The largest completed value.
    pub hi: f32,
    /// The largest completed value of an edge with a prior (`hi` where none has one): the
    /// improved policy's shift, so that a zero-prior (illegal) edge with the best value cannot
    /// make every weight underflow.
    pub top: f32,
    /// `max(max - min, RESCALE_EPSILON)` of the completed values.
    pub width: f32,
    /// `(c_visit + max_b N(b)) * c_scale`.
    pub scale: f32,
    /// `1 + sum_b N(b)`: the node's visits as the interior rule counts them.
    pub visits: u32,
}

impl Completed {
    /// The transform of a node with edges `edges` (`[A]`) and network value `v_hat`.
    pub fn new(edges: &[Edge], v_hat: f32, p: &GumbelParams) -> Self {
        let (mut n_sum, mut n_max, mut p_sum, mut pq_sum) = (0u32, 0u32, 0.0f32, 0.0f32);
        for e in edges {
            if e.visits > 0 {
                let pk = e.prior.max(f32::MIN_POSITIVE);
                n_sum += e.visits;
                n_max = n_max.max(e.visits);
                p_sum += pk;
                pq_sum += pk * e.q;
            }
        }
        let weighted = if n_sum > 0 { pq_sum / p_sum } else { 0.0 };
        let v_mix = (v_hat + n_sum as f32 * weighted) / (n_sum as f32 + 1.0);
        let (mut lo, mut hi, mut top) = (f32::INFINITY, f32::NEG_INFINITY, f32::NEG_INFINITY);
        for e in edges {
            let q = if e.visits > 0 { e.q } else { v_mix };
            lo = lo.min(q);
            hi = hi.max(q);
            if e.prior > 0.0 {
                top = top.max(q);
            }
        }
        if top == f32::NEG_INFINITY {
            top = hi;
        }
        Completed {
            v_mix,
            lo,
            hi,
            top,
            width: (hi - lo).max(RESCALE_EPSILON),
            scale: (p.c_visit + n_max as f32) * p.c_scale,
            visits: 1 + n_sum,
        }
    }

    /// q_hat(a): Q where visited, v_mix where not.
    #[inline]
    pub fn completed(&self, e: Edge) -> f32 {
        if e.visits > 0 { e.q } else { self.v_mix }
    }

    /// sigma(q_hat(a)) (eq. 8 on the rescaled completed value).
    #[inline]
    pub fn sigma(&self, e: Edge) -> f32 {
        self.rescaled(self.completed(e))
    }

    #[inline]
    fn rescaled(&self, q: f32) -> f32 {
        self.scale * ((q - self.lo) / self.width)
    }

    /// The largest sigma of the node's edges with a prior: that of their largest completed value
    /// (rounding is monotone, so this is bit for bit the maximum over those edges).
    #[inline]
    pub fn sigma_max(&self) -> f32 {
        self.rescaled(self.top)
    }

    /// `pi(a) exp(sigma(a) - max sigma)`: the improved policy before normalization; 0 for an edge
    /// without prior (an illegal one), whose completed value may lie far above every edge with a
    /// prior (v_mix in a lost position), where exp overflows and 0 * inf would be NaN.
    #[inline]
    pub fn weight(&self, e: Edge) -> f32 {
        if e.prior > 0.0 {
            e.prior * exp(self.sigma(e) - self.sigma_max())
        } else {
            0.0
        }
    }
}

/// The improved policy pi' `[A]` (eq. 11) of a node with edges `edges` and their completed-Q
/// transform `c`, written into `out`; a node whose priors are all zero gets the uniform policy.
pub fn improved_policy(edges: &[Edge], c: &Completed, out: &mut [f32]) {
    let mut sum = 0.0f32;
    for (o, &e) in out.iter_mut().zip(edges) {
        *o = c.weight(e);
        sum += *o;
    }
    for o in out.iter_mut() {
        *o = if sum > 0.0 {
            *o / sum
        } else {
            1.0 / edges.len() as f32
        };
    }
}

/// Interior selection (eq. 14): `argmax_a pi'(a) - N(a) / (1 + sum_b N(b))`, ties to the lowest a.
pub fn interior_choice(edges: &[Edge], v_hat: f32, p: &GumbelParams) -> usize {
    let c = Completed::new(edges, v_hat, p);
    let mut w = [0.0f32; STACK_EDGES];
    let mut sum = 0.0f32;
    for (k, &e) in edges.iter().enumerate() {
        let wk = c.weight(e);
        if k < STACK_EDGES {
            w[k] = wk;
        }
        sum += wk;
    }
    let total = c.visits as f32;
    let mut best = (0usize, f32::NEG_INFINITY);
    for (k, &e) in edges.iter().enumerate() {
        let wk = if k < STACK_EDGES { w[k] } else { c.weight(e) };
        let pi = if sum > 0.0 { wk / sum } else { 0.0 };
        let score = pi - e.visits as f32 / total;
        if e.legal && score > best.1 {
            best = (k, score);
        }
    }
    best.0
}

/// The root's Sequential Halving inputs besides its edges.
#[derive(Clone, Copy, Debug)]
pub struct RootPlan<'a> {
    /// `[A]` this search's scaled Gumbel noise g.
    pub noise: &'a [f32],
    /// `[A]` the root's visit counts when this Sequential Halving phase began.
    pub phase_start: &'a [u32],
}

impl RootPlan<'_> {
    /// No plan (formulas other than Gumbel): reads as zero noise and a phase that began at zero
    /// visits.
    pub const NONE: RootPlan<'static> = RootPlan {
        noise: &[],
        phase_start: &[],
    };

    /// g(a), 0 without a plan.
    #[inline]
    pub fn g(&self, k: usize) -> f32 {
        self.noise.get(k).copied().unwrap_or(0.0)
    }

    /// The visits of action `k` in this phase, of its `visits` in all.
    #[inline]
    fn in_phase(&self, k: usize, visits: u32) -> u32 {
        visits.saturating_sub(self.phase_start.get(k).copied().unwrap_or(0))
    }
}

/// The logit `ln pi(a)` of a prior (a zero prior counts as the smallest normal f32, ln = -87.3).
#[inline]
pub fn logit(prior: f32) -> f32 {
    ln(prior.max(f32::MIN_POSITIVE))
}

/// `g(a) + ln pi(a) + sigma(a)`, the score Sequential Halving ranks root actions by.
#[inline]
pub fn root_score(e: Edge, g: f32, c: &Completed) -> f32 {
    g + logit(e.prior) + c.sigma(e)
}

/// The best-scored root action among those whose visits in this phase equal `target`; with no
/// such action (or `target = None`), among those with the most visits in this phase. `c` is the
/// root's completed-Q transform.
fn root_best(edges: &[Edge], c: &Completed, plan: RootPlan, target: Option<u32>) -> usize {
    let phase = |k: usize| plan.in_phase(k, edges[k].visits);
    let legal = || (0..edges.len()).filter(|&k| edges[k].legal);
    let most = legal().map(phase).max().unwrap_or(0);
    let wanted = match target {
        Some(v) if legal().any(|k| phase(k) == v) => v,
        _ => most,
    };
    let mut best = (0usize, f32::NEG_INFINITY);
    let mut found = false;
    for (k, &e) in edges.iter().enumerate() {
        if phase(k) != wanted || !e.legal {
            continue;
        }
        let score = root_score(e, plan.g(k), c);
        if !found || score > best.1 {
            best = (k, score);
            found = true;
        }
    }
    best.0
}

/// Root selection at simulation `i` (0-based) of a phase of `n`: Sequential Halving's candidate
/// with the best `g + ln pi + sigma`.
pub fn root_choice(
    edges: &[Edge],
    v_hat: f32,
    p: &GumbelParams,
    plan: RootPlan,
    i: u32,
    n: u32,
) -> usize {
    let legal = edges.iter().filter(|e| e.legal).count() as u32;
    let m = p.max_considered.min(legal);
    let c = Completed::new(edges, v_hat, p);
    root_best(edges, &c, plan, Some(considered_visit(m, n, i)))
}

/// The action a Gumbel search takes: the best-scored of the root actions most visited in the last
/// phase (Sequential Halving's survivor); `c` is the root's completed-Q transform.
pub fn chosen_action(edges: &[Edge], c: &Completed, plan: RootPlan) -> u32 {
    root_best(edges, c, plan, None) as u32
}

/// ln 2's high part in Cephes' two-part split: 0.693359375 = 355/512, exact in f32 (clippy prints
/// it in its shortest form; `shaders/gumbel.wgsl` writes it out).
const LN2_HI: f32 = 0.693_359_4;

/// Cephes `expf` in plain IEEE arithmetic (no fused multiply-add, no libm), so `shaders/gumbel.wgsl`
/// gives the same bits on a device that does not fuse. For x in [-80, 88.37]; below -80 it returns
/// 0 (no subnormals, which devices may flush), above it +inf. Relative error below 2e-7.
pub fn exp(x: f32) -> f32 {
    // NaN falls through both tests and comes out NaN.
    if x < -80.0 {
        return 0.0;
    }
    if x > 88.37626 {
        return f32::INFINITY;
    }
    let n = (std::f32::consts::LOG2_E * x + 0.5).floor();
    let r = x - n * LN2_HI;
    let r = r - n * -2.121_944_4e-4;
    let z = r * r;
    // `h z + (r + 1)`, not `(h z + r) + 1`: shader compilers that may reassociate (llvmpipe does)
    // fold the constant into `r + 1` either way, so both executors write it so.
    let h = ((((1.987_569_1e-4 * r + 1.398_2e-3) * r + 8.333_452e-3) * r + 4.166_579_6e-2) * r
        + 0.166_666_65)
        * r
        + 0.5;
    let poly = h * z + (r + 1.0);
    poly * f32::from_bits(((n as i32 + 127) as u32) << 23)
}

/// Cephes `logf` in plain IEEE arithmetic, for positive normal x (the callers clamp to at least
/// `f32::MIN_POSITIVE`); non-positive x gives -inf, NaN and +inf pass through. Absolute error
/// below 2e-7 on [1e-38, 1].
pub fn ln(x: f32) -> f32 {
    if x.is_nan() || x == f32::INFINITY {
        return x;
    }
    if x <= 0.0 {
        return f32::NEG_INFINITY;
    }
    let bits = x.max(f32::MIN_POSITIVE).to_bits();
    let mut e = ((bits >> 23) & 0xff) as i32 - 126;
    let mut m = f32::from_bits((bits & 0x007f_ffff) | 0x3f00_0000);
    if m < std::f32::consts::FRAC_1_SQRT_2 {
        e -= 1;
        m = m + m - 1.0;
    } else {
        m -= 1.0;
    }
    let z = m * m;
    let y = ((((((((7.037_683_6e-2 * m - 0.115_146_1) * m + 0.116_769_98) * m - 0.124_201_41)
        * m
        + 0.142_493_23)
        * m
        - 0.166_680_57)
        * m
        + 0.200_007_15)
        * m
        - 0.249_999_94)
        * m
        + 0.333_333_3)
        * m
        * z;
    let fe = e as f32;
    let y = y + -2.121_944_4e-4 * fe;
    let y = y - 0.5 * z;
    (m + y) + LN2_HI * fe
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The schedule written out by hand for m = 4, n = 16 (ceil log2 4 = 2): round 1 gives each of
    /// 4 actions 16 / 8 = 2 visits (8 simulations), round 2 each of 2 actions 16 / 4 = 4 visits.
    #[test]
    fn sequential_halving_schedule_by_hand() {
        let seq: Vec<u32> = (0..16).map(|i| considered_visit(4, 16, i)).collect();
        assert_eq!(seq, [0, 0, 0, 0, 1, 1, 1, 1, 2, 2, 3, 3, 4, 4, 5, 5]);
        // m = 2, n = 5: one round of max(1, 5 / 2) = 2 visits each, then the two keep alternating.
        let seq: Vec<u32> = (0..5).map(|i| considered_visit(2, 5, i)).collect();
        assert_eq!(seq, [0, 0, 1, 1, 2]);
        // m = 3, n = 4 (ceil log2 3 = 2): round 1 max(1, 4 / 6) = 1 visit each, then pairs.
        let seq: Vec<u32> = (0..4).map(|i| considered_visit(3, 4, i)).collect();
        assert_eq!(seq, [0, 0, 0, 1]);
        // One action takes every visit.
        assert_eq!(considered_visit(1, 8, 5), 5);
        // m > n: the first n simulations each visit a new action.
        assert_eq!(
            (0..2)
                .map(|i| considered_visit(9, 2, i))
                .collect::<Vec<_>>(),
            [0, 0]
        );
    }

    #[test]
    fn exp_and_ln_match_f64_closely() {
        let mut worst_exp = 0.0f64;
        let mut x = -80.0f32;
        while x <= 80.0 {
            let want = (x as f64).exp();
            let rel = ((exp(x) as f64 - want) / want).abs();
            worst_exp = worst_exp.max(rel);
            x += 0.0137;
        }
        assert!(worst_exp < 2.5e-7, "exp relative error {worst_exp:e}");
        let mut worst_ln = 0.0f64;
        let mut x = f32::MIN_POSITIVE;
        while x < 1e3 {
            let err = (ln(x) as f64 - (x as f64).ln()).abs();
            worst_ln = worst_ln.max(err / (x as f64).ln().abs().max(1.0));
            x *= 1.0137;
        }
        assert!(worst_ln < 2.5e-7, "ln error {worst_ln:e}");
        assert_eq!(exp(-100.0), 0.0);
        assert_eq!(exp(0.0), 1.0);
        assert_eq!(ln(1.0), 0.0);
        assert_eq!(ln(0.0), f32::NEG_INFINITY);
    }

    fn params() -> GumbelParams {
        GumbelParams::default()
    }

    /// A lost position (issue 37): every legal move is visited and loses (Q = -1), the network's
    /// value is high, so v_mix, which completes the unvisited illegal edges, lies above every
    /// legal Q. Then sigma(illegal) - max sigma = (c_visit + max N) c_scale (here 110) exceeds
    /// exp's range: a weight of prior 0 times exp = +inf was NaN, the improved policy fell back to
    /// 1/A over all actions, and eq. 14 compared NaN scores (choosing by visits alone).
    #[test]
    fn illegal_edges_weigh_nothing_in_a_lost_position() {
        let edge = |visits, q, prior, legal| Edge {
            visits,
            q,
            prior,
            legal,
        };
        let edges = [
            edge(0, 0.0, 0.0, false),
            edge(60, -1.0, 0.5, true),
            edge(0, 0.0, 0.0, false),
            edge(40, -1.0, 0.5, true),
        ];
        let c = Completed::new(&edges, 1.0, &params());
        assert!(c.v_mix > -1.0 && c.v_mix > c.top, "{c:?}");
        for e in edges {
            let w = c.weight(e);
            assert!(w.is_finite() && w >= 0.0, "{e:?}: {w}");
            if !e.legal {
                assert_eq!(w, 0.0);
            }
        }
        let mut pi = [0.0f32; 4];
        improved_policy(&edges, &c, &mut pi);
        assert_eq!((pi[0], pi[2]), (0.0, 0.0), "{pi:?}");
        assert_eq!((pi[1], pi[3]), (0.5, 0.5), "{pi:?}");
        // Eq. 14 by hand: pi'(a) - N(a) / (1 + 100); equal pi', so the fewer visits win.
        let score = |k: usize| pi[k] - edges[k].visits as f32 / 101.0;
        assert!(score(3) > score(1));
        assert_eq!(interior_choice(&edges, 1.0, &params()), 3);
    }

    proptest::proptest! {
        /// Over random masked nodes (any mask, visits up to 2,000, any Q and network value): the
        /// improved policy is finite, sums to 1 and has no mass on an illegal action, and eq. 14
        /// picks a legal one.
        #[test]
        fn no_mass_on_illegal_actions_and_no_nan_over_random_masked_nodes(
            a in 2usize..24,
            mask in proptest::collection::vec(proptest::bool::ANY, 24),
            visits in proptest::collection::vec(0u32..2000, 24),
            q in proptest::collection::vec(-1.0f32..1.0, 24),
            logits in proptest::collection::vec(-8.0f32..8.0, 24),
            v_hat in -1.0f32..1.0,
        ) {
            let legal = &mask[..a];
            proptest::prop_assume!(legal.iter().any(|&l| l));
            let z: f32 = (0..a).filter(|&k| legal[k]).map(|k| logits[k].exp()).sum();
            let edges: Vec<Edge> = (0..a)
                .map(|k| Edge {
                    visits: if legal[k] { visits[k] } else { 0 },
                    q: q[k],
                    prior: if legal[k] { logits[k].exp() / z } else { 0.0 },
                    legal: legal[k],
                })
                .collect();
            let c = Completed::new(&edges, v_hat, &params());
            let mut pi = vec![0.0f32; a];
            improved_policy(&edges, &c, &mut pi);
            let sum: f32 = pi.iter().sum();
            proptest::prop_assert!((sum - 1.0).abs() < 1e-4, "{pi:?}");
            for k in 0..a {
                proptest::prop_assert!(pi[k].is_finite() && pi[k] >= 0.0, "{pi:?}");
                if !legal[k] {
                    proptest::prop_assert_eq!(pi[k], 0.0);
                }
            }
            proptest::prop_assert!(legal[interior_choice(&edges, v_hat, &params())]);
        }
    }

    /// v_mix, the rescaled completed Q and sigma computed by hand on a three-action node.
    #[test]
    fn completed_q_by_hand() {
        // pi = (0.5, 0.3, 0.2); edges 0 and 1 visited (N = 3, 1; Q = 1.0, 0.0); v_hat = 0.4.
        let edges = [
            Edge {
                visits: 3,
                q: 1.0,
                prior: 0.5,
                legal: true,
            },
            Edge {
                visits: 1,
                q: 0.0,
                prior: 0.3,
                legal: true,
            },
            Edge {
                visits: 0,
                q: 0.0,
                prior: 0.2,
                legal: true,
            },
        ];
        let c = Completed::new(&edges, 0.4, &params());
        // sum pi Q / sum pi over the visited = 0.5 / 0.8 = 0.625;
        // v_mix = (0.4 + 4 * 0.625) / 5 = 0.58.
        assert!((c.v_mix - 0.58).abs() < 1e-6, "{}", c.v_mix);
        assert_eq!(c.lo, 0.0);
        assert!((c.width - 1.0).abs() < 1e-7);
        assert_eq!(c.scale, 53.0); // (50 + max N = 3) * 1
        assert_eq!(c.visits, 5);
        assert!((c.sigma(edges[0]) - 53.0).abs() < 1e-5);
        assert_eq!(c.sigma(edges[1]), 0.0);
        assert!((c.sigma(edges[2]) - 53.0 * 0.58).abs() < 1e-4);
        // pi' = softmax(ln pi + sigma): computed in f64 from the same numbers.
        let mut pi = [0.0f32; 3];
        improved_policy(&edges, &c, &mut pi);
        let logits = [0.5f64.ln() + 53.0, 0.3f64.ln(), 0.2f64.ln() + 53.0 * 0.58];
        let z: f64 = logits.iter().map(|l| l.exp()).sum();
        for k in 0..3 {
            assert!((pi[k] as f64 - logits[k].exp() / z).abs() < 1e-6, "{pi:?}");
        }
        // An unvisited node: v_mix = v_hat, every completed value equal, sigma = 0, pi' = pi.
        let fresh = [0.25f32, 0.75].map(|prior| Edge {
            visits: 0,
            q: 0.0,
            prior,
            legal: true,
        });
        let c = Completed::new(&fresh, -3.0, &params());
        assert_eq!(c.v_mix, -3.0);
        assert_eq!(c.sigma(fresh[0]), 0.0);
        let mut pi = [0.0f32; 2];
        improved_policy(&fresh, &c, &mut pi);
        assert_eq!(pi, [0.25, 0.75]);
    }

    /// Eq. 14 by hand: pi' - N / (1 + sum N).
    #[test]
    fn interior_choice_by_hand() {
        // Unvisited, pi = (0.3, 0.7): the score is pi itself, so action 1.
        let fresh = [0.3f32, 0.7].map(|prior| Edge {
            visits: 0,
            q: 0.0,
            prior,
            legal: true,
        });
        assert_eq!(interior_choice(&fresh, 0.0, &params()), 1);
        // Action 1 visited twice with Q equal to v_hat: all completed values are equal, so
        // pi' = pi = (0.3, 0.7) and the scores are 0.3 - 0 and 0.7 - 2/3 = 0.033: action 0.
        let edges = [
            fresh[0],
            Edge {
                visits: 2,
                q: 0.5,
                prior: 0.7,
                legal: true,
            },
        ];
        assert_eq!(interior_choice(&edges, 0.5, &params()), 0);
    }

    /// Sequential Halving without noise on a 4-armed bandit whose Q values are known: the root picks
    /// by hand-computed scores.
    #[test]
    fn root_choice_follows_the_schedule() {
        let p = GumbelParams {
            noise_scale: 0.0,
            ..params()
        };
        let noise = [0.0f32; 4];
        let start = [0u32; 4];
        let plan = RootPlan {
            noise: &noise,
            phase_start: &start,
        };
        let prior = [0.4f32, 0.3, 0.2, 0.1];
        let q = [0.1f32, 0.9, 0.5, 0.0];
        let edges = |visits: &[u32; 4]| -> Vec<Edge> {
            (0..4)
                .map(|k| Edge {
                    visits: visits[k],
                    q: q[k],
                    prior: prior[k],
                    legal: true,
                })
                .collect()
        };
        let mut visits = [0u32; 4];
        let mut picks = Vec::new();
        for i in 0..16 {
            let a = root_choice(&edges(&visits), 0.0, &p, plan, i, 16);
            visits[a] += 1;
            picks.push(a);
        }
        // Round 1, first pass (level 0): no edge visited yet, then only the unvisited compete, and
        // they share one sigma(v_mix), so the prior orders them.
        assert_eq!(&picks[..4], &[0, 1, 2, 3]);
        // Second pass (level 1), all visited once: sigma = 51 Q / 0.9 (then 52 Q / 0.9) ranks
        // 1 (Q 0.9) before 2 (0.5) before 0 (0.1) before 3 (0).
        assert_eq!(&picks[4..8], &[1, 2, 0, 3]);
        // Round 2 keeps the better half, 1 and 2, and gives each 4 more visits, alternating.
        assert_eq!(&picks[8..], &[1, 2, 1, 2, 1, 2, 1, 2]);
        assert_eq!(visits, [2, 6, 6, 2]);
        let last = edges(&visits);
        assert_eq!(
            chosen_action(&last, &Completed::new(&last, 0.0, &p), plan),
            1
        );
    }
}
