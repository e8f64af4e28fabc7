//! The AlphaZero loop of the thesis under a budget (chapter 4, Fig. 4-1): search every decision
//! from the (reused) tree, take the most visited action, store (observation, pi_hat, V_hat), and
//! after every finished episode train one epoch over the replay memory in minibatches (loss 2-14).
//!
//! B actors play B environments at once, one tree each, their leaves evaluated in one batch;
//! B = 1 is the thesis's setting.
//!
//! This module is the loop itself ([`Trainer`]: starting, resuming, the steps of [`Trainer::run`],
//! the training epoch); the actors' episodes are in `actor`, the records in `records`, the
//! checkpoint and weights files in `checkpoint`, run folder names in `names` and playing a trained
//! agent in `evaluate`.

mod actor;
mod checkpoint;
pub mod config;
mod evaluate;
mod names;
mod overrides;
mod records;
pub mod replay;

pub use config::{Budget, CostBudget, Counts, NetConfig, TrainConfig, TrainerKind, ValueTarget};
pub use evaluate::evaluate;
pub use names::describe_sims;
pub use overrides::{ConfigDoc, Overrides};
pub use records::{
    DecisionRecord, EPISODE_COLUMNS, EpisodeRecord, Progress, Summary, TimeSplit, mean_last,
};
pub use replay::Replay;

use crate::backend::gpu::AdapterChoice;
use crate::env::{self, BatchEnv, EnvOptions};
use crate::error::{Error, Result};
use crate::eval::FusedTrainer;
use crate::eval::mlp::{Adam, Loss, Mlp, MlpShape};
use crate::planner::{Backend, Planner};
use crate::report::{self, CsvWriter, JsonlWriter};
use crate::rng;
use crate::search::Results;
use actor::Actor;
use checkpoint::{Checkpoint, InProgress, InProgressRef};
use records::{DECISIONS_JSONL, EPISODES_CSV, SUMMARY_JSON};
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::Instant;

/// A training run: its config, network, optimizer, replay, planner and records.
pub struct Trainer {
    cfg: TrainConfig,
    env: Arc<dyn BatchEnv>,
    net: Mlp,
    adam: Adam,
    /// The fused training step (`net.trainer = fused`), holding its own copy of the parameters
    /// during an epoch; `None` trains with candle.
    fused: Option<FusedTrainer>,
    searcher: Planner,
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
    /// Episode ids the actors start with when the run resumes from a checkpoint that has only
    /// those of its in-progress episodes (older checkpoints); empty otherwise.
    restart_ids: Vec<u64>,
    /// The actors' episodes, states and trees at the checkpoint a resumed run continues from.
    in_progress: Option<InProgress>,
    /// The actors have started their episodes (a checkpoint then saves them).
    actors_started: bool,
    env_steps: u64,
    simulations: u64,
    epochs: u64,
    /// Training steps (minibatches) of all epochs so far.
    train_steps: u64,
    /// Simulations of the last decision (summed over the actors), recorded with each episode so
    /// that a cost budget's stop can be found again in the records (`sweep::load::truncate`).
    last_decision_sims: u64,
    /// Seconds of the run's earlier sessions (0 for a new run).
    elapsed_before: f64,
    returns: Vec<f64>,
    /// (seconds since the run began, return) of every recorded episode, for `returns.png`.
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

/// The search over the actors' B trees (tree t keyed by [`actor::tree_key`]) that evaluates its
/// leaves with `net`, and which backend runs it, in words.
fn make_searcher(
    cfg: &TrainConfig,
    env: &Arc<dyn BatchEnv>,
    net: &Mlp,
) -> Result<(Planner, String)> {
    let b = cfg.actors;
    let keys: Vec<u64> = (0..b as u64)
        .map(|t| actor::tree_key(cfg.seed, t))
        .collect();
    let mut search = cfg.search.clone();
    search.seed = cfg.seed;
    let adapter = AdapterChoice::parse(&cfg.adapter)?;
    // The planner's evaluator is a clone of `net`: it sees every training step (the GPU executor
    // uploads the weights when their generation changes).
    let planner = Planner::on(
        Backend::from_choice(cfg.backend, adapter),
        env.clone(),
        Box::new(net.clone()),
        search,
        keys,
        cfg.threads,
    )?;
    let note = planner.backend_note().to_string();
    Ok((planner, note))
}

/// Seconds since `t0`.
fn secs_since(t0: Instant) -> f64 {
    t0.elapsed().as_secs_f64()
}

/// The clock of one session of a run (one call of [`Trainer::run`]).
struct Clock {
    start: Instant,
    /// Seconds of the run's earlier sessions.
    before_s: f64,
}

impl Clock {
    fn start(before_s: f64) -> Self {
        Clock {
            start: Instant::now(),
            before_s,
        }
    }

