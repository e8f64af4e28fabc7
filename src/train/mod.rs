//! The AlphaZero loop of the thesis under a budget (chapter 4, Fig. 4-1): search every decision
//! from the (reused) tree, take the most visited action, store (observation, pi_hat, V_hat), and
//! after every finished episode train one epoch over the replay memory in minibatches (loss 2-14).
//!
//! B actors play B environments at once, one tree each, their leaves evaluated in one batch;
//! B = 1 is the thesis's setting.

pub mod config;
pub mod replay;

pub use config::{Budget, NetConfig, TrainConfig, TrainerKind, ValueTarget};
pub use replay::Replay;

use crate::backend::gpu::AdapterChoice;
use crate::env::{self, BatchEnv, EnvOptions};
use crate::error::{Error, Result};
use crate::eval::FusedTrainer;
use crate::eval::mlp::{Adam, Loss, Mlp, MlpShape};
use crate::planner::{EvalSpec, Planner, Searcher};
use crate::report::{self, CsvWriter, JsonlWriter, plot};
use crate::rng;
use crate::search::TreeStat;
use candle_core::{Device, Tensor};
use serde::{Deserialize, Serialize};
use std::collections::HashMap;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::Instant;

/// Columns of `episodes.csv` (wall_s is the only one that depends on the machine's speed).
pub const EPISODE_COLUMNS: &[&str] = &[
    "episode",
    "actor",
    "wall_s",
    "env_steps",
    "return",
    "length",
    "mean_entropy",
    "mean_value_loss",
    "mean_policy_loss",
    "simulations",
    "mean_n_adt",
    "mean_root_variance",
    "mean_variance_baseline",
    "raw_return",
    "search_s",
    "train_s",
    "other_s",
];

/// One finished episode (a row of `episodes.csv`).
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct EpisodeRecord {
    pub episode: u64,
    pub actor: usize,
    /// Seconds since the run began (resumed runs continue the count).
    pub wall_s: f64,
    /// Real environment steps of the run so far, this episode included.
    pub env_steps: u64,
    /// The return in the rewards the agent trains on (for `-norm` environments, the normalized ones).
    pub ret: f64,
    pub length: usize,
    /// Mean H(pi_hat) over the episode's decisions (nats).
    pub mean_entropy: f64,
    /// Loss (2-14) parts of the training epoch that followed the episode (NaN if none ran).
    pub value_loss: f64,
    pub policy_loss: f64,
    /// Simulations searched during the episode.
    pub simulations: u64,
    pub mean_n_adt: f64,
    pub mean_root_variance: f64,
    pub mean_baseline: f64,
    /// The return in the environment's own rewards (Gymnasium's, or the racecar's distance): equal
    /// to `ret` except for `-norm` environments, so variants with other rewards compare on one scale.
    pub raw_return: f64,
    /// Where the run's wall-clock went since the previous row (see [`TimeSplit`]).
    pub time: TimeSplit,
}

/// Where wall-clock seconds went: in [`Searcher::search`] (the simulations, the root evaluation
/// included), in training (the epochs and handing the new weights to the search), and the rest
/// (the real environment step, tree reuse, records, checkpoints). In `episodes.csv` each row holds
/// the seconds since the previous row, so the columns sum to the run's time; `summary.json` holds
/// the totals.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct TimeSplit {
    pub search_s: f64,
    pub train_s: f64,
    pub other_s: f64,
}

impl TimeSplit {
    /// The fraction of the time spent searching (NaN for none at all).
    pub fn search_share(&self) -> f64 {
        self.search_s / (self.search_s + self.train_s + self.other_s)
    }

    fn minus(&self, earlier: &TimeSplit) -> TimeSplit {
        TimeSplit {
            search_s: self.search_s - earlier.search_s,
            train_s: self.train_s - earlier.train_s,
            other_s: self.other_s - earlier.other_s,
        }
    }
}

impl EpisodeRecord {
    fn fields(&self) -> Vec<String> {
        vec![
            self.episode.to_string(),
            self.actor.to_string(),
            format!("{:.3}", self.wall_s),
            self.env_steps.to_string(),
            format!("{}", self.ret),
            self.length.to_string(),
            format!("{:.6}", self.mean_entropy),
            format!("{:.6}", self.value_loss),
            format!("{:.6}", self.policy_loss),
            self.simulations.to_string(),
            format!("{:.3}", self.mean_n_adt),
            format!("{:.6}", self.mean_root_variance),
            format!("{:.6}", self.mean_baseline),
            format!("{}", self.raw_return),
            format!("{:.4}", self.time.search_s),
            format!("{:.4}", self.time.train_s),
            format!("{:.4}", self.time.other_s),
        ]
    }
}

