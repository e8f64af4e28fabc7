//! `SearchConfig`: every tree policy and modification of the thesis as one setting.
//!
//! Presets name the variants the thesis compares (chapter 3) and the algorithm it uses in chapter 4.
//! Every field has a default, so a TOML/JSON file may set only what it changes; unknown keys are an
//! error (`deny_unknown_fields`).

use crate::error::{Error, Result};
use serde::{Deserialize, Serialize};

/// The exploration formula of the tree policy.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Formula {
    /// Classic UCT (2-12): `Q + c * sqrt(ln n(s) / n(s,a))`, unvisited edges first; priors unused.
    Uct,
    /// Prior-weighted UCT-alpha0 (2-15): `Q + c * pi(a|s) * sqrt(n(s)) / (n(s,a) + 1)`; with
    /// `exploration_bias = false` the `+ 1` goes (3-3) and unvisited edges are taken first.
    AlphaZero,
    /// Gumbel planning (Danihelka et al., ICLR 2022; `search::gumbel`): Sequential Halving over
    /// Gumbel-Top-m actions at the root, `argmax pi'(a) - n(s,a) / (1 + sum_b n(s,b))` below it,
    /// and the improved policy `pi' = softmax(logits + sigma(completed Q))` as the policy target.
    /// Ignores `exploration_bias`, `q_init`, `q_norm` (for selection), `c` and `temperature`.
    Gumbel,
}

/// The constants of the Gumbel tree policy ([`Formula::Gumbel`]); the defaults are the paper's
/// (and mctx's `gumbel_muzero_policy`).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct GumbelParams {
    /// m_max: most actions sampled at the root by Gumbel-Top-k (m = min(A, m_max)); paper: 16.
    pub max_considered: u32,
    /// c_visit of `sigma(q) = (c_visit + max_b n(b)) * c_scale * q` (paper: 50).
    pub c_visit: f32,
    /// c_scale of sigma (paper: 1).
    pub c_scale: f32,
    /// Scale of the root's Gumbel(0, 1) noise g; 0 makes the search deterministic (tests, and
    /// evaluation without exploration).
    pub noise_scale: f32,
}

impl Default for GumbelParams {
    fn default() -> Self {
        GumbelParams {
            max_considered: 16,
            c_visit: 50.0,
            c_scale: 1.0,
            noise_scale: 1.0,
        }
    }
}

/// How a simulation picks the outcome at a chance node (docs/design.md, "Chance nodes").
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum ChanceSelect {
    /// Stochastic MuZero's rule (mctx's `stochastic_muzero_policy`): the outcome whose visit
    /// share lags its probability most, `argmax_o p(o) / (n(c, o) + 1)`, the lowest index on ties.
    /// Deterministic: visit shares follow the probabilities.
    #[default]
    Lagging,
    /// An outcome drawn from p(o) (the tree's random stream).
    Sample,
}

/// What a chance node's value is in backup (docs/design.md, "Chance nodes").
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum ChanceBackup {
    /// Expectimax: V(c) = sum_o p(o) Q(c, o) / sum_o p(o) over the visited outcomes, and the
    /// decision edge into c has Q(s, a) = r(s, a) + V(c), refreshed at every backup through it.
    #[default]
    Expectimax,
    /// The mean of the returns backed up through c, as every other node (mctx's way).
    Mean,
}

/// The search's chance nodes, used where the problem has them (a [`crate::model::StochasticModel`]).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ChanceConfig {
    /// How a simulation picks an outcome.
    pub select: ChanceSelect,
    /// What a chance node's value is.
    pub backup: ChanceBackup,
}

impl ChanceConfig {
    fn is_default(&self) -> bool {
        *self == ChanceConfig::default()
    }
}

/// The value an unvisited edge's Q starts from (3-2-1).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum QInit {
    /// Zero, as in AlphaZero.
    Zero,
    /// The parent's mean value estimate: `(V(s) + sum_a W(s,a)) / (1 + sum_a n(s,a))`.
    ParentValue,
}

