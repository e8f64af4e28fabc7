//! `TrainConfig`: everything one training run needs, resolved as preset < TOML file < flags.
//! The per-environment presets are Table A-1 of the thesis.

use crate::error::{Error, Result};
use crate::eval::mlp::Activation;
use crate::search::{
    Baseline, CSchedule, DecayUnit, Formula, QNorm, RootNoise, SearchConfig, Simulations,
};
use serde::{Deserialize, Serialize};
use std::fmt;
use std::str::FromStr;

/// How long a run may go on: wall-clock seconds (the thesis's fixed time budget), a total of
/// simulations over all trees (reproducible on a noisy machine), or a charged cost (a declared
/// cost model that charges training as the thesis's clock did, and is as reproducible).
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Budget {
    /// Wall-clock seconds.
    Seconds(f64),
    /// Simulations summed over all trees.
    Simulations(u64),
    /// A cost model's charge (see [`CostBudget`]).
    Cost(CostBudget),
}

/// A cost-model budget: every simulation, training step (one minibatch: forward, loss 2-14,
/// backward, Adam), real environment step, decision and episode is charged its price, and the run
/// stops at the first decision where the charge reaches `cost`. Prices are in one unit of the
/// user's choice (conventionally the simulation's, `simulation = 1`); only their ratios matter.
/// It is the thesis's wall-clock budget with the machine taken out: a run under it is
/// deterministic, and a run under a cost model that charges no less for anything is a prefix of
/// it (see `sweep::load::truncate`).
///
/// `decision` and `episode` are the fixed costs of the thesis's code (docs/results/costmodel/
/// thesis-ratio.md): per decision a deepcopy of the environment and a root `predict_pi`, per
/// episode a fresh process that builds the graph, opens a session, restores and saves the
/// checkpoint. A decision is one actor's search and real step, so decisions are counted as the
/// real environment steps (`env_step` prices the environment's own step, `decision` the rest);
/// an episode is charged when it begins (every actor's episode in progress counts).
// Serialized as a table (the fixed costs only where not 0, so older records read the same);
// read through `Budget`'s deserializer (`CostBudget::from_pairs`).
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct CostBudget {
    /// The budget X, in the prices' unit.
    pub cost: f64,
    /// c_sim: the price of one simulation (of one tree); 1 where not given.
    pub simulation: f64,
    /// c_train: the price of one training step (one minibatch).
    pub train_step: f64,
    /// c_env: the price of one real environment step (one decision of one actor); 0 where not
    /// given.
    pub env_step: f64,
    /// c_dec: the fixed price of one decision beside its simulations and its real step; 0 where
    /// not given.
    #[serde(skip_serializing_if = "is_zero_price")]
    pub decision: f64,
    /// c_ep: the fixed price of one episode, charged when it begins; 0 where not given.
    #[serde(skip_serializing_if = "is_zero_price")]
    pub episode: f64,
}

fn is_zero_price(x: &f64) -> bool {
    *x == 0.0
}

/// What a cost model charges for: a run's counters so far (all actors).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Counts {
    /// Simulations, summed over the trees.
    pub simulations: f64,
    /// Training steps (minibatches).
    pub train_steps: f64,
    /// Real environment steps (= decisions, one per actor and step).
    pub env_steps: f64,
    /// Episodes begun (finished ones and those in progress).
    pub episodes: f64,
}

impl CostBudget {
    /// The charge of counts `k` (in the prices' unit):
    /// `c_sim·sims + c_train·steps + (c_env + c_dec)·env_steps + c_ep·episodes`.
    pub fn charge(&self, k: &Counts) -> f64 {
        self.simulation * k.simulations
            + self.train_step * k.train_steps
            + (self.env_step + self.decision) * k.env_steps
            + self.episode * k.episodes
    }

    /// Whether a run under this budget contains the run under cost model `c`, so that `c`'s run
    /// is a cut of this one (`sweep::load::truncate`): `c` charges a simulation the same and
    /// everything else at least as much (every prefix's charge under `c` is then at least its
    /// charge here), and costs no more.
    pub fn contains(&self, c: &CostBudget) -> bool {
        c.simulation == self.simulation
            && c.train_step >= self.train_step
            && c.env_step >= self.env_step
            && c.decision >= self.decision
            && c.episode >= self.episode
            && c.cost <= self.cost
    }