/// One decision, as logged to `decisions.jsonl` (the diagnostics of Figs. 3-8, 4-9, 4-10, 4-13).
#[derive(Clone, Debug, Serialize)]
pub struct DecisionRecord<'a> {
    pub episode: u64,
    pub step: usize,
    pub actor: usize,
    pub obs: &'a [f32],
    pub action: u32,
    pub pi_hat: &'a [f32],
    pub q: &'a [f32],
    pub q_norm: &'a [f32],
    pub explore: &'a [f32],
    pub root_value: f32,
    pub root_variance: f32,
    pub baseline: f32,
    pub n_adt: u32,
    pub simulations: u32,
    /// argmax of the network's prior at the root: where it differs from `action`, search and
    /// network disagree (Fig. 4-13).
    pub net_argmax: u32,
}

/// What the progress callback sees after every finished episode.
#[derive(Clone, Debug)]
pub struct Progress {
    pub episodes: u64,
    pub last_return: f64,
    /// Mean return of the last 20 episodes.
    pub mean20: f64,
    pub simulations: u64,
    pub elapsed_s: f64,
    /// Simulations per second since the run (or resume) began.
    pub sims_per_s: f64,
    /// Fraction of the budget spent, in [0, 1].
    pub spent: f64,
}

/// The end of a run.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct Summary {
    pub run_dir: PathBuf,
    pub episodes: u64,
    pub env_steps: u64,
    pub simulations: u64,
    pub elapsed_s: f64,
    /// Mean return of the last 20 episodes (or of all, if fewer; NaN, written `null`, for none).
    #[serde(deserialize_with = "f64_or_nan")]
    pub mean_last20: f64,
    #[serde(deserialize_with = "f64_or_nan")]
    pub best_mean20: f64,
    /// Where the whole run's time went (resumed runs: all sessions together).
    #[serde(default)]
    pub time: TimeSplit,
    /// `time.search_s` over the run's time: near 1, the run is in the thesis's search-dominated
    /// regime; the rest went to training and bookkeeping.
    #[serde(default, deserialize_with = "f64_or_nan")]
    pub search_share: f64,
    /// Who ran the training steps (summaries written before the field existed: candle, the only
    /// trainer then).
    #[serde(default = "candle_trainer")]
    pub trainer: TrainerKind,
}

fn candle_trainer() -> TrainerKind {
    TrainerKind::Candle
}

/// An f64 that JSON wrote as `null` (serde_json writes NaN so) reads back as NaN.
fn f64_or_nan<'de, D: serde::Deserializer<'de>>(d: D) -> std::result::Result<f64, D::Error> {
    Ok(Option::<f64>::deserialize(d)?.unwrap_or(f64::NAN))
}

/// The counters a checkpoint keeps (with the weights, optimizer and replay in safetensors).
#[derive(Clone, Debug, Serialize, Deserialize)]
struct Checkpoint {
    episodes: u64,
    next_episode_id: u64,
    env_steps: u64,
    simulations: u64,
    elapsed_s: f64,
    epochs: u64,
    decision_lines: u64,
    replay_head: usize,
    replay_pushed: u64,
    stats: Vec<TreeStat>,
    returns: Vec<f64>,
    /// Search and training seconds so far, and the split at the last recorded row.
    #[serde(default)]
    search_s: f64,
    #[serde(default)]
    train_s: f64,
    #[serde(default)]
    recorded: TimeSplit,
}

/// An episode in progress on one actor.
#[derive(Clone, Debug, Default)]
struct Actor {
    episode_id: u64,
    obs: Vec<f32>,
    policy: Vec<f32>,
    root_value: Vec<f32>,
    rewards: Vec<f32>,
    /// Sum of the raw rewards (see `EpisodeRecord::raw_return`).
    raw_return: f64,
    entropy: f64,
    simulations: u64,
    n_adt: f64,
    variance: f64,
    baseline: f64,
}

/// A training run: its config, network, optimizer, replay, planner and records.
pub struct Trainer {
    cfg: TrainConfig,
    env: Arc<dyn BatchEnv>,
    net: Mlp,
    adam: Adam,
    /// The fused training step (`net.trainer = fused`), holding its own copy of the parameters
    /// during an epoch; `None` trains with candle.
    fused: Option<FusedTrainer>,
    searcher: Searcher,
    /// `[B, S]` the actors' current root states.
    roots: Vec<f32>,
    /// Which backend (and adapter) runs the search, in words.
    backend_note: String,
    replay: Replay,
    run_dir: PathBuf,
    episodes_csv: CsvWriter,
    decisions: JsonlWriter,
    actors: Vec<Actor>,
    episodes: u64,
    next_episode_id: u64,
    env_steps: u64,
    simulations: u64,
    epochs: u64,
    elapsed_before: f64,
    returns: Vec<f64>,
    wall_points: Vec<(f64, f64)>,
    /// The raw-reward twin of a `-norm` environment (same dynamics), stepped beside it to record
    /// raw returns; `None` when the environment's rewards are raw already.
    raw_env: Option<Arc<dyn BatchEnv>>,
    /// Seconds spent searching and training (all sessions of the run).
    search_s: f64,
    train_s: f64,
    /// The time split when the last row of `episodes.csv` was written.
    recorded: TimeSplit,
}