    /// Seconds since the run began (all sessions).
    fn elapsed_s(&self) -> f64 {
        self.before_s + secs_since(self.start)
    }

    /// Seconds since this session began.
    fn session_s(&self) -> f64 {
        secs_since(self.start)
    }
}

/// What one call of [`Trainer::run`] carries from step to step.
struct Session {
    clock: Clock,
    /// The run's simulations when the session began (for the rate in [`Progress`]).
    sims_at_start: u64,
    /// Episodes finished since the last training epoch, whose losses it fills in.
    finished: Vec<EpisodeRecord>,
    /// Episodes finished since the last training epoch.
    since_train: usize,
    /// Episodes recorded since the last checkpoint.
    since_checkpoint: usize,
    /// When the last checkpoint was written (run seconds, `Clock::elapsed_s`).
    checkpointed_at: f64,
    /// The best 20-episode mean return once there are 20 episodes (-inf before).
    best_mean20: f64,
    /// `[O]` one actor's observation.
    obs: Vec<f32>,
}

impl Trainer {
    /// A new run in a fresh folder under `out` named after the config and the time; returns it
    /// ready to [`Trainer::run`].
    pub fn new(cfg: TrainConfig, out: &Path) -> Result<Self> {
        cfg.validate()?;
        let run_dir = names::unique_dir(out, &names::run_name(&cfg))?;
        Self::new_in(cfg, &run_dir)
    }

    /// A new run in exactly `run_dir` (created if needed; files of an earlier run there are
    /// replaced), e.g. one cell of a sweep.
    pub fn new_in(cfg: TrainConfig, run_dir: &Path) -> Result<Self> {
        cfg.validate()?;
        report::create_dir(run_dir)?;
        for stale in [
            SUMMARY_JSON,
            checkpoint::CHECKPOINT_JSON,
            checkpoint::CHECKPOINT_TENSORS,
        ] {
            let path = run_dir.join(stale);
            match std::fs::remove_file(&path) {
                Err(e) if e.kind() != std::io::ErrorKind::NotFound => {
                    return Err(Error::io(
                        format!(
                            "removing {} of an earlier run: remove it by hand or pick another folder",
                            path.display()
                        ),
                        e,
                    ));
                }
                _ => {}
            }
        }
        report::write_atomic(&run_dir.join("config.toml"), cfg.to_toml()?.as_bytes())?;
        let mut t = Self::open(cfg, run_dir.to_path_buf(), None)?;
        // A checkpoint of the start, so a run killed before its first regular one resumes too.
        t.checkpoint(0.0, false)?;
        Ok(t)
    }

    /// Continues the run in `run_dir` from its last checkpoint (config from its `config.toml`).
    pub fn resume(run_dir: &Path) -> Result<Self> {
        let cfg = TrainConfig::read_run(run_dir)?;
        cfg.validate()?;
        let ck = Checkpoint::read(run_dir)?;
        Self::open(cfg, run_dir.to_path_buf(), Some(ck))
    }