    /// c_train / c_sim.
    pub fn ratio(&self) -> f64 {
        self.train_step / self.simulation
    }

    /// The same prices with training charged `ratio` simulations per step and budget `cost`.
    pub fn at_ratio(&self, ratio: f64, cost: f64) -> CostBudget {
        CostBudget {
            cost,
            train_step: ratio * self.simulation,
            ..*self
        }
    }

    /// Every price finite and >= 0, the simulation's and the budget > 0.
    pub fn check(&self) -> Result<()> {
        let ok = |x: f64| x.is_finite() && x >= 0.0;
        let positive = |x: f64| x.is_finite() && x > 0.0;
        let valid = positive(self.cost)
            && positive(self.simulation)
            && ok(self.train_step)
            && ok(self.env_step)
            && ok(self.decision)
            && ok(self.episode);
        if !valid {
            return Err(Error::config(format!(
                "cost budget {self} is not valid: cost and simulation must be positive, train_step, env_step, decision and episode >= 0 (all finite)"
            )));
        }
        Ok(())
    }

    /// A cost budget from its keys and values (a config file's table, Python's dict), read as
    /// the flag form: errors name an unknown or missing key.
    pub fn from_pairs<'a>(pairs: impl IntoIterator<Item = (&'a str, f64)>) -> Result<Budget> {
        let parts: Vec<String> = pairs.into_iter().map(|(k, v)| format!("{k}={v}")).collect();
        CostBudget::parse(&parts.join(",")).map(Budget::Cost)
    }

    /// `cost=X,simulation=..,train_step=..,env_step=..,decision=..,episode=..` (any order;
    /// `simulation` defaults to 1, `env_step`, `decision` and `episode` to 0).
    fn parse(s: &str) -> Result<Self> {
        let bad = |why: String| {
            Error::config(format!(
                "cost budget `{s}` not understood ({why}): write `cost=500000,simulation=1,train_step=10,env_step=0`"
            ))
        };
        let (mut cost, mut sim, mut train, mut env) = (None, 1.0, None, 0.0);
        let (mut decision, mut episode) = (0.0, 0.0);
        for part in s.split(',').map(str::trim).filter(|p| !p.is_empty()) {
            let (k, v) = part
                .split_once('=')
                .ok_or_else(|| bad(format!("`{part}` is not key=value")))?;
            let v: f64 = v
                .trim()
                .parse()
                .map_err(|_| bad(format!("`{}` is not a number", v.trim())))?;
            match k.trim() {
                "cost" => cost = Some(v),
                "simulation" => sim = v,
                "train_step" => train = Some(v),
                "env_step" => env = v,
                "decision" => decision = v,
                "episode" => episode = v,
                other => {
                    return Err(bad(format!(
                        "unknown key `{other}`; the keys are cost, simulation, train_step, env_step, decision, episode"
                    )));
                }
            }
        }
        let b = CostBudget {
            cost: cost.ok_or_else(|| bad("no `cost`".into()))?,
            simulation: sim,
            train_step: train.ok_or_else(|| bad("no `train_step`".into()))?,
            env_step: env,
            decision,
            episode,
        };
        b.check()?;
        Ok(b)
    }
}

impl fmt::Display for CostBudget {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(
            f,
            "cost={},simulation={},train_step={},env_step={}",
            self.cost, self.simulation, self.train_step, self.env_step
        )?;
        // The fixed costs only where charged, so a budget without them prints as before.
        if self.decision != 0.0 {
            write!(f, ",decision={}", self.decision)?;
        }
        if self.episode != 0.0 {
            write!(f, ",episode={}", self.episode)?;
        }
        Ok(())
    }
}