/// Creates the environment a config names.
pub fn make_env(cfg: &TrainConfig) -> Result<Arc<dyn BatchEnv>> {
    make_env_named(&cfg.env, cfg)
}

/// Environment `name` with the options of `cfg` (e.g. the raw twin of a `-norm` environment).
fn make_env_named(name: &str, cfg: &TrainConfig) -> Result<Arc<dyn BatchEnv>> {
    Ok(Arc::from(env::make_with(
        name,
        EnvOptions {
            episode_limit: cfg.episode_limit,
        },
    )?))
}

/// The network a config describes, initialized from its seed.
pub fn make_net(cfg: &TrainConfig, env: &dyn BatchEnv) -> Result<Mlp> {
    Mlp::new(
        MlpShape {
            obs: env.obs_size(),
            hidden: cfg.net.hidden,
            actions: env.num_actions(),
            activation: cfg.net.activation,
        },
        rng::mix64(cfg.seed ^ 0x6e65_7477),
    )
}

impl Trainer {
    /// A new run in a fresh folder under `out` named after the config and the time; returns it
    /// ready to [`Trainer::run`].
    pub fn new(cfg: TrainConfig, out: &Path) -> Result<Self> {
        cfg.validate()?;
        let run_dir = unique_dir(out, &run_name(&cfg))?;
        Self::new_in(cfg, &run_dir)
    }

    /// A new run in exactly `run_dir` (created if needed; files of an earlier run there are
    /// replaced), e.g. one cell of a sweep.
    pub fn new_in(cfg: TrainConfig, run_dir: &Path) -> Result<Self> {
        cfg.validate()?;
        report::create_dir(run_dir)?;
        for stale in ["summary.json", "checkpoint.json", "checkpoint.safetensors"] {
            let _ = std::fs::remove_file(run_dir.join(stale));
        }
        report::write_atomic(&run_dir.join("config.toml"), cfg.to_toml()?.as_bytes())?;
        Self::open(cfg, run_dir.to_path_buf(), None)
    }

    /// Continues the run in `run_dir` from its last checkpoint (config from its `config.toml`).
    pub fn resume(run_dir: &Path) -> Result<Self> {
        let cfg = TrainConfig::read_run(run_dir)?;
        cfg.validate()?;
        let ck_path = run_dir.join("checkpoint.json");
        let ck_text = std::fs::read_to_string(&ck_path).map_err(|e| {
            Error::io(
                format!(
                    "reading {}: the run has no checkpoint to resume from",
                    ck_path.display()
                ),
                e,
            )
        })?;
        let ck: Checkpoint = serde_json::from_str(&ck_text)
            .map_err(|e| Error::config(format!("{}: {e}", ck_path.display())))?;
        Self::open(cfg, run_dir.to_path_buf(), Some(ck))
    }