/// How Q is scaled before it meets the exploration term.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum QNorm {
    /// Raw Q.
    None,
    /// `(Q - mu) / sigma` with running moments of the per-decision mean root return (3-4 to 3-8).
    Moments,
    /// `(Q - min) / (max - min)` over the Q values backed up in this search (MuZero-style; an extra).
    MinMax,
    /// Per node, mctx's `qtransform_by_parent_and_siblings`: `(Q - lo) / max(hi - lo, 1e-8)` with
    /// lo, hi the min and max of the node's mean value and its visited edges' Q; an unvisited
    /// edge scores 0 (its Q completed by lo). The `muzero` preset's.
    ParentAndSiblings,
}

/// How the exploration constant c changes over decisions (Table A-1: c_MAX, c_MIN, decay steps).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CSchedule {
    /// c at decision 0.
    pub c_max: f32,
    /// c after `decay_steps` decisions and from then on.
    pub c_min: f32,
    /// Decisions (or episodes, see `per`) over which c falls linearly; 0 keeps c at `c_max`.
    pub decay_steps: u32,
    /// What a decay step is: a decision (grove's reading of Table A-1's "decay steps", the
    /// default) or an episode (the other reading; `docs/results/costmodel/README.md`).
    #[serde(default, skip_serializing_if = "DecayUnit::is_decisions")]
    pub per: DecayUnit,
}

/// The unit of [`CSchedule::decay_steps`].
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum DecayUnit {
    /// One per decision of the tree (its searches).
    #[default]
    Decisions,
    /// One per episode the tree has started (`Planner::reset_tree` after the first).
    Episodes,
}

impl DecayUnit {
    /// The default (kept out of written configs, so that they read as before).
    pub fn is_decisions(&self) -> bool {
        *self == DecayUnit::Decisions
    }
}

impl CSchedule {
    /// A constant c.
    pub fn constant(c: f32) -> Self {
        CSchedule {
            c_max: c,
            c_min: c,
            decay_steps: 0,
            per: DecayUnit::Decisions,
        }
    }

    /// c at decision `decisions` of a tree in its episode `episodes` (both 0-based): linear from
    /// c_max to c_min over `decay_steps` of the unit `per` says.
    pub fn at_tree(&self, decisions: u32, episodes: u32) -> f32 {
        self.at(match self.per {
            DecayUnit::Decisions => decisions,
            DecayUnit::Episodes => episodes,
        })
    }

    /// c after `t` decay steps (0-based): linear from c_max to c_min over `decay_steps`.
    pub fn at(&self, t: u32) -> f32 {
        if self.decay_steps == 0 {
            return self.c_max;
        }
        let frac = (t as f32 / self.decay_steps as f32).min(1.0);
        self.c_max + (self.c_min - self.c_max) * frac
    }
}

/// The running baseline that root-return variances are compared against (4-1).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case", tag = "kind")]
pub enum Baseline {
    /// Mean over every decision so far, as in the thesis (lags, Fig. 4-10).
    AllHistory,
    /// Mean over the last `k` decisions.
    Window {
        /// Decisions in the window.
        k: u32,
    },
    /// Exponential average with weight `rate` on the newest variance.
    Exponential {
        /// Weight of the newest variance, in (0, 1].
        rate: f32,
    },
}

/// How many simulations each search runs.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case", tag = "kind")]
pub enum Simulations {
    /// A fixed n_MCTS.
    Fixed {
        /// n_MCTS: simulations per search.
        n: u32,
    },
    /// Adaptive (4-1): `n_base`, then `n_adt = clamp(n_min * ratio, n_min, n_max)` more where
    /// `n_min * ratio` exceeds `n_min`.
    Adaptive {
        /// Simulations of the first phase, whose root-return variance R~_t is measured.
        n_base: u32,
        /// The least n_adt.
        n_min: u32,
        /// The most n_adt.
        n_max: u32,
        /// What the variance is compared against (R~_roll).
        baseline: Baseline,
    },
}