impl FromStr for Budget {
    type Err = Error;
    /// `120s`, `5m`, `1.5h`, `200000sims`, `200ksims`, `2Msims`,
    /// `cost=500000,simulation=1,train_step=10,env_step=0`.
    fn from_str(s: &str) -> Result<Self> {
        let t = s.trim();
        if t.contains('=') {
            return CostBudget::parse(t).map(Budget::Cost);
        }
        let bad = || {
            Error::config(format!(
                "budget `{s}` not understood: write seconds (`120s`, `5m`, `1h`), simulations (`200000sims`, `200ksims`) or a cost model (`cost=500000,simulation=1,train_step=10,env_step=0`)"
            ))
        };
        let budget = if let Some(n) = t.strip_suffix("sims") {
            let (digits, mult) = match n.chars().last() {
                Some('k') => (&n[..n.len() - 1], 1e3),
                Some('M') => (&n[..n.len() - 1], 1e6),
                _ => (n, 1.0),
            };
            let v: f64 = digits.parse().map_err(|_| bad())?;
            Budget::Simulations((v * mult).round() as u64)
        } else {
            let (digits, mult) = match t.chars().last() {
                Some('s') => (&t[..t.len() - 1], 1.0),
                Some('m') => (&t[..t.len() - 1], 60.0),
                Some('h') => (&t[..t.len() - 1], 3600.0),
                _ => return Err(bad()),
            };
            Budget::Seconds(digits.parse::<f64>().map_err(|_| bad())? * mult)
        };
        match budget {
            Budget::Seconds(x) if !(x.is_finite() && x > 0.0) => Err(Error::config(format!(
                "budget `{s}` must be more than zero"
            ))),
            Budget::Simulations(0) => Err(Error::config(format!(
                "budget `{s}` must be more than zero"
            ))),
            b => Ok(b),
        }
    }
}

impl Budget {
    /// The same kind of budget scaled by `k` (`--quick`): seconds, simulations or the cost X.
    pub fn scaled(self, k: f64) -> Budget {
        match self {
            Budget::Simulations(n) => Budget::Simulations(((n as f64 * k) as u64).max(1)),
            Budget::Seconds(s) => Budget::Seconds(s * k),
            Budget::Cost(c) => Budget::Cost(CostBudget {
                cost: c.cost * k,
                ..c
            }),
        }
    }

    /// What the budget counts, in words (`wall-clock`, `simulations`, `cost model`), for reports.
    pub fn kind(&self) -> &'static str {
        match self {
            Budget::Seconds(_) => "wall-clock",
            Budget::Simulations(_) => "simulations",
            Budget::Cost(_) => "cost model",
        }
    }
}

impl fmt::Display for Budget {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Budget::Seconds(s) => write!(f, "{s}s"),
            Budget::Simulations(n) => write!(f, "{n}sims"),
            Budget::Cost(c) => c.fmt(f),
        }
    }
}

impl Serialize for Budget {
    fn serialize<S: serde::Serializer>(&self, s: S) -> std::result::Result<S::Ok, S::Error> {
        match self {
            // The table form the config file takes: `budget = { cost = X, simulation = .. }`.
            Budget::Cost(c) => c.serialize(s),
            other => s.serialize_str(&other.to_string()),
        }
    }
}

impl<'de> Deserialize<'de> for Budget {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> std::result::Result<Self, D::Error> {
        #[derive(Deserialize)]
        #[serde(untagged)]
        enum Form {
            Text(String),
            // Read as numbers by key, so a wrong key gets CostBudget::parse's error naming it.
            Table(std::collections::BTreeMap<String, f64>),
        }
        match Form::deserialize(d)? {
            Form::Text(s) => s.parse(),
            Form::Table(t) => CostBudget::from_pairs(t.iter().map(|(k, v)| (k.as_str(), *v))),
        }
        .map_err(serde::de::Error::custom)
    }
}

/// The value target V_hat stored with each decision.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum ValueTarget {
    /// The root's mean value estimate after the search (the thesis).
    RootValue,
    /// The discounted return the episode actually collected from that decision on.
    EpisodeReturn,
}

/// Network and optimizer settings (Table A-1).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct NetConfig {
    /// h1 = h2.
    pub hidden: usize,
    /// The hidden layers' nonlinearity (ELU in Table A-1).
    pub activation: Activation,
    /// Adam learning rate alpha.
    pub lr: f64,
    /// Adam epsilon.
    pub eps: f64,
    /// Minibatch size.
    pub batch_size: usize,
    /// Who runs a training step (forward, loss 2-14, backward, Adam): the fused kernel or candle.
    /// Both use the same Adam, so a checkpoint of one resumes under the other.
    #[serde(default)]
    pub trainer: TrainerKind,
    /// Threads a training step may use; more than 1 only splits minibatches of at least
    /// `eval::fused_train::PARALLEL_ROWS` rows (the fused trainer; candle uses the run's pool).
    #[serde(default = "one")]
    pub train_threads: usize,
}