    /// Builds the run in `run_dir`: fresh, or with `ck` restored from the folder's checkpoint (its
    /// records cut back to what the checkpoint counted).
    fn open(cfg: TrainConfig, run_dir: PathBuf, ck: Option<Checkpoint>) -> Result<Self> {
        crate::init_threads(cfg.threads);
        let env = make_env(&cfg)?;
        let net = make_net(&cfg, env.as_ref())?;
        let mut adam = Adam::new(net.vars(), cfg.net.lr, cfg.net.eps)?;
        let (b, s_size) = (cfg.actors, env.state_size());
        let (searcher, backend_note) = make_searcher(&cfg, &env, &net)?;
        let mut replay = Replay::new(cfg.replay_size, env.obs_size(), env.num_actions());
        let fused = if cfg.net.trainer == TrainerKind::Fused {
            Some(FusedTrainer::new(&net, cfg.net.train_threads)?)
        } else {
            None
        };
        let raw_env = match env::lookup(&cfg.env)? {
            (spec, env::RewardVariant::Norm) => Some(make_env_named(spec.name, &cfg)?),
            _ => None,
        };
        let mut in_progress = None;
        if let Some(ck) = &ck {
            in_progress = ck.restore(&run_dir, &net, &mut adam, &mut replay, searcher.shape())?;
            records::cut_to_checkpoint(&run_dir, ck.episodes, ck.decision_lines)?;
        }
        let resumed = ck.is_some();
        let mut t = Trainer {
            episodes_csv: CsvWriter::open(&run_dir.join(EPISODES_CSV), EPISODE_COLUMNS, resumed)?,
            decisions: JsonlWriter::open(&run_dir.join(DECISIONS_JSONL), resumed)?,
            cfg,
            env,
            net,
            adam,
            fused,
            searcher,
            roots: vec![0.0; b * s_size],
            backend_note,
            replay,
            run_dir,
            actors: vec![Actor::default(); b],
            episodes: 0,
            next_episode_id: 0,
            restart_ids: Vec::new(),
            in_progress,
            actors_started: false,
            env_steps: 0,
            simulations: 0,
            epochs: 0,
            train_steps: 0,
            last_decision_sims: 0,
            elapsed_before: 0.0,
            returns: vec![],
            wall_points: vec![],
            raw_env,
            search_s: 0.0,
            train_s: 0.0,
            recorded: TimeSplit::default(),
        };
        if let Some(ck) = ck {
            t.continue_from(ck)?;
        }
        Ok(t)
    }

    /// Takes over a checkpoint's counters and tree statistics (its tensors are restored already),
    /// and the returns plot's points from the cut `episodes.csv`.
    fn continue_from(&mut self, ck: Checkpoint) -> Result<()> {
        self.episodes = ck.episodes;
        self.next_episode_id = ck.next_episode_id;
        if ck.actor_episodes.len() == self.cfg.actors && self.in_progress.is_none() {
            self.restart_ids = ck.actor_episodes.clone();
        }
        self.env_steps = ck.env_steps;
        self.simulations = ck.simulations;
        self.epochs = ck.epochs;
        self.train_steps = ck.train_steps;
        self.elapsed_before = ck.elapsed_s;
        self.returns = ck.returns;
        self.search_s = ck.search_s;
        self.train_s = ck.train_s;
        self.recorded = ck.recorded;
        self.decisions.lines = ck.decision_lines;
        let stats = self.searcher.stats_mut();
        for (dst, src) in stats.trees.iter_mut().zip(ck.stats) {
            *dst = src;
        }
        if ck.window.len() == stats.window.len() {
            stats.window.copy_from_slice(&ck.window);
        } else if !ck.window.is_empty() {
            return Err(Error::config(format!(
                "{}: the checkpoint's window baseline holds {} variances, this config's {}: resume with the run's own config.toml",
                self.run_dir.display(),
                ck.window.len(),
                stats.window.len()
            )));
        }
        self.wall_points = records::read_wall_points(&self.run_dir)?;
        Ok(())
    }

    /// The run folder (`config.toml`, `episodes.csv`, weights and checkpoints).
    pub fn run_dir(&self) -> &Path {
        &self.run_dir
    }