impl Simulations {
    /// The most simulations one search can run.
    pub fn max_per_search(&self) -> u32 {
        self.first_phase(0) + self.extension_max()
    }

    /// The simulations of a search's first phase for a tree with per-tree `budget`: the budget
    /// when it is not 0, else n_MCTS (or n_base when adaptive).
    pub fn first_phase(&self, budget: u32) -> u32 {
        match (budget, *self) {
            (0, Simulations::Fixed { n }) => n,
            (0, Simulations::Adaptive { n_base, .. }) => n_base,
            (own, _) => own,
        }
    }

    /// The most simulations (4-1) can add after the first phase: n_max, or 0 when fixed.
    pub fn extension_max(&self) -> u32 {
        match *self {
            Simulations::Fixed { .. } => 0,
            Simulations::Adaptive { n_max, .. } => n_max,
        }
    }
}

/// The exponent tau on root visit counts in the policy target (2-13).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case", tag = "kind")]
pub enum Temperature {
    /// A fixed tau (1: proportional to counts; larger: sharper).
    Fixed {
        /// tau, the exponent on the visit counts.
        tau: f32,
    },
    /// tau = exp(1 - r) where the variance ratio r < 1, else 1 (4-2); `baseline` is used when the
    /// simulations are fixed (adaptive simulations bring their own).
    Adaptive {
        /// The variance baseline used with fixed simulations.
        baseline: Baseline,
    },
}

/// Dirichlet noise mixed into the root priors at the start of each search (AlphaZero; off by default).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RootNoise {
    /// Dirichlet concentration.
    pub alpha: f32,
    /// Weight of the noise: `prior = (1 - fraction) * prior + fraction * noise`.
    pub fraction: f32,
}

/// How equal scores (and equal visit counts) are broken.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum TieBreak {
    /// The lowest action index wins.
    Lowest,
    /// Uniformly at random among the tied, from the seeded counter-based generator.
    Random,
}

/// Every setting of one search. See the module docs and DESIGN.md.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SearchConfig {
    /// The tree policy's formula (UCT 2-12, UCT-alpha0 2-15, or Gumbel).
    pub formula: Formula,
    /// The constants of [`Formula::Gumbel`] (unused by the other formulas).
    pub gumbel: GumbelParams,
    /// The `+ 1` in the denominator of (2-15); `false` is (3-3). Ignored by `Uct`.
    pub exploration_bias: bool,
    /// Q of unvisited edges: zero or the parent's value (3-2-1).
    pub q_init: QInit,
    /// How Q is scaled before the exploration term (raw, moments 3-8, min-max).
    pub q_norm: QNorm,
    /// Step size beta of the moment updates (3-5, 3-6).
    pub beta: f32,
    /// Initial second moment eta (Table A-1): the prior variance of root returns.
    pub eta: f32,
    /// `true`: bias-corrected moments, `sigma^2 = W (v - m^2) + (1 - W) eta` with
    /// `W = 1 - (1 - beta)^t` (see `search::stats`); `false`: (3-5)-(3-7) as written, from
    /// `mu_0 = 0`, `nu_0 = eta`.
    pub bias_correction: bool,
    /// The exploration constant c over decisions (Table A-1's c decay).
    pub c: CSchedule,
    /// MuZero's visit-dependent c (its Appendix B, mctx's `pb_c_base`): where set, a node's c is
    /// `c + ln((n(s) + c_base + 1) / c_base)`, with c from the schedule as `pb_c_init`; `None`
    /// (the default) keeps c the same at every node.
    pub c_base: Option<f32>,
    /// Discount gamma of the backed-up returns.
    pub gamma: f32,
    /// Deepest edge count below the root that a simulation walks; a node there is valued by V(s).
    pub max_depth: u32,
    /// The search knows the steps left in the episode: a transition that reaches the
    /// environment's episode limit ([`crate::env::BatchEnv::episode_limit`], counted from the
    /// tree's [`crate::search::TreeStat::episode_steps`]) ends the episode there (discount 0), as
    /// a simulator copied together with its time limit would (grove's own option: the thesis's
    /// code strips gym's `TimeLimit`, so its search sees no limit). `false` (the default): the
    /// search sees no limit. The CPU
    /// executor runs it; the GPU executor refuses it.
    #[serde(skip_serializing_if = "std::ops::Not::not")]
    pub knows_steps_left: bool,
    /// Chance nodes: how outcomes are picked and valued (only where the problem has them).
    #[serde(skip_serializing_if = "ChanceConfig::is_default")]
    pub chance: ChanceConfig,
    /// N: nodes per tree; 0 picks `8 * max simulations per search` (at least 64).
    pub capacity: u32,
    /// Keep the subtree under the chosen action for the next decision.
    pub tree_reuse: bool,
    /// Dirichlet noise on the root priors; `None` (the default) for none.
    pub root_noise: Option<RootNoise>,
    /// How equal scores and equal visit counts are broken.
    pub tie_break: TieBreak,
    /// Seeds tie-breaking, root noise and randomized evaluators.
    pub seed: u64,
    /// Simulations per search: fixed n_MCTS or adaptive (4-1).
    pub simulations: Simulations,
    /// The exponent tau of the policy target: fixed or adaptive (4-2).
    pub temperature: Temperature,
}

