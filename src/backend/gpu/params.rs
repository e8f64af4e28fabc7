//! The uniform block's values: what a [`SearchConfig`], an environment and a network become in
//! [`Params`] (declared, with the codes it carries, in [`super::layout`]). The capacity's own
//! fields (N, `kept_max`, `sim_chunk`) follow from the capacity bound
//! (`super::limits::CapacityBound::apply`).

use super::choices::Problem;
use super::layout::{self as code, Params, TABLE_LEN};
use crate::env::BatchEnv;
use crate::error::{Error, Result};
use crate::eval::{Activation, MlpShape};
use crate::forest::Shape;
use crate::search::config::{ChanceBackup, ChanceSelect};
use crate::search::{Baseline, Formula, QInit, QNorm, SearchConfig, Simulations, TieBreak};

impl Params {
    /// The environment's fields for `env` and a forest of `shape` (the rest as in
    /// `Params::default`).
    pub fn for_env(env: &dyn BatchEnv, shape: Shape) -> Params {
        Params::for_problem(&Problem::of_env(env), shape)
    }

    /// The problem's fields for `problem` and a forest of `shape` (the rest as in
    /// `Params::default`).
    pub fn for_problem(problem: &Problem, shape: Shape) -> Params {
        Params {
            b: shape.trees as u32,
            n: shape.capacity as u32,
            a: shape.actions as u32,
            s: shape.state_size as u32,
            o: problem.obs_size as u32,
            inf: f32::INFINITY,
            uniform_prior: 1.0 / shape.actions as f32,
            reward_norm: problem.reward_norm as u32,
            table_len: TABLE_LEN as u32,
            host_model: problem.host_model as u32,
            ..Params::default()
        }
    }

    /// A search of `problem` with `cfg` on a forest of `shape`, evaluating the network `mlp` on the
    /// device where there is one: [`Params::for_problem`], then every switch of `cfg` as its
    /// layout code, then the network's width and activation. Errors where the network does not
    /// fit the environment or the MLP pass. `kept_max` and `sim_chunk` stay 0 for the capacity
    /// bound to set.
    pub fn for_search(
        cfg: &SearchConfig,
        problem: &Problem,
        shape: Shape,
        mlp: Option<MlpShape>,
    ) -> Result<Params> {
        let mut params = Params::for_problem(problem, shape);
        params.formula = match cfg.formula {
            Formula::Uct => code::FORMULA_UCT,
            Formula::AlphaZero => code::FORMULA_ALPHA_ZERO,
            Formula::Gumbel => code::FORMULA_GUMBEL,
        };
        params.gumbel_m = cfg.gumbel.max_considered;
        params.c_visit = cfg.gumbel.c_visit;
        params.c_scale = cfg.gumbel.c_scale;
        params.bias = cfg.exploration_bias as u32;
        params.q_init = match cfg.q_init {
            QInit::Zero => code::Q_INIT_ZERO,
            QInit::ParentValue => code::Q_INIT_PARENT,
        };
        params.q_norm = match cfg.q_norm {
            QNorm::None => code::Q_NORM_NONE,
            QNorm::Moments => code::Q_NORM_MOMENTS,
            QNorm::MinMax => code::Q_NORM_MIN_MAX,
            QNorm::ParentAndSiblings => code::Q_NORM_PARENT_SIBLINGS,
        };
        params.c_base = cfg.c_base.unwrap_or(0.0);
        params.stochastic = problem.stochastic as u32;
        params.chance_expectimax = (cfg.chance.backup == ChanceBackup::Expectimax) as u32;
        if problem.stochastic && cfg.chance.select != ChanceSelect::Lagging {
            return Err(cpu_only(
                "sampled outcomes at chance nodes (`chance.select = \"sample\"`; the device runs \"lagging\")",
            ));
        }
        params.zero_sum = problem.zero_sum as u32;
        params.masked = problem.masked as u32;
        if problem.masked && problem.actions > 32 {
            return Err(cpu_only(&format!(
                "legal-action masks of more than 32 actions (`{}` has {})",
                problem.name, problem.actions
            )));
        }
        params.max_depth = cfg.max_depth;
        params.tie_random = (cfg.tie_break == TieBreak::Random) as u32;
        if let Some(noise) = cfg.root_noise {
            params.noise = 1;
            params.noise_fraction = noise.fraction;
        }
        params.gamma = cfg.gamma;
        if let Simulations::Adaptive {
            n_base,
            n_min,
            n_max,
            baseline,
        } = cfg.simulations
        {
            params.adaptive = 1;
            params.n_base = n_base;
            params.n_min = n_min;
            params.n_max = n_max;
            (params.baseline_kind, params.baseline_rate) = match baseline {
                Baseline::Exponential { rate } => (code::BASELINE_EXPONENTIAL, rate),
                Baseline::Window { k } => {
                    params.window_k = k;
                    (code::BASELINE_WINDOW, 0.0)
                }
                Baseline::AllHistory => (code::BASELINE_ALL_HISTORY, 0.0),
            };
        }
        if let Some(m) = mlp {
            if m.obs != problem.obs_size || m.actions != shape.actions {
                return Err(Error::config(format!(
                    "the network takes {} inputs and gives {} priors, environment `{}` has O = {} and A = {}",
                    m.obs, m.actions, problem.name, problem.obs_size, shape.actions
                )));
            }
            if m.hidden > code::MLP_HIDDEN_MAX || m.actions + 1 > code::MLP_OUTPUTS_MAX {
                return Err(Error::config(format!(
                    "the GPU MLP pass allows hidden <= {} and A <= {} (got hidden = {}, A = {})",
                    code::MLP_HIDDEN_MAX,
                    code::MLP_OUTPUTS_MAX - 1,
                    m.hidden,
                    m.actions
                )));
            }
            params.hidden = m.hidden as u32;
            params.activation = match m.activation {
                Activation::Elu => code::ACT_ELU,
                Activation::Relu => code::ACT_RELU,
                Activation::Tanh => code::ACT_TANH,
            };
        }
        Ok(params)
    }
}