    /// The resolved configuration of this run.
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
        let mut s = Session {
            clock: Clock::start(self.elapsed_before),
            sims_at_start: self.simulations,
            finished: vec![],
            since_train: 0,
            since_checkpoint: 0,
            checkpointed_at: 0.0,
            best_mean20: f64::NEG_INFINITY,
            obs: vec![0.0f32; self.env.obs_size()],
        };
        self.start_actors()?;
        loop {
            if self.spent(s.clock.elapsed_s()) >= 1.0 {
                break;
            }
            crate::interrupt::check(|| {
                format!(
                    "training stopped before its budget was spent; the records and the last checkpoint are in {0}: `grove train --resume {0}` continues",
                    self.run_dir.display()
                )
            })?;
            let res = self.search()?;
            self.take_decisions(&res, &mut s.obs)?;
            self.step_envs(&res, &mut s)?;
            if s.since_train >= self.cfg.train_every && !s.finished.is_empty() {
                s.since_train = 0;
                let loss = self.train_step(&s)?;
                self.record_trained(&mut s, loss, &mut on_episode)?;
                let now = s.clock.elapsed_s();
                let by_episodes = self.cfg.checkpoint_every > 0
                    && s.since_checkpoint >= self.cfg.checkpoint_every;
                let by_time = self.cfg.checkpoint_every_s > 0.0
                    && now - s.checkpointed_at >= self.cfg.checkpoint_every_s;
                if by_episodes || by_time {
                    s.since_checkpoint = 0;
                    s.checkpointed_at = now;
                    // Weight snapshots (for the value maps) stay on the episode schedule.
                    self.checkpoint(now, by_episodes)?;
                }
            }
        }
        self.finish_run(s)
    }

    /// Fresh episodes on every actor, their start states the search's roots; resumed, the
    /// checkpoint's episodes in progress with their states and trees.
    fn start_actors(&mut self) -> Result<()> {
        self.actors_started = true;
        if let Some(p) = self.in_progress.take() {
            self.actors = p.actors;
            self.roots = p.roots;
            return self.searcher.load_forest(&p.forest);
        }
        let (b, s) = (self.cfg.actors, self.env.state_size());
        let mut roots = vec![0.0f32; b * s];
        let restart = std::mem::take(&mut self.restart_ids);
        for t in 0..b {
            let state = &mut roots[t * s..(t + 1) * s];
            match restart.get(t) {
                // Resumed: the episodes in progress at the checkpoint start again.
                Some(&id) => self.start_episode_with(t, id, state)?,
                None => self.start_episode(t, state)?,
            }
        }
        self.searcher.set_roots(&roots)?;
        self.roots = roots;
        Ok(())
    }

    /// One search over every actor's tree (timed as search); its results.
    fn search(&mut self) -> Result<Results> {
        let (episode_ctx, step_ctx) = (self.actors[0].episode_id, self.actors[0].steps());
        let t0 = Instant::now();
        let res = self
            .searcher
            .search()
            .map_err(|e| with_context(e, episode_ctx, step_ctx))?
            .clone();
        self.search_s += secs_since(t0);
        Ok(res)
    }

    /// Every actor takes the search's decision: counted, logged to `decisions.jsonl` (episodes 0 to
    /// 4 and every `log_decisions_every`-th) and added to its episode; `obs` `[O]` is scratch.
    fn take_decisions(&mut self, res: &Results, obs: &mut [f32]) -> Result<()> {
        let s = self.env.state_size();
        self.last_decision_sims = 0;
        for t in 0..self.cfg.actors {
            self.env.observe(&self.roots[t * s..(t + 1) * s], obs)?;
            let r = res.tree(t);
            self.simulations += r.simulations as u64;
            self.last_decision_sims += r.simulations as u64;
            let every = self.cfg.log_decisions_every as u64;
            let id = self.actors[t].episode_id;
            if every > 0 && (id < 5 || id.is_multiple_of(every)) {
                let step = self.actors[t].steps();
                self.decisions
                    .write(&DecisionRecord::new(id, step, t, obs, &r))?;
            }
            self.actors[t].push_decision(obs, &r);
        }
        Ok(())
    }

    /// The real step of every environment with the search's actions; actors whose episode ended
    /// (terminated or at the episode limit) move it to `s.finished` and start the next.
    fn step_envs(&mut self, res: &Results, s: &mut Session) -> Result<()> {
        let b = self.cfg.actors;
        let actions = self.played_actions(res);
        let raw_rewards = self.raw_rewards(&actions)?;
        let step = self.searcher.advance(&actions)?;
        self.roots.copy_from_slice(&step.next_states);
        let (rewards, terminated) = (step.rewards.to_vec(), step.terminated.to_vec());
        let trimmed = step.trimmed.to_vec();
        self.env_steps += b as u64;
        let limit = self.env.episode_limit();
        for t in 0..b {
            let raw = raw_rewards.as_ref().map_or(rewards[t], |r| r[t]);
            self.actors[t].push_reward(rewards[t], raw, trimmed[t]);
            if terminated[t] || self.actors[t].steps() >= limit {
                let rec = self.restart_actor(t, s.clock.elapsed_s())?;
                s.finished.push(rec);
                s.since_train += 1;
            }
        }
        Ok(())
    }