impl Default for SearchConfig {
    fn default() -> Self {
        SearchConfig::preset("thesis").expect("the thesis preset exists")
    }
}

/// Names accepted by [`SearchConfig::preset`] (`thesis` is an alias of `chapter4`).
pub const PRESETS: &[&str] = &[
    "original",
    "no-bias",
    "parent-init",
    "reward-norm",
    "adaptive-norm",
    "chapter4",
    "thesis",
    "grove",
    "uct",
    "gumbel",
    "muzero",
];

impl SearchConfig {
    /// A named variant. The chapter-3 presets each apply one modification to the original
    /// algorithm, as the thesis's figures do (docs/thesis-reading.md gives the lines each rests on):
    /// - `original`: AlphaZero's UCT-alpha0 (2-15): exploration bias `+ 1`, zero Q init, raw Q
    ///   (Fig. 3-2);
    /// - `no-bias`: `original` without the exploration bias (3-3) (Fig. 3-3);
    /// - `parent-init`: `original` (the `+ 1` kept) with unvisited Q from the parent's value
    ///   (3-2-1) (Fig. 3-4);
    /// - `reward-norm`: `original`, meant for an environment's fixed reward normalization (A.1,
    ///   A.2: `cartpole-norm`, `mountaincar-norm`), with c_UCB = 0.5 (Fig. 3-5; the training
    ///   preset sets c);
    /// - `adaptive-norm`: `original` with Q normalized by the moments (3-4)-(3-7) exactly as printed
    ///   (no bias correction) in (3-8), which keeps the `+ 1`; c_UCB = 0.5 (Fig. 3-7);
    /// - `chapter4` (alias `thesis`): the algorithm of chapter 4 as grove reads it: (3-8) as
    ///   printed (the `+ 1` kept, moments as printed) with parent-value initialisation, c decayed
    ///   per Table A-1, and no normalization where Table A-1 gives no beta (MountainCar);
    /// - `grove`: grove's own combination, not the thesis's: no exploration bias, unvisited edges
    ///   first (so the Q init never decides), bias-corrected moments;
    /// - `uct`: classic UCT (2-12) with zero init and raw Q;
    /// - `gumbel`: not the thesis's: Gumbel planning ([`Formula::Gumbel`], the paper's constants)
    ///   with the thesis's reward handling of `chapter4` (the return normalizer's moments, the
    ///   environment's reward variant, root-value targets, tree reuse);
    /// - `muzero`: not the thesis's: mctx's `muzero_policy`, for comparing the two visit for
    ///   visit: PUCT (2-15) with `c = 1.25 + ln((n(s) + 19652 + 1) / 19652)` (`pb_c_init`,
    ///   `pb_c_base`), Q normalized by the parent and its siblings
    ///   ([`QNorm::ParentAndSiblings`]), Dirichlet root noise (alpha 0.3, fraction 0.25), no tree
    ///   reuse, tau = 1.
    pub fn preset(name: &str) -> Result<Self> {
        let original = SearchConfig {
            formula: Formula::AlphaZero,
            gumbel: GumbelParams::default(),
            exploration_bias: true,
            q_init: QInit::Zero,
            q_norm: QNorm::None,
            beta: 1e-3,
            eta: 1e3,
            bias_correction: false,
            c: CSchedule::constant(1.0),
            c_base: None,
            gamma: 1.0,
            max_depth: 200,
            knows_steps_left: false,
            chance: ChanceConfig::default(),
            capacity: 0,
            tree_reuse: true,
            root_noise: None,
            tie_break: TieBreak::Lowest,
            seed: 0,
            simulations: Simulations::Fixed { n: 32 },
            temperature: Temperature::Fixed { tau: 1.0 },
        };
        Ok(match name {
            "original" | "reward-norm" => original,
            "no-bias" => SearchConfig {
                exploration_bias: false,
                ..original
            },
            "parent-init" => SearchConfig {
                q_init: QInit::ParentValue,
                ..original
            },
            "adaptive-norm" => SearchConfig {
                q_norm: QNorm::Moments,
                ..original
            },
            "chapter4" | "thesis" => SearchConfig {
                q_init: QInit::ParentValue,
                q_norm: QNorm::Moments,
                ..original
            },
            "grove" => SearchConfig {
                exploration_bias: false,
                q_init: QInit::ParentValue,
                q_norm: QNorm::Moments,
                bias_correction: true,
                ..original
            },
            "uct" => SearchConfig {
                formula: Formula::Uct,
                exploration_bias: false,
                ..original
            },
            "gumbel" => SearchConfig {
                formula: Formula::Gumbel,
                q_init: QInit::ParentValue,
                q_norm: QNorm::Moments,
                ..original
            },
            "muzero" => SearchConfig {
                q_norm: QNorm::ParentAndSiblings,
                c: CSchedule::constant(1.25),
                c_base: Some(19652.0),
                tree_reuse: false,
                root_noise: Some(RootNoise {
                    alpha: 0.3,
                    fraction: 0.25,
                }),
                ..original
            },
            other => {
                return Err(Error::config(format!(
                    "unknown search preset `{other}`; valid presets: {}",
                    PRESETS.join(", ")
                )));
            }
        })
    }