/// The error for a search setting the GPU executor does not run yet.
fn cpu_only(what: &str) -> crate::error::Error {
    crate::error::Error::config(format!(
        "the GPU executor does not run {what} yet: search it on the CPU (Backend::Cpu, or `auto`)"
    ))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::search::RootNoise;

    /// Every switch lands in its field as its code, the environment's sizes in theirs, and a
    /// network that does not fit the environment is refused.
    #[test]
    fn every_switch_becomes_its_code() {
        let env = crate::env::make("cartpole").expect("cartpole");
        let shape = Shape {
            trees: 3,
            capacity: 40,
            actions: env.num_actions(),
            state_size: env.state_size(),
        };
        let mut cfg = SearchConfig {
            formula: Formula::Gumbel,
            q_init: QInit::ParentValue,
            q_norm: QNorm::MinMax,
            tie_break: TieBreak::Random,
            ..SearchConfig::default()
        };
        cfg.root_noise = Some(RootNoise {
            alpha: 0.3,
            fraction: 0.25,
        });
        cfg.simulations = Simulations::Adaptive {
            n_base: 8,
            n_min: 4,
            n_max: 64,
            baseline: Baseline::Window { k: 5 },
        };
        let p = Params::for_search(&cfg, &Problem::of_env(env.as_ref()), shape, None).unwrap();
        assert_eq!((p.b, p.n, p.a, p.s), (3, 40, 2, 4));
        assert_eq!(p.formula, code::FORMULA_GUMBEL);
        assert_eq!(p.q_init, code::Q_INIT_PARENT);
        assert_eq!(p.q_norm, code::Q_NORM_MIN_MAX);
        assert_eq!(p.tie_random, 1);
        assert_eq!((p.noise, p.noise_fraction), (1, 0.25));
        assert_eq!((p.adaptive, p.n_base, p.n_min, p.n_max), (1, 8, 4, 64));
        assert_eq!((p.baseline_kind, p.window_k), (code::BASELINE_WINDOW, 5));
        assert_eq!((p.hidden, p.kept_max, p.sim_chunk), (0, 0, 0));
        let mlp = |obs| MlpShape {
            obs,
            hidden: 16,
            actions: 2,
            activation: Activation::Tanh,
        };
        let p =
            Params::for_search(&cfg, &Problem::of_env(env.as_ref()), shape, Some(mlp(4))).unwrap();
        assert_eq!((p.hidden, p.activation), (16, code::ACT_TANH));
        assert!(
            Params::for_search(&cfg, &Problem::of_env(env.as_ref()), shape, Some(mlp(5))).is_err()
        );
    }
}