    fn open(cfg: TrainConfig, run_dir: PathBuf, ck: Option<Checkpoint>) -> Result<Self> {
        crate::init_threads(cfg.threads);
        let env = make_env(&cfg)?;
        let net = make_net(&cfg, env.as_ref())?;
        let mut adam = Adam::new(net.vars(), cfg.net.lr, cfg.net.eps)?;
        let b = cfg.actors;
        let keys: Vec<u64> = (0..b as u64)
            .map(|t| rng::mix64(cfg.seed.wrapping_mul(1000).wrapping_add(t)))
            .collect();
        let mut search = cfg.search.clone();
        search.seed = cfg.seed;
        let s_size = env.state_size();
        let adapter = AdapterChoice::parse(&cfg.adapter)?;
        let (searcher, backend_note) = Searcher::new(
            cfg.backend,
            adapter,
            env.clone(),
            EvalSpec::Mlp(net.clone()),
            search,
            keys,
            cfg.threads,
        )?;
        let mut replay = Replay::new(cfg.replay_size, env.obs_size(), env.num_actions());
        let resumed = ck.is_some();
        let mut t = Trainer {
            episodes_csv: CsvWriter::open(&run_dir.join("episodes.csv"), EPISODE_COLUMNS, resumed)?,
            decisions: JsonlWriter::open(&run_dir.join("decisions.jsonl"), resumed)?,
            cfg,
            env,
            net,
            adam: adam.clone(),
            fused: None,
            searcher,
            roots: vec![0.0; b * s_size],
            backend_note,
            replay: replay.clone(),
            run_dir,
            actors: vec![Actor::default(); b],
            episodes: 0,
            next_episode_id: 0,
            env_steps: 0,
            simulations: 0,
            epochs: 0,
            elapsed_before: 0.0,
            returns: vec![],
            wall_points: vec![],
            raw_env: None,
            search_s: 0.0,
            train_s: 0.0,
            recorded: TimeSplit::default(),
        };
        if t.cfg.net.trainer == TrainerKind::Fused {
            t.fused = Some(FusedTrainer::new(&t.net, t.cfg.net.train_threads)?);
        }
        if let (spec, env::RewardVariant::Norm) = env::lookup(&t.cfg.env)? {
            t.raw_env = Some(make_env_named(spec.name, &t.cfg)?);
        }
        if let Some(ck) = ck {
            let st = candle_core::safetensors::load(
                t.run_dir.join("checkpoint.safetensors"),
                &Device::Cpu,
            )?;
            t.net.load(&t.run_dir.join("checkpoint.safetensors"))?;
            adam = Adam::new(t.net.vars(), t.cfg.net.lr, t.cfg.net.eps)?;
            adam.load_state(&st)?;
            let get = |k: &str| -> Result<Vec<f32>> {
                Ok(st
                    .get(k)
                    .map(|x| x.flatten_all().and_then(|x| x.to_vec1::<f32>()))
                    .transpose()?
                    .unwrap_or_default())
            };
            replay.restore(
                get("replay.obs")?,
                get("replay.policy")?,
                get("replay.value")?,
                ck.replay_head,
                ck.replay_pushed,
            );
            t.adam = adam;
            t.replay = replay;
            t.episodes = ck.episodes;
            t.next_episode_id = ck.next_episode_id;
            t.env_steps = ck.env_steps;
            t.simulations = ck.simulations;
            t.epochs = ck.epochs;
            t.elapsed_before = ck.elapsed_s;
            t.returns = ck.returns;
            t.search_s = ck.search_s;
            t.train_s = ck.train_s;
            t.recorded = ck.recorded;
            report::truncate_csv(&t.run_dir.join("episodes.csv"), ck.episodes as usize)?;
            truncate_lines(&t.run_dir.join("decisions.jsonl"), ck.decision_lines)?;
            t.episodes_csv =
                CsvWriter::open(&t.run_dir.join("episodes.csv"), EPISODE_COLUMNS, true)?;
            t.decisions = JsonlWriter::open(&t.run_dir.join("decisions.jsonl"), true)?;
            t.decisions.lines = ck.decision_lines;
            t.searcher.weights_changed(&t.net)?;
            let stats = t.searcher.stats_mut();
            for (dst, src) in stats.trees.iter_mut().zip(ck.stats) {
                *dst = src;
            }
            let (_, rows) = report::read_csv(&t.run_dir.join("episodes.csv"))?;
            t.wall_points = rows
                .iter()
                .filter_map(|r| Some((r.get(2)?.parse().ok()?, r.get(4)?.parse().ok()?)))
                .collect();
        }
        Ok(t)
    }

    pub fn run_dir(&self) -> &Path {
        &self.run_dir
    }

    pub fn config(&self) -> &TrainConfig {
        &self.cfg
    }

    /// Which backend (and adapter) runs the search, in words.
    pub fn backend(&self) -> &str {
        &self.backend_note
    }

    /// The network being trained.
    pub fn net(&self) -> &Mlp {
        &self.net
    }