    /// N to start with: `capacity`, or with `capacity = 0` what a tree holds after one search. A
    /// search of n simulations adds at most n nodes (`max_per_search`, n_base + n_max when
    /// adaptive), so a fresh tree needs n + 1; with tree reuse the kept subtree gets as much again,
    /// 2 (n + 1), and the forest grows when kept subtrees need more ([`SearchConfig::grown_capacity`]).
    pub fn resolved_capacity(&self) -> usize {
        if self.capacity > 0 {
            return self.capacity as usize;
        }
        let fresh = self.simulations.max_per_search() as usize + 1;
        if self.tree_reuse { 2 * fresh } else { fresh }
    }

    /// Whether the forest grows to hold its trees (`capacity = 0`); a set `capacity` is fixed.
    pub fn grows(&self) -> bool {
        self.capacity == 0
    }

    /// Tree reuse in a tree of `capacity` nodes: the most nodes of the kept subtree it keeps (at
    /// least the root). A growing forest keeps them all; a fixed one keeps the first
    /// `capacity - max_per_search` in creation order, so that the next search's nodes fit, and
    /// counts the rest (`Transition::trimmed`).
    pub fn kept_max(&self, capacity: usize) -> usize {
        self.kept_max_within(capacity, usize::MAX)
    }

    /// [`SearchConfig::kept_max`] for an executor that holds at most `max_capacity` nodes per
    /// tree (`Executor::max_capacity`): a growing forest keeps what a fixed forest of
    /// `max_capacity` keeps (a larger subtree could not take the next search's nodes even after
    /// growing), and all of it where the executor is unbounded.
    pub fn kept_max_within(&self, capacity: usize, max_capacity: usize) -> usize {
        let room = match (self.grows(), max_capacity) {
            (true, usize::MAX) => return usize::MAX,
            (true, most) => most,
            (false, _) => capacity,
        };
        room.saturating_sub(self.simulations.max_per_search() as usize)
            .max(1)
    }