/// Who runs a training step.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum TrainerKind {
    /// `eval::FusedTrainer`: one pass over preallocated buffers, on one thread by default.
    #[default]
    Fused,
    /// candle's autograd over `Mlp::loss` (the reference; about 10x slower at batch 16).
    Candle,
}

impl fmt::Display for TrainerKind {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            TrainerKind::Fused => "fused",
            TrainerKind::Candle => "candle",
        })
    }
}

impl FromStr for TrainerKind {
    type Err = Error;
    fn from_str(s: &str) -> Result<Self> {
        match s {
            "fused" => Ok(TrainerKind::Fused),
            "candle" => Ok(TrainerKind::Candle),
            other => Err(Error::config(format!(
                "unknown trainer `{other}`; valid: fused, candle"
            ))),
        }
    }
}

fn one() -> usize {
    1
}

/// One training run.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TrainConfig {
    /// Registry name, reward variant included (`cartpole`, `mountaincar-norm`, ...).
    pub env: String,
    /// Decisions per episode; absent: the environment's default.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub episode_limit: Option<usize>,
    /// The search preset the `search` table started from (for records).
    pub preset: String,
    /// When the run stops: wall-clock seconds or total simulations.
    pub budget: Budget,
    /// The run's seed: episode resets, network initialization, tree keys, the search's seed and the
    /// replay shuffles all derive from it.
    pub seed: u64,
    /// Actors: environments played in parallel, one tree each (1 = the thesis).
    pub actors: usize,
    /// Train after every this many finished episodes.
    pub train_every: usize,
    /// Replay memory size (FIFO).
    pub replay_size: usize,
    /// What V_hat is: the root's value after the search (the thesis) or the episode's return.
    pub value_target: ValueTarget,
    /// AlphaZero's exploring moves: the first this many decisions of every episode play an action
    /// drawn from the policy target pi_hat (the root visit counts to the power tau, 2-13) instead
    /// of the search's choice, from a stream keyed by the run's seed, the episode and the
    /// decision. 0 (the default, and the thesis) always plays the search's choice. Self-play of a
    /// game, whose every episode starts from the same position, needs it (the `tictactoe`
    /// preset: 6 of its at most 9 moves).
    #[serde(default, skip_serializing_if = "is_zero")]
    pub sampled_moves: usize,
    /// Save a checkpoint every this many episodes (and always at the end).
    pub checkpoint_every: usize,
    /// Also save one whenever this many seconds of wall-clock have passed since the last (0: only
    /// by episodes), so a killed run loses at most about this much work.
    #[serde(default = "default_checkpoint_seconds")]
    pub checkpoint_every_s: f64,
    /// Log every decision of the first 5 episodes and of every this many episodes after them to
    /// `decisions.jsonl` (0: none). About 330 bytes per decision: every episode of a 300 s CartPole
    /// run would be 40 MB.
    pub log_decisions_every: usize,
    /// CPU threads for search and network (0: one per core).
    pub threads: usize,
    /// Search executor: `cpu`, `gpu` or `auto` (a hardware GPU if there is one, else the CPU).
    #[serde(default)]
    pub backend: crate::planner::BackendChoice,
    /// wgpu adapter for the GPU backend: `auto`, `hardware` or `software`.
    #[serde(default = "default_adapter")]
    pub adapter: String,
    /// The network and its optimizer (Table A-1).
    pub net: NetConfig,
    /// The search settings (the `search` table, starting from `preset`).
    pub search: SearchConfig,
}

/// Environments with presets.
pub const ENV_PRESETS: &[&str] = &["cartpole", "mountaincar", "acrobot", "racecar", "tictactoe"];