    /// Runs until the budget is spent; `on_episode` sees the progress after every finished episode.
    /// Records are written as it goes; on error the records so far and the last checkpoint stay.
    pub fn run(&mut self, mut on_episode: impl FnMut(&Progress)) -> Result<Summary> {
        let start = Instant::now();
        let sims_at_start = self.simulations;
        let (b, s) = (self.cfg.actors, self.env.state_size());
        let limit = self.env.episode_limit();
        // Fresh episodes on every actor.
        let mut roots = vec![0.0f32; b * s];
        for t in 0..b {
            let id = self.start_episode(t);
            self.env.reset(
                rng::mix64(self.cfg.seed ^ id.wrapping_mul(0x9e37)),
                &mut roots[t * s..(t + 1) * s],
            )?;
        }
        self.searcher.set_roots(&roots)?;
        self.roots = roots;
        let mut obs = vec![0.0f32; self.env.obs_size()];
        let mut finished: Vec<EpisodeRecord> = vec![];
        let mut since_train = 0usize;
        let mut since_checkpoint = 0usize;
        let mut best_mean20 = f64::NEG_INFINITY;
        loop {
            let elapsed = self.elapsed_before + start.elapsed().as_secs_f64();
            if self.spent(elapsed) >= 1.0 {
                break;
            }
            let (episode_ctx, step_ctx) = (self.actors[0].episode_id, self.actors[0].rewards.len());
            let t0 = Instant::now();
            self.searcher
                .search()
                .map_err(|e| with_context(e, episode_ctx, step_ctx))?;
            self.search_s += t0.elapsed().as_secs_f64();
            let res = self.searcher.results().clone();
            for t in 0..b {
                self.env
                    .observe(&self.roots[t * s..(t + 1) * s], &mut obs)?;
                let r = res.tree(t);
                self.simulations += r.simulations as u64;
                let every = self.cfg.log_decisions_every as u64;
                let id = self.actors[t].episode_id;
                let log = every > 0 && (id < 5 || id.is_multiple_of(every));
                if log {
                    let net_argmax = argmax(&r.prior);
                    self.decisions.write(&DecisionRecord {
                        episode: self.actors[t].episode_id,
                        step: self.actors[t].rewards.len(),
                        actor: t,
                        obs: &obs,
                        action: r.action,
                        pi_hat: &r.policy,
                        q: &r.q,
                        q_norm: &r.q_norm,
                        explore: &r.explore,
                        root_value: r.root_value,
                        root_variance: r.return_var,
                        baseline: r.baseline,
                        n_adt: r.n_adt,
                        simulations: r.simulations,
                        net_argmax,
                    })?;
                }
                let a = &mut self.actors[t];
                a.obs.extend_from_slice(&obs);
                a.policy.extend_from_slice(&r.policy);
                a.root_value.push(r.root_value);
                a.entropy += r.entropy as f64;
                a.simulations += r.simulations as u64;
                a.n_adt += r.n_adt as f64;
                a.variance += r.return_var as f64;
                a.baseline += r.baseline as f64;
            }
            let raw_rewards = match &self.raw_env {
                Some(raw) => {
                    let (mut next, mut r, mut done) =
                        (self.roots.clone(), vec![0.0; b], vec![false; b]);
                    raw.step(&self.roots, &res.action, &mut next, &mut r, &mut done)?;
                    Some(r)
                }
                None => None,
            };
            let (next_states, rewards, terminated) = self.searcher.advance(&res.action)?;
            self.roots.copy_from_slice(&next_states);
            self.env_steps += b as u64;
            for t in 0..b {
                self.actors[t].rewards.push(rewards[t]);
                self.actors[t].raw_return +=
                    raw_rewards.as_ref().map_or(rewards[t], |r| r[t]) as f64;
                let len = self.actors[t].rewards.len();
                if terminated[t] || len >= limit {
                    let elapsed = self.elapsed_before + start.elapsed().as_secs_f64();
                    finished.push(self.finish_episode(t, elapsed));
                    let id = self.start_episode(t);
                    let mut state = vec![0.0f32; s];
                    self.env.reset(
                        rng::mix64(self.cfg.seed ^ id.wrapping_mul(0x9e37)),
                        &mut state,
                    )?;
                    self.searcher.reset_tree(t, &state)?;
                    self.roots[t * s..(t + 1) * s].copy_from_slice(&state);
                    since_train += 1;
                }
            }
            if since_train >= self.cfg.train_every && !finished.is_empty() {
                since_train = 0;
                let t0 = Instant::now();
                let loss = self.train_epoch(finished.last().map_or(0, |r| r.episode))?;
                self.searcher.weights_changed(&self.net)?;
                self.train_s += t0.elapsed().as_secs_f64();
                let elapsed = self.elapsed_before + start.elapsed().as_secs_f64();
                for mut rec in finished.drain(..) {
                    if let Some(l) = loss {
                        rec.value_loss = l.value as f64;
                        rec.policy_loss = l.policy as f64;
                    }
                    self.record_episode(&mut rec, elapsed)?;
                    since_checkpoint += 1;
                    let mean20 = mean_last(&self.returns, 20);
                    if self.returns.len() >= 20 {
                        best_mean20 = best_mean20.max(mean20);
                    }
                    let run_s = start.elapsed().as_secs_f64().max(1e-9);
                    on_episode(&Progress {
                        episodes: self.episodes,
                        last_return: rec.ret,
                        mean20,
                        simulations: self.simulations,
                        elapsed_s: elapsed,
                        sims_per_s: (self.simulations - sims_at_start) as f64 / run_s,
                        spent: self.spent(elapsed).min(1.0),
                    });
                }
                if self.cfg.checkpoint_every > 0 && since_checkpoint >= self.cfg.checkpoint_every {
                    since_checkpoint = 0;
                    let elapsed = self.elapsed_before + start.elapsed().as_secs_f64();
                    self.checkpoint(elapsed, true)?;
                }
            }
        }
        // Episodes that finished but await training are recorded without a loss.
        let elapsed = self.elapsed_before + start.elapsed().as_secs_f64();
        for mut rec in std::mem::take(&mut finished) {
            self.record_episode(&mut rec, elapsed)?;
        }
        self.decisions.flush()?;
        self.checkpoint(elapsed, false)?;
        self.net.save(&self.run_dir.join("weights.safetensors"))?;
        self.plot_returns()?;
        let summary = Summary {
            run_dir: self.run_dir.clone(),
            episodes: self.episodes,
            env_steps: self.env_steps,
            simulations: self.simulations,
            elapsed_s: elapsed,
            mean_last20: mean_last(&self.returns, 20),
            best_mean20: if best_mean20.is_finite() {
                best_mean20
            } else {
                mean_last(&self.returns, 20)
            },
            time: self.time_split(elapsed),
            search_share: self.time_split(elapsed).search_share(),
            trainer: self.cfg.net.trainer,
        };
        let json =
            serde_json::to_string_pretty(&summary).map_err(|e| Error::config(e.to_string()))?;
        report::write_atomic(&self.run_dir.join("summary.json"), json.as_bytes())?;
        Ok(summary)
    }