    /// A growing forest of `capacity` nodes per tree whose fullest tree uses `used` nodes, before a
    /// search of at most `sims` simulations per tree, on an executor that holds at most
    /// `max_capacity` nodes per tree (`Executor::max_capacity`): the capacity to grow to (`used +
    /// sims`, and at least 1.5x, so that growth happens a logarithmic number of times, but not past
    /// `max_capacity`), or `None` when it fits, the forest does not grow, or it is at the most.
    pub fn grown_capacity(
        &self,
        capacity: usize,
        used: usize,
        sims: u32,
        max_capacity: usize,
    ) -> Option<usize> {
        let need = used + sims as usize;
        let grown = need.max(capacity + capacity / 2).min(max_capacity);
        (self.grows() && need > capacity && grown > capacity).then_some(grown)
    }

    /// Checks every value; the error names the key and what is allowed.
    /// This config overridden by the keys of a JSON object (any subset of the fields; nested
    /// objects merge, other values replace; an unknown key is an error naming it), validated:
    /// Python's `config={...}`. `origin` names the document in errors.
    pub fn with_json(&self, over: &serde_json::Value, origin: &str) -> Result<Self> {
        let err = |e: serde_json::Error| Error::config(format!("{origin}: {e}"));
        if !over.is_object() {
            return Err(Error::config(format!(
                "{origin} must be an object of search settings (e.g. {{\"tree_reuse\": false}})"
            )));
        }
        let mut value = serde_json::to_value(self).map_err(err)?;
        merge_json(&mut value, over.clone());
        let cfg: SearchConfig = serde_json::from_value(value).map_err(err)?;
        cfg.validate()?;
        Ok(cfg)
    }