impl TrainConfig {
    /// Table A-1 for the environment family of `env`, with the search preset `preset`
    /// (`original`, `no-bias`, `parent-init`, `thesis`, `uct`). Default n_MCTS: 32 (16 for
    /// cartpole, 32 elsewhere), the middle of each environment's grid. A two-player game
    /// (`tictactoe`, not in the thesis) gets a row of grove's and self-play's settings
    /// (`TrainConfig::game_preset`); its search preset is best `grove` (`tests/selfplay.rs`).
    pub fn preset(env: &str, preset: &str) -> Result<Self> {
        let (spec, reward) = crate::env::lookup(env)?;
        let mut search = SearchConfig::preset(preset)?;
        // (alpha, eps, h, c_max, c_min, decay steps, beta, eta, n_MCTS); adaptive n_MCTS: `make_adaptive`.
        let (lr, eps, hidden, c_max, c_min, decay, beta, eta, n) = match spec.name {
            "cartpole" => (1e-3, 1e-4, 256, 0.8, 0.05, 500, Some(1e-3), 1e3, 16),
            // The thesis ran mountain car without return normalization (Table A-1 leaves it empty).
            "mountaincar" => (1e-3, 1e-6, 128, 5.0, 0.5, 5000, None, 1e3, 32),
            "acrobot" => (5e-4, 1e-4, 256, 1.0, 0.05, 5000, Some(1e-3), 1e3, 32),
            "racecar" => (1e-3, 1e-5, 256, 1.0, 0.05, 1500, Some(1e-2), 1e3, 32),
            // Not the thesis's (see `TrainConfig::game_preset` for the rest): mctx's c = 1.25, a
            // prior variance of the +-1 outcomes, and n = 16 (more games per simulation, with
            // flatter visit counts to sample the first moves from, trained better than n = 32 or
            // 64 at the same budget; `tests/selfplay.rs`).
            "tictactoe" => (1e-3, 1e-8, 64, 1.25, 1.25, 0, Some(1e-2), 1.0, 16),
            other => {
                return Err(Error::config(format!(
                    "no training preset for `{other}`; presets exist for {}",
                    ENV_PRESETS.join(", ")
                )));
            }
        };
        search.c = match preset {
            // Figs. 3-5 and 3-7 name c_UCB = 0.5 (a constant: the captions give no decay).
            "reward-norm" | "adaptive-norm" => CSchedule::constant(0.5),
            _ => CSchedule {
                c_max,
                c_min,
                decay_steps: decay,
                per: DecayUnit::Decisions,
            },
        };
        if preset == "reward-norm" && reward != crate::env::RewardVariant::Norm {
            return Err(Error::config(if spec.norm {
                format!(
                    "preset `reward-norm` is the original algorithm on the fixed reward normalization (Fig. 3-5): use --env {}-norm",
                    spec.name
                )
            } else {
                format!(
                    "preset `reward-norm` is the original algorithm on a fixed reward normalization (Fig. 3-5), which {} has none of (a game's rewards are its outcome): use --preset original",
                    spec.name
                )
            }));
        }
        search.simulations = Simulations::Fixed { n };
        search.beta = beta.unwrap_or(1e-3);
        // Table A-1 leaves beta empty for MountainCar: the chapter-4 runs there did not normalize.
        if beta.is_none() && matches!(preset, "chapter4" | "thesis" | "gumbel") {
            search.q_norm = QNorm::None;
        }
        search.eta = eta;
        let cfg = TrainConfig {
            env: env.to_string(),
            episode_limit: None,
            preset: preset.to_string(),
            budget: Budget::Seconds(120.0),
            seed: 0,
            actors: 1,
            train_every: 1,
            replay_size: 5000,
            value_target: ValueTarget::RootValue,
            sampled_moves: 0,
            checkpoint_every: 50,
            checkpoint_every_s: default_checkpoint_seconds(),
            log_decisions_every: 10,
            threads: 0,
            backend: crate::planner::BackendChoice::Cpu,
            adapter: default_adapter(),
            net: NetConfig {
                hidden,
                activation: Activation::Elu,
                lr,
                eps,
                batch_size: 16,
                trainer: TrainerKind::Fused,
                train_threads: 1,
            },
            search,
        };
        Ok(if crate::env::make(env)?.zero_sum() {
            cfg.game_preset()
        } else {
            cfg
        })
    }

    /// What a two-player game's self-play changes in a preset: AlphaZero's value target z (the
    /// game's outcome, from each mover's view: `Actor::value_targets`), exploring first moves
    /// ([`TrainConfig::sampled_moves`]: 6 of tic-tac-toe's at most 9) and, where the search
    /// preset has none, Dirichlet root noise (alpha 1: about 10 over the 5 legal moves of a
    /// typical position, AlphaZero's rule of thumb), since every game starts from the same
    /// position. Tic-tac-toe's run (the one game with a preset) is small: 8 actors training after
    /// every 8 games on the last 2000 positions, for 2M simulations (seconds).
    fn game_preset(mut self) -> Self {
        self.value_target = ValueTarget::EpisodeReturn;
        self.sampled_moves = 6;
        self.actors = 8;
        self.train_every = 8;
        self.replay_size = 2000;
        self.budget = Budget::Simulations(2_000_000);
        if self.search.root_noise.is_none() && self.search.formula != Formula::Gumbel {
            self.search.root_noise = Some(RootNoise {
                alpha: 1.0,
                fraction: 0.25,
            });
        }
        self
    }