    /// `[B]` the actions the actors play: the search's choices, except in an episode's first
    /// `sampled_moves` decisions, where each actor draws its action from its pi_hat `[A]`
    /// (uniform u from the stream (run seed, episode id), counter = decision; the first action
    /// whose cumulative pi_hat exceeds u).
    fn played_actions<'r>(&self, res: &'r Results) -> std::borrow::Cow<'r, [u32]> {
        if self.cfg.sampled_moves == 0 {
            return std::borrow::Cow::Borrowed(&res.action);
        }
        let a = self.env.num_actions();
        let mut actions = res.action.clone();
        for (t, (actor, played)) in self.actors.iter().zip(actions.iter_mut()).enumerate() {
            let step = actor.steps();
            if step >= self.cfg.sampled_moves {
                continue;
            }
            let pi = &res.policy[t * a..(t + 1) * a];
            let total: f32 = pi.iter().sum();
            let u =
                rng::uniform(self.cfg.seed ^ 0x5341_4d50, actor.episode_id, step as u64) * total;
            // No mass at all (cannot happen at a legal root): keep the search's action.
            if pi.iter().any(|&p| p > 0.0) {
                *played = crate::search::policy::draw_index(pi, u);
            }
        }
        std::borrow::Cow::Owned(actions)
    }

    /// `[B]` the raw rewards of `actions` `[B]` from the current roots, for a `-norm` environment
    /// (its raw twin stepped aside); `None` when the rewards are raw already.
    fn raw_rewards(&self, actions: &[u32]) -> Result<Option<Vec<f32>>> {
        let Some(raw) = &self.raw_env else {
            return Ok(None);
        };
        let b = self.cfg.actors;
        let (mut next, mut r, mut done) = (self.roots.clone(), vec![0.0; b], vec![false; b]);
        raw.step(&self.roots, actions, &mut next, &mut r, &mut done)?;
        Ok(Some(r))
    }

    /// One training epoch after the finished episodes (timed as training; the search sees the
    /// new weights through the network's generation); `None` if the replay holds less than a
    /// minibatch.
    fn train_step(&mut self, s: &Session) -> Result<Option<Loss>> {
        let t0 = Instant::now();
        let loss = self.train_epoch(s.finished.last().map_or(0, |r| r.episode))?;
        self.train_s += secs_since(t0);
        Ok(loss)
    }

    /// Records the finished episodes with the epoch's `loss` and shows each to `on_episode`.
    fn record_trained(
        &mut self,
        s: &mut Session,
        loss: Option<Loss>,
        on_episode: &mut impl FnMut(&Progress),
    ) -> Result<()> {
        let elapsed = s.clock.elapsed_s();
        for mut rec in s.finished.drain(..) {
            if let Some(l) = loss {
                rec.value_loss = l.value as f64;
                rec.policy_loss = l.policy as f64;
            }
            self.record_episode(&mut rec, elapsed)?;
            s.since_checkpoint += 1;
            let mean20 = mean_last(&self.returns, 20);
            if self.returns.len() >= 20 {
                s.best_mean20 = s.best_mean20.max(mean20);
            }
            let run_s = s.clock.session_s().max(1e-9);
            on_episode(&Progress {
                episodes: self.episodes,
                last_return: rec.ret,
                mean20,
                simulations: self.simulations,
                elapsed_s: elapsed,
                sims_per_s: (self.simulations - s.sims_at_start) as f64 / run_s,
                spent: self.spent(elapsed).min(1.0),
            });
        }
        Ok(())
    }

    /// The end of the budget: the episodes that finished but await training are recorded without a
    /// loss, then the last checkpoint, `weights.safetensors`, `returns.png` and `summary.json`.
    fn finish_run(&mut self, mut s: Session) -> Result<Summary> {
        let elapsed = s.clock.elapsed_s();
        for mut rec in std::mem::take(&mut s.finished) {
            self.record_episode(&mut rec, elapsed)?;
        }
        self.decisions.flush()?;
        self.checkpoint(elapsed, false)?;
        checkpoint::save_weights(&self.run_dir, &self.net)?;
        records::plot_returns(&self.cfg, &self.run_dir, &self.wall_points)?;
        let summary = Summary {
            run_dir: self.run_dir.clone(),
            episodes: self.episodes,
            env_steps: self.env_steps,
            simulations: self.simulations,
            elapsed_s: elapsed,
            mean_last20: mean_last(&self.returns, 20),
            best_mean20: if s.best_mean20.is_finite() {
                s.best_mean20
            } else {
                mean_last(&self.returns, 20)
            },
            time: self.time_split(elapsed),
            search_share: self.time_split(elapsed).search_share(),
            trainer: self.cfg.net.trainer,
        };
        summary.write()?;
        Ok(summary)
    }

    /// Fraction of the budget spent at `elapsed` seconds since the run began.
    fn spent(&self, elapsed: f64) -> f64 {
        match self.cfg.budget {
            Budget::Seconds(s) => elapsed / s,
            Budget::Simulations(n) => self.simulations as f64 / n as f64,
            Budget::Cost(c) => self.charged(&c) / c.cost,
        }
    }

    /// The charge of the run so far under cost model `c` (the episodes begun are the ids handed
    /// out: finished episodes and every actor's episode in progress).
    fn charged(&self, c: &CostBudget) -> f64 {
        c.charge(&Counts {
            simulations: self.simulations as f64,
            train_steps: self.train_steps as f64,
            env_steps: self.env_steps as f64,
            episodes: self.next_episode_id as f64,
        })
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
        rec.train_steps = self.train_steps;
        rec.last_decision_sims = self.last_decision_sims;
        rec.cost = match &self.cfg.budget {
            Budget::Cost(c) => self.charged(c),
            _ => f64::NAN,
        };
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
        // Minibatch buffers `[m, O]`, `[m, A]`, `[m]`.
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
            self.train_steps += 1;
        }
        if let Some(fused) = &self.fused {
            fused.push(&self.net)?;
        }
        Ok(Some(Loss {
            value: (sum_v / batches as f64) as f32,
            policy: (sum_p / batches as f64) as f32,
        }))
    }

    /// Writes the checkpoint (see [`Checkpoint::write`]) at `elapsed` seconds since the run began,
    /// and with `snapshot` a copy of the weights under `weights/` named by episode (for the value
    /// maps).
    fn checkpoint(&mut self, elapsed: f64, snapshot: bool) -> Result<()> {
        self.decisions.flush()?;
        let (_, _, _, head, pushed) = self.replay.parts();
        // Before the actors start (the checkpoint at a run's start) nothing is in progress.
        let started: &[Actor] = if self.actors_started {
            &self.actors
        } else {
            &[]
        };
        let ck = Checkpoint {
            episodes: self.episodes,
            next_episode_id: self.next_episode_id,
            actor_episodes: started.iter().map(|a| a.episode_id).collect(),
            actors: started.iter().map(|a| a.totals()).collect(),
            env_steps: self.env_steps,
            simulations: self.simulations,
            elapsed_s: elapsed,
            epochs: self.epochs,
            train_steps: self.train_steps,
            decision_lines: self.decisions.lines,
            replay_head: head,
            replay_pushed: pushed,
            stats: self.searcher.stats().trees.clone(),
            window: self.searcher.stats().window.clone(),
            returns: self.returns.clone(),
            search_s: self.search_s,
            train_s: self.train_s,
            recorded: self.recorded,
        };
        let forest = if self.actors_started {
            Some(self.searcher.forest()?.into_owned())
        } else {
            None
        };
        let progress = forest.as_ref().map(|forest| InProgressRef {
            actors: &self.actors,
            roots: &self.roots,
            forest,
        });
        ck.write(&self.run_dir, &self.net, &self.adam, &self.replay, progress)?;
        if snapshot {
            checkpoint::save_snapshot(&self.run_dir, &self.net, self.episodes)?;
        }
        Ok(())
    }
}

/// Adds the episode and step to a non-finite error of the search.
fn with_context(e: Error, episode: u64, step: usize) -> Error {
    match e {
        Error::NonFinite(m) => Error::NonFinite(format!("{m} (episode {episode}, step {step})")),
        other => other,
    }
}