    /// Fraction of the budget spent.
    fn spent(&self, elapsed: f64) -> f64 {
        match self.cfg.budget {
            Budget::Seconds(s) => elapsed / s,
            Budget::Simulations(n) => self.simulations as f64 / n as f64,
        }
    }

    fn start_episode(&mut self, t: usize) -> u64 {
        let id = self.next_episode_id;
        self.next_episode_id += 1;
        self.actors[t] = Actor {
            episode_id: id,
            ..Actor::default()
        };
        id
    }

    /// Moves actor t's finished episode into the replay memory and returns its record (losses NaN
    /// until the following training epoch fills them in).
    fn finish_episode(&mut self, t: usize, elapsed: f64) -> EpisodeRecord {
        let (o, a) = (self.env.obs_size(), self.env.num_actions());
        let gamma = self.cfg.search.gamma as f64;
        let actor = std::mem::take(&mut self.actors[t]);
        let len = actor.rewards.len();
        let mut targets = actor.root_value.clone();
        if self.cfg.value_target == ValueTarget::EpisodeReturn {
            let mut g = 0.0f64;
            for k in (0..len).rev() {
                g = actor.rewards[k] as f64 + gamma * g;
                targets[k] = g as f32;
            }
        }
        for ((obs, pi), &v) in actor
            .obs
            .chunks_exact(o)
            .zip(actor.policy.chunks_exact(a))
            .zip(&targets)
        {
            self.replay.push(obs, pi, v);
        }
        let ret: f64 = actor.rewards.iter().map(|&r| r as f64).sum();
        let n = len.max(1) as f64;
        EpisodeRecord {
            episode: actor.episode_id,
            actor: t,
            wall_s: elapsed,
            env_steps: self.env_steps,
            ret,
            raw_return: actor.raw_return,
            length: len,
            mean_entropy: actor.entropy / n,
            value_loss: f64::NAN,
            policy_loss: f64::NAN,
            simulations: actor.simulations,
            mean_n_adt: actor.n_adt / n,
            mean_root_variance: actor.variance / n,
            mean_baseline: actor.baseline / n,
            time: TimeSplit::default(),
        }
    }

    /// The run's time split at `elapsed` seconds (all sessions).
    fn time_split(&self, elapsed: f64) -> TimeSplit {
        TimeSplit {
            search_s: self.search_s,
            train_s: self.train_s,
            other_s: (elapsed - self.search_s - self.train_s).max(0.0),
        }
    }

    /// Appends `rec` to `episodes.csv` with the time split since the previous row.
    fn record_episode(&mut self, rec: &mut EpisodeRecord, elapsed: f64) -> Result<()> {
        let now = self.time_split(elapsed);
        rec.time = now.minus(&self.recorded);
        self.recorded = now;
        self.episodes += 1;
        self.returns.push(rec.ret);
        self.wall_points.push((rec.wall_s, rec.ret));
        self.episodes_csv.row(&rec.fields())
    }

    /// One epoch over the replay memory in minibatches (2-14, Adam); `None` if it holds less than a
    /// minibatch. A non-finite loss stops the run with an error naming the episode.
    fn train_epoch(&mut self, after_episode: u64) -> Result<Option<Loss>> {
        let m = self.cfg.net.batch_size;
        if self.replay.len() < m {
            return Ok(None);
        }
        let order = self.replay.shuffled(self.cfg.seed, self.epochs);
        self.epochs += 1;
        let (mut obs, mut pi, mut v) = (vec![], vec![], vec![]);
        let (mut sum_v, mut sum_p, mut batches) = (0.0f64, 0.0f64, 0usize);
        if let Some(fused) = &mut self.fused {
            fused.pull(&self.net)?;
        }
        for (k, idx) in order.chunks(m).enumerate() {
            self.replay.gather(idx, &mut obs, &mut pi, &mut v);
            let parts = match &mut self.fused {
                Some(fused) => fused.step(&mut self.adam, &obs, &pi, &v),
                None => self.net.loss(&obs, &pi, &v).and_then(|(loss, parts)| {
                    let parts = parts.check_finite()?;
                    self.adam.step(&self.net, &loss).map(|()| parts)
                }),
            }
            .map_err(|e| match e {
                Error::NonFinite(what) => Error::NonFinite(format!(
                    "{what} in the epoch after episode {after_episode}, minibatch {k}; the records and the last good checkpoint are in {}: lower net.lr or check the rewards",
                    self.run_dir.display()
                )),
                other => other,
            })?;
            sum_v += parts.value as f64;
            sum_p += parts.policy as f64;
            batches += 1;
        }
        if let Some(fused) = &self.fused {
            fused.push(&self.net)?;
        }
        Ok(Some(Loss {
            value: (sum_v / batches as f64) as f32,
            policy: (sum_p / batches as f64) as f32,
        }))
    }