    /// Switches to adaptive n_MCTS (4-1) with this environment's Table A-1 values (cartpole, which
    /// the thesis did not run adaptively, gets 8 / 4 / 32).
    pub fn make_adaptive(&mut self) -> Result<()> {
        let (spec, _) = crate::env::lookup(&self.env)?;
        let (n_base, n_min, n_max) = match spec.name {
            "mountaincar" => (16, 8, 64),
            "acrobot" => (32, 8, 32),
            "racecar" => (16, 9, 64),
            _ => (8, 4, 32),
        };
        self.search.simulations = Simulations::Adaptive {
            n_base,
            n_min,
            n_max,
            baseline: Baseline::AllHistory,
        };
        Ok(())
    }

    /// The preset, overridden by the keys of a TOML document (any subset of the fields; an unknown
    /// key is an error naming it).
    pub fn with_toml(&self, text: &str, origin: &str) -> Result<Self> {
        let overrides: toml::Table = text
            .parse()
            .map_err(|e| Error::config(format!("{origin} is not valid TOML: {e}")))?;
        let mut base = toml::Table::try_from(self)
            .map_err(|e| Error::config(format!("serializing the config: {e}")))?;
        merge(&mut base, overrides);
        let merged: TrainConfig = toml::Value::Table(base)
            .try_into()
            .map_err(|e| Error::config(format!("{origin}: {e}")))?;
        Ok(merged)
    }

    /// The `config.toml` of run folder `dir`; errors name the file.
    pub fn read_run(dir: &std::path::Path) -> Result<Self> {
        let path = dir.join("config.toml");
        let text = std::fs::read_to_string(&path).map_err(|e| {
            Error::io(
                format!("reading {} (is this a run folder?)", path.display()),
                e,
            )
        })?;
        toml::from_str(&text).map_err(|e| Error::config(format!("{}: {e}", path.display())))
    }

    /// The whole config as TOML (what `config.toml` of a run holds).
    pub fn to_toml(&self) -> Result<String> {
        toml::to_string_pretty(self)
            .map_err(|e| Error::config(format!("serializing the config: {e}")))
    }

    /// Checks every value before any work starts.
    pub fn validate(&self) -> Result<()> {
        // Refuses what makes no sense for the environment (a game's `-norm` variant or episode
        // limit: `env::make_with`).
        crate::env::make_with(
            &self.env,
            crate::env::EnvOptions {
                episode_limit: self.episode_limit,
            },
        )?;
        self.search.validate()?;
        if let Budget::Cost(c) = &self.budget {
            c.check()?;
        }
        let bad = |m: String| Err(Error::config(m));
        if self.actors == 0 {
            return bad("actors must be at least 1".into());
        }
        if self.train_every == 0 {
            return bad("train_every must be at least 1 episode".into());
        }
        if self.net.batch_size == 0 {
            return bad("net.batch_size must be at least 1".into());
        }
        if self.replay_size < self.net.batch_size {
            return bad(format!(
                "replay_size = {} is smaller than one minibatch (net.batch_size = {}); raise replay_size",
                self.replay_size, self.net.batch_size
            ));
        }
        if self.net.hidden == 0 {
            return bad("net.hidden must be at least 1".into());
        }
        if self.net.train_threads == 0 {
            return bad("net.train_threads must be at least 1".into());
        }
        let positive = |x: f64| x.is_finite() && x > 0.0;
        if !positive(self.net.lr) || !positive(self.net.eps) {
            return bad(format!(
                "net.lr = {} and net.eps = {} must be positive",
                self.net.lr, self.net.eps
            ));
        }
        crate::backend::gpu::AdapterChoice::parse(&self.adapter)?;
        if self.episode_limit == Some(0) {
            return bad("episode_limit must be at least 1".into());
        }
        if !(self.checkpoint_every_s.is_finite() && self.checkpoint_every_s >= 0.0) {
            return bad(format!(
                "checkpoint_every_s = {} must be a number of seconds >= 0",
                self.checkpoint_every_s
            ));
        }
        self.check_sizes()?;
        Ok(())
    }