    /// Checks every value before any work starts.
    pub fn validate(&self) -> Result<()> {
        let bad = |msg: String| Err(Error::config(msg));
        if !(self.gamma > 0.0 && self.gamma <= 1.0) {
            return bad(format!("gamma = {} must lie in (0, 1]", self.gamma));
        }
        if !(self.beta > 0.0 && self.beta <= 1.0) {
            return bad(format!("beta = {} must lie in (0, 1]", self.beta));
        }
        if !(self.eta.is_finite() && self.eta > 0.0) {
            return bad(format!("eta = {} must be a positive number", self.eta));
        }
        let c = self.c;
        if !(c.c_max.is_finite() && c.c_min.is_finite() && c.c_max >= 0.0 && c.c_min >= 0.0) {
            return bad(format!(
                "c_max = {} and c_min = {} must be >= 0",
                c.c_max, c.c_min
            ));
        }
        if let Some(base) = self.c_base
            && !(base.is_finite() && base > 0.0)
        {
            return bad(format!(
                "c_base = {base} must be a positive number (mctx's pb_c_base: 19652)"
            ));
        }
        if self.max_depth == 0 {
            return bad("max_depth must be at least 1".into());
        }
        match self.simulations {
            Simulations::Fixed { n: 0 } => {
                return bad("simulations n must be at least 1".into());
            }
            Simulations::Adaptive {
                n_base,
                n_min,
                n_max,
                ..
            } if n_base == 0 || n_min == 0 || n_max < n_min => {
                return bad(format!(
                    "adaptive simulations need n_base >= 1 and 1 <= n_min <= n_max (got n_base = {n_base}, n_min = {n_min}, n_max = {n_max})"
                ));
            }
            _ => {}
        }
        for baseline in [self.variance_baseline()].into_iter().flatten() {
            match baseline {
                Baseline::Window { k: 0 } => {
                    return bad("baseline window k must be at least 1".into());
                }
                Baseline::Exponential { rate } if !(rate > 0.0 && rate <= 1.0) => {
                    return bad(format!("baseline rate = {rate} must lie in (0, 1]"));
                }
                _ => {}
            }
        }
        if let Temperature::Fixed { tau } = self.temperature
            && !(tau.is_finite() && tau > 0.0)
        {
            return bad(format!("temperature tau = {tau} must be a positive number"));
        }
        if let Some(noise) = self.root_noise
            && !(noise.alpha > 0.0 && (0.0..=1.0).contains(&noise.fraction))
        {
            return bad(format!(
                "root_noise needs alpha > 0 and fraction in [0, 1] (got alpha = {}, fraction = {})",
                noise.alpha, noise.fraction
            ));
        }
        if self.formula == Formula::Gumbel {
            let g = self.gumbel;
            if g.max_considered == 0 {
                return bad("gumbel.max_considered must be at least 1".into());
            }
            if !(g.c_visit.is_finite() && g.c_visit >= 0.0) {
                return bad(format!("gumbel.c_visit = {} must be >= 0", g.c_visit));
            }
            if !(g.c_scale.is_finite() && g.c_scale > 0.0) {
                return bad(format!("gumbel.c_scale = {} must be > 0", g.c_scale));
            }
            if !(g.noise_scale.is_finite() && g.noise_scale >= 0.0) {
                return bad(format!(
                    "gumbel.noise_scale = {} must be >= 0",
                    g.noise_scale
                ));
            }
            if self.temperature != (Temperature::Fixed { tau: 1.0 }) {
                return bad(
                    "temperature does not apply to formula = \"gumbel\" (its policy target is the improved policy, not visit counts): use temperature = { kind = \"fixed\", tau = 1.0 }".into(),
                );
            }
            if self.root_noise.is_some() {
                return bad(
                    "root_noise (Dirichlet) and formula = \"gumbel\" do not combine: Gumbel planning explores with its own root noise (gumbel.noise_scale); remove root_noise".into(),
                );
            }
        }
        let n = self.resolved_capacity();
        if n < 2 {
            return bad(format!("capacity = {n} must be at least 2 nodes"));
        }
        if n > i32::MAX as usize {
            return bad(format!("capacity = {n} exceeds the i32 node index range"));
        }
        Ok(())
    }

    /// The variance baseline, if adaptive simulations or temperature need one (adaptive simulations'
    /// own baseline wins when both are adaptive).
    pub fn variance_baseline(&self) -> Option<Baseline> {
        match (self.simulations, self.temperature) {
            (Simulations::Adaptive { baseline, .. }, _) => Some(baseline),
            (_, Temperature::Adaptive { baseline }) => Some(baseline),
            _ => None,
        }
    }
}

/// Recursively overlays `over` on `base` (objects merge, other values replace), as
/// `TrainConfig::with_toml` does for TOML.
fn merge_json(base: &mut serde_json::Value, over: serde_json::Value) {
    match (base, over) {
        (serde_json::Value::Object(b), serde_json::Value::Object(o)) => {
            for (k, v) in o {
                match b.get_mut(&k) {
                    Some(slot) if slot.is_object() && v.is_object() => merge_json(slot, v),
                    _ => {
                        b.insert(k, v);
                    }
                }
            }
        }
        (b, o) => *b = o,
    }
}