    /// Writes `checkpoint.safetensors` (weights, Adam moments, replay) and `checkpoint.json`, and with
    /// `snapshot` a copy of the weights under `weights/` named by episode (for the value maps).
    fn checkpoint(&mut self, elapsed: f64, snapshot: bool) -> Result<()> {
        self.decisions.flush()?;
        let mut map: HashMap<String, Tensor> = self.adam.state()?;
        for (name, var) in crate::eval::mlp::PARAM_NAMES.iter().zip(self.net.vars()) {
            map.insert(name.to_string(), var.as_tensor().clone());
        }
        let (obs, pol, val, head, pushed) = self.replay.parts();
        let dev = Device::Cpu;
        if !val.is_empty() {
            map.insert(
                "replay.obs".into(),
                Tensor::from_slice(obs, obs.len(), &dev)?,
            );
            map.insert(
                "replay.policy".into(),
                Tensor::from_slice(pol, pol.len(), &dev)?,
            );
            map.insert(
                "replay.value".into(),
                Tensor::from_slice(val, val.len(), &dev)?,
            );
        }
        let tmp = self.run_dir.join("checkpoint.safetensors.tmp");
        candle_core::safetensors::save(&map, &tmp)?;
        std::fs::rename(&tmp, self.run_dir.join("checkpoint.safetensors"))
            .map_err(|e| Error::io("saving the checkpoint", e))?;
        let ck = Checkpoint {
            episodes: self.episodes,
            next_episode_id: self.next_episode_id,
            env_steps: self.env_steps,
            simulations: self.simulations,
            elapsed_s: elapsed,
            epochs: self.epochs,
            decision_lines: self.decisions.lines,
            replay_head: head,
            replay_pushed: pushed,
            stats: self.searcher.stats().trees.clone(),
            returns: self.returns.clone(),
            search_s: self.search_s,
            train_s: self.train_s,
            recorded: self.recorded,
        };
        let json = serde_json::to_string(&ck).map_err(|e| Error::config(e.to_string()))?;
        report::write_atomic(&self.run_dir.join("checkpoint.json"), json.as_bytes())?;
        if snapshot {
            let dir = self.run_dir.join("weights");
            report::create_dir(&dir)?;
            self.net
                .save(&dir.join(format!("episode-{:06}.safetensors", self.episodes)))?;
        }
        Ok(())
    }

    /// `returns.png` / `.svg`: return of every episode against wall time, with a 20-episode mean.
    fn plot_returns(&self) -> Result<()> {
        let raw = self.wall_points.clone();
        let mut smooth = vec![];
        for i in 0..raw.len() {
            let lo = i.saturating_sub(19);
            let m = raw[lo..=i].iter().map(|p| p.1).sum::<f64>() / (i + 1 - lo) as f64;
            smooth.push((raw[i].0, m));
        }
        let chart = plot::Chart {
            title: format!(
                "{}: return per episode ({}, {})",
                self.cfg.env,
                self.cfg.preset,
                describe_sims(&self.cfg)
            ),
            x_label: "wall-clock time (s)".into(),
            y_label: "episode return".into(),
            series: vec![
                plot::Series {
                    name: "episode".into(),
                    points: raw,
                    band: vec![],
                },
                plot::Series {
                    name: "mean of last 20".into(),
                    points: smooth,
                    band: vec![],
                },
            ],
        };
        plot::line_chart(&chart, &self.run_dir.join("returns"))?;
        Ok(())
    }
}