    /// Every size a user can give against a sane maximum, and the memory they need together
    /// against the memory this machine has: checked before anything is allocated or spawned.
    fn check_sizes(&self) -> Result<()> {
        use crate::limits::{self as lim, check_max};
        let limits: [(&str, usize, usize); 7] = [
            ("actors", self.actors, lim::MAX_ACTORS),
            ("threads", self.threads, lim::max_threads()),
            (
                "net.train_threads",
                self.net.train_threads,
                lim::max_threads(),
            ),
            ("net.hidden", self.net.hidden, lim::MAX_HIDDEN),
            ("net.batch_size", self.net.batch_size, 1 << 20),
            ("replay_size", self.replay_size, 1 << 28),
            (
                "n_MCTS (simulations per search)",
                self.search.simulations.max_per_search() as usize,
                lim::MAX_SIMULATIONS,
            ),
        ];
        for (what, value, max) in limits {
            check_max(what, value, max)?;
        }
        let need = self.memory_estimate()?;
        lim::check_memory(
            need.total(),
            format_args!("this run ({need})"),
            "lower actors, capacity, net.hidden or replay_size",
        )
    }

    /// What the run will hold in memory, estimated from the config alone (`grove train
    /// --dry-run` prints it).
    pub fn memory_estimate(&self) -> Result<MemoryEstimate> {
        let env = crate::env::make(&self.env)?;
        let (o, a, s) = (env.obs_size(), env.num_actions(), env.state_size());
        let h = self.net.hidden;
        let shape = crate::forest::Shape {
            trees: self.actors,
            capacity: self.search.resolved_capacity(),
            actions: a,
            state_size: s,
        };
        let forest = crate::forest::Forest::bytes_for(shape);
        // Parameters: o h + h + h h + h + a h + a + h + 1.
        let params = o * h + h + h.saturating_mul(h) + h + a * h + a + h + 1;
        // The weights, Adam's two moments, the gradients and the fused trainer's copies of the
        // weights and gradients; candle holds one more copy of each during a step.
        let network = params.saturating_mul(4 * 7);
        // The trainer's [M, h] activations (8 arrays) and the forward's [128, h] chunks.
        let scratch = self
            .net
            .batch_size
            .saturating_mul(h)
            .saturating_mul(4 * 8)
            .saturating_add(128usize.saturating_mul(h).saturating_mul(4 * 3 * 2));
        let replay = self.replay_size.saturating_mul(4 * (o + a + 1));
        Ok(MemoryEstimate {
            forest,
            network,
            scratch,
            replay,
        })
    }
}

/// Bytes a run holds, by part (see [`TrainConfig::memory_estimate`]).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct MemoryEstimate {
    /// The actors' search trees (`Forest::bytes_for`).
    pub forest: usize,
    /// The network's weights, Adam moments and gradients.
    pub network: usize,
    /// Activations of the training step and of the search's forward.
    pub scratch: usize,
    /// The replay memory's observations, policy and value targets.
    pub replay: usize,
}

impl MemoryEstimate {
    /// The sum of the parts, bytes.
    pub fn total(&self) -> usize {
        self.forest
            .saturating_add(self.network)
            .saturating_add(self.scratch)
            .saturating_add(self.replay)
    }
}

impl std::fmt::Display for MemoryEstimate {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "trees {}, network {}, activations {}, replay {}",
            human_bytes(self.forest),
            human_bytes(self.network),
            human_bytes(self.scratch),
            human_bytes(self.replay)
        )
    }
}

pub use crate::limits::human_bytes;

fn is_zero(n: &usize) -> bool {
    *n == 0
}

fn default_checkpoint_seconds() -> f64 {
    30.0
}

fn default_adapter() -> String {
    "auto".into()
}

/// Recursively overlays `over` on `base` (tables merge, other values replace).
fn merge(base: &mut toml::Table, over: toml::Table) {
    for (k, v) in over {
        match (base.get_mut(&k), v) {
            (Some(toml::Value::Table(b)), toml::Value::Table(o)) => merge(b, o),
            (_, v) => {
                base.insert(k, v);
            }
        }
    }
}