/// Plays `episodes` episodes with the trained network of `run_dir` (search + network, no training,
/// c at the end of its schedule) and returns their returns.
pub fn evaluate(run_dir: &Path, episodes: usize, seed: u64) -> Result<Vec<f64>> {
    let cfg = TrainConfig::read_run(run_dir)?;
    if episodes == 0 {
        return Err(Error::config("--episodes must be at least 1"));
    }
    crate::init_threads(cfg.threads);
    let env = make_env(&cfg)?;
    let net = make_net(&cfg, env.as_ref())?;
    net.load(&run_dir.join("weights.safetensors"))?;
    let mut search = cfg.search.clone();
    search.c = crate::search::CSchedule::constant(cfg.search.c.c_min);
    search.root_noise = None;
    let keys: Vec<u64> = (0..episodes as u64)
        .map(|k| rng::mix64(seed ^ (k + 1)))
        .collect();
    let mut planner = Planner::with_keys(env.clone(), Box::new(net), search, keys, cfg.threads)?;
    // Carry the trained normalizer over, so Q is scaled as it was at the end of training.
    if let Ok(ck) = std::fs::read_to_string(run_dir.join("checkpoint.json"))
        && let Ok(ck) = serde_json::from_str::<Checkpoint>(&ck)
        && let Some(st) = ck.stats.first()
    {
        for dst in planner.stats_mut().trees.iter_mut() {
            *dst = TreeStat {
                key: dst.key,
                ..*st
            };
        }
    }
    let s = env.state_size();
    let mut roots = vec![0.0f32; episodes * s];
    for k in 0..episodes {
        env.reset(
            rng::mix64(seed ^ 0xe5a1 ^ k as u64),
            &mut roots[k * s..(k + 1) * s],
        )?;
    }
    planner.set_roots(&roots)?;
    let mut returns = vec![0.0f64; episodes];
    let mut done = vec![false; episodes];
    for _ in 0..env.episode_limit() {
        planner.search()?;
        let actions = planner.results().action.clone();
        let tr = planner.advance(&actions)?;
        for k in 0..episodes {
            if !done[k] {
                returns[k] += tr.rewards[k] as f64;
                done[k] = tr.terminated[k];
            }
        }
        if done.iter().all(|&d| d) {
            break;
        }
    }
    Ok(returns)
}

fn with_context(e: Error, episode: u64, step: usize) -> Error {
    match e {
        Error::NonFinite(m) => Error::NonFinite(format!("{m} (episode {episode}, step {step})")),
        other => other,
    }
}

fn argmax(x: &[f32]) -> u32 {
    let mut best = 0;
    for (i, &v) in x.iter().enumerate() {
        if v > x[best] {
            best = i;
        }
    }
    best as u32
}

/// The mean of the last `k` values (all of them if fewer; NaN for none).
pub fn mean_last(x: &[f64], k: usize) -> f64 {
    if x.is_empty() {
        return f64::NAN;
    }
    let tail = &x[x.len().saturating_sub(k)..];
    tail.iter().sum::<f64>() / tail.len() as f64
}

/// `n32` or `adaptive`.
pub fn describe_sims(cfg: &TrainConfig) -> String {
    match cfg.search.simulations {
        crate::search::Simulations::Fixed { n } => format!("n_MCTS = {n}"),
        crate::search::Simulations::Adaptive {
            n_base,
            n_min,
            n_max,
            ..
        } => format!("adaptive {n_base}/{n_min}/{n_max}"),
    }
}

fn run_name(cfg: &TrainConfig) -> String {
    let sims = match cfg.search.simulations {
        crate::search::Simulations::Fixed { n } => format!("n{n}"),
        crate::search::Simulations::Adaptive { .. } => "adaptive".into(),
    };
    format!(
        "{}-{}-{}-s{}-{}",
        cfg.env,
        cfg.preset,
        sims,
        cfg.seed,
        timestamp()
    )
}

/// `YYYYmmdd-HHMMSS` in UTC.
fn timestamp() -> String {
    let secs = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.as_secs()) as i64;
    let (days, rem) = (secs.div_euclid(86_400), secs.rem_euclid(86_400));
    // Civil date from days since 1970-01-01 (H. Hinnant's algorithm).
    let z = days + 719_468;
    let era = z.div_euclid(146_097);
    let doe = z - era * 146_097;
    let yoe = (doe - doe / 1460 + doe / 36_524 - doe / 146_096) / 365;
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    let mp = (5 * doy + 2) / 153;
    let d = doy - (153 * mp + 2) / 5 + 1;
    let m = if mp < 10 { mp + 3 } else { mp - 9 };
    let y = yoe + era * 400 + (m <= 2) as i64;
    format!(
        "{y:04}{m:02}{d:02}-{:02}{:02}{:02}",
        rem / 3600,
        rem % 3600 / 60,
        rem % 60
    )
}

/// `out/name`, or `out/name-2`, ... if taken; created.
fn unique_dir(out: &Path, name: &str) -> Result<PathBuf> {
    report::create_dir(out)?;
    let mut dir = out.join(name);
    let mut k = 2;
    while dir.exists() {
        dir = out.join(format!("{name}-{k}"));
        k += 1;
    }
    report::create_dir(&dir)?;
    Ok(dir)
}

/// Keeps the first `lines` lines of a text file.
fn truncate_lines(path: &Path, lines: u64) -> Result<()> {
    if !path.exists() {
        return Ok(());
    }
    let text = std::fs::read_to_string(path)
        .map_err(|e| Error::io(format!("reading {}", path.display()), e))?;
    let kept: String = text
        .lines()
        .take(lines as usize)
        .flat_map(|l| [l, "\n"])
        .collect();
    report::write_atomic(path, kept.as_bytes())
}
