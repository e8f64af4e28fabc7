//! A run's records: the rows of `episodes.csv` and `decisions.jsonl`, the progress the callback
//! sees, `summary.json` and `returns.png`; their types, how they are written, and how a resumed
//! run cuts them back to its checkpoint.

use super::config::{TrainConfig, TrainerKind};
use super::names::describe_sims;
use crate::error::{Error, Result};
use crate::report::{self, plot};
use crate::search::TreeResult;
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

/// The file names of the records in a run folder.
pub(super) const EPISODES_CSV: &str = "episodes.csv";
pub(super) const DECISIONS_JSONL: &str = "decisions.jsonl";
pub(super) const SUMMARY_JSON: &str = "summary.json";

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
    "overflow",
    "trimmed",
    "train_steps",
    "last_decision_sims",
    "cost",
];

/// One finished episode (a row of `episodes.csv`).
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct EpisodeRecord {
    /// The episode's id: episodes are numbered from 0 in the order they start.
    pub episode: u64,
    /// The actor (tree) that played it.
    pub actor: usize,
    /// Seconds since the run began (resumed runs continue the count).
    pub wall_s: f64,
    /// Real environment steps of the run so far, this episode included.
    pub env_steps: u64,
    /// The return in the rewards the agent trains on (for `-norm` environments, the normalized
    /// ones); for a two-player game ([`crate::BatchEnv::zero_sum`]), the game's outcome from the
    /// first player's view, `sum_t (-1)^t r_t` (tic-tac-toe: +1 the first player won, -1 the
    /// second, 0 a draw).
    pub ret: f64,
    /// Decisions (environment steps) in the episode.
    pub length: usize,
    /// Mean H(pi_hat) over the episode's decisions (nats).
    pub mean_entropy: f64,
    /// The value part of loss (2-14) in the training epoch that followed the episode (NaN if none
    /// ran).
    pub value_loss: f64,
    /// The policy part of loss (2-14) in the same epoch (NaN if none ran).
    pub policy_loss: f64,
    /// Simulations searched during the episode.
    pub simulations: u64,
    /// Mean over the episode's decisions of n_adt, the additional simulations of (4-1).
    pub mean_n_adt: f64,
    /// Mean over the episode's decisions of the variance of the root returns R_i of each search.
    pub mean_root_variance: f64,
    /// Mean over the episode's decisions of the variance baseline R~_roll (4-1).
    pub mean_baseline: f64,
    /// The return in the environment's own rewards (Gymnasium's, or the racecar's distance): equal
    /// to `ret` except for `-norm` environments, so variants with other rewards compare on one scale
    /// (a game's outcome, as `ret`).
    pub raw_return: f64,
    /// Where the run's wall-clock went since the previous row (see [`TimeSplit`]).
    pub time: TimeSplit,
    /// Simulations of the episode that found their tree full and stored no node (0 unless a
    /// user-set `capacity` is below what a tree holds, see `SearchConfig::resolved_capacity`).
    pub overflow: u64,
    /// Nodes of kept subtrees that tree reuse dropped in the episode because they did not fit
    /// beside the next search's (`SearchConfig::kept_max`).
    pub trimmed: u64,
    /// Training steps (minibatches) of the run so far, the epoch after this episode included.
    pub train_steps: u64,
    /// Simulations of the run's last decision before this row (summed over the actors): with the
    /// counters above they give the charge at the start of that decision, where a cost budget's
    /// stop is checked.
    pub last_decision_sims: u64,
    /// The charge of the run so far under its cost budget, in the budget's unit (NaN, written
    /// empty, under other budgets).
    pub cost: f64,
}

/// Where wall-clock seconds went: in [`Planner::search`](crate::planner::Planner::search) (the
/// simulations, the root evaluation included), in training (the epochs and handing the new weights
/// to the search), and the rest (the real environment step, tree reuse, records, checkpoints). In
/// `episodes.csv` each row holds the seconds since the previous row, so the columns sum to the
/// run's time; `summary.json` holds the totals.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct TimeSplit {
    /// Seconds in searches.
    pub search_s: f64,
    /// Seconds in training.
    pub train_s: f64,
    /// Seconds in everything else.
    pub other_s: f64,
}

impl TimeSplit {
    /// The fraction of the time spent searching (NaN for none at all).
    pub fn search_share(&self) -> f64 {
        self.search_s / (self.search_s + self.train_s + self.other_s)
    }

    /// The seconds between `earlier` and `self`, part by part.
    pub(super) fn minus(&self, earlier: &TimeSplit) -> TimeSplit {
        TimeSplit {
            search_s: self.search_s - earlier.search_s,
            train_s: self.train_s - earlier.train_s,
            other_s: self.other_s - earlier.other_s,
        }
    }
}

impl EpisodeRecord {
    /// The row's fields in [`EPISODE_COLUMNS`] order, formatted as `episodes.csv` holds them.
    pub(super) fn fields(&self) -> Vec<String> {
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
            self.overflow.to_string(),
            self.trimmed.to_string(),
            self.train_steps.to_string(),
            self.last_decision_sims.to_string(),
            if self.cost.is_finite() {
                format!("{}", self.cost)
            } else {
                String::new()
            },
        ]
    }
}

/// One decision, as logged to `decisions.jsonl` (the diagnostics of Figs. 3-8, 4-9, 4-10, 4-13).
#[derive(Clone, Debug, Serialize)]
pub struct DecisionRecord<'a> {
    /// The episode's id.
    pub episode: u64,
    /// The decision's index in the episode (0 first).
    pub step: usize,
    /// The actor (tree) that made it.
    pub actor: usize,
    /// `[O]` the observation at the root.
    pub obs: &'a [f32],
    /// The action taken.
    pub action: u32,
    /// `[A]` the policy target pi_hat (2-13).
    pub pi_hat: &'a [f32],
    /// `[A]` root Q, raw.
    pub q: &'a [f32],
    /// `[A]` root Q, normalized as the tree policy saw it.
    pub q_norm: &'a [f32],
    /// `[A]` the exploration term per root action at the end of the search.
    pub explore: &'a [f32],
    /// The root's mean value estimate V_hat.
    pub root_value: f32,
    /// The variance of the search's root returns R_i.
    pub root_variance: f32,
    /// The variance baseline R~_roll (4-1).
    pub baseline: f32,
    /// Additional simulations of (4-1) (0 when none).
    pub n_adt: u32,
    /// Simulations the search ran.
    pub simulations: u32,
    /// argmax of the network's prior at the root: where it differs from `action`, search and
    /// network disagree (Fig. 4-13).
    pub net_argmax: u32,
}

impl<'a> DecisionRecord<'a> {
    /// The decision at `step` of `episode` on actor `actor`: the observation `obs` `[O]` and the
    /// search's result `r` for that actor's tree (its arrays `[A]`).
    pub(super) fn new(
        episode: u64,
        step: usize,
        actor: usize,
        obs: &'a [f32],
        r: &'a TreeResult,
    ) -> Self {
        DecisionRecord {
            episode,
            step,
            actor,
            obs,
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
            net_argmax: argmax(&r.prior),
        }
    }
}

/// The first index of the largest value.
fn argmax(x: &[f32]) -> u32 {
    let mut best = 0;
    for (i, &v) in x.iter().enumerate() {
        if v > x[best] {
            best = i;
        }
    }
    best as u32
}

/// What the progress callback sees after every finished episode.
#[derive(Clone, Debug)]
pub struct Progress {
    /// Episodes finished so far.
    pub episodes: u64,
    /// The return of the episode just finished.
    pub last_return: f64,
    /// Mean return of the last 20 episodes.
    pub mean20: f64,
    /// Simulations searched so far, over all trees.
    pub simulations: u64,
    /// Seconds since the run began (resumed runs continue the count).
    pub elapsed_s: f64,
    /// Simulations per second since the run (or resume) began.
    pub sims_per_s: f64,
    /// Fraction of the budget spent, in [0, 1].
    pub spent: f64,
}

/// The end of a run.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct Summary {
    /// The run folder.
    pub run_dir: PathBuf,
    /// Episodes finished.
    pub episodes: u64,
    /// Real environment steps taken.
    pub env_steps: u64,
    /// Simulations searched, over all trees.
    pub simulations: u64,
    /// Seconds the run took (resumed runs: all sessions together).
    pub elapsed_s: f64,
    /// Mean return of the last 20 episodes (or of all, if fewer; NaN, written `null`, for none).
    #[serde(deserialize_with = "f64_or_nan")]
    pub mean_last20: f64,
    /// The highest mean of 20 consecutive returns seen after an episode of this session
    /// (`mean_last20` when fewer than 20 episodes had finished).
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

impl Summary {
    /// Writes `summary.json` into the run folder (atomically).
    pub(super) fn write(&self) -> Result<()> {
        let json = serde_json::to_string_pretty(self).map_err(|e| Error::config(e.to_string()))?;
        report::write_atomic(&self.run_dir.join(SUMMARY_JSON), json.as_bytes())
    }
}

fn candle_trainer() -> TrainerKind {
    TrainerKind::Candle
}

/// An f64 that JSON wrote as `null` (serde_json writes NaN so) reads back as NaN.
fn f64_or_nan<'de, D: serde::Deserializer<'de>>(d: D) -> std::result::Result<f64, D::Error> {
    Ok(Option::<f64>::deserialize(d)?.unwrap_or(f64::NAN))
}

/// The mean of the last `k` values (all of them if fewer; NaN for none).
pub fn mean_last(x: &[f64], k: usize) -> f64 {
    if x.is_empty() {
        return f64::NAN;
    }
    let tail = &x[x.len().saturating_sub(k)..];
    tail.iter().sum::<f64>() / tail.len() as f64
}

/// `returns.png` / `.svg` in `run_dir`: the return of every episode against wall time
/// (`points`: (seconds since the run began, return)), with a 20-episode mean.
pub(super) fn plot_returns(cfg: &TrainConfig, run_dir: &Path, points: &[(f64, f64)]) -> Result<()> {
    let raw = points.to_vec();
    let mut smooth = vec![];
    for i in 0..raw.len() {
        let lo = i.saturating_sub(19);
        let m = raw[lo..=i].iter().map(|p| p.1).sum::<f64>() / (i + 1 - lo) as f64;
        smooth.push((raw[i].0, m));
    }
    let chart = plot::Chart {
        title: format!(
            "{}: return per episode ({}, {})",
            cfg.env,
            cfg.preset,
            describe_sims(cfg)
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
    plot::line_chart(&chart, &run_dir.join("returns"))?;
    Ok(())
}

/// The (wall_s, return) points of every row of a run's `episodes.csv`, for the returns plot of a
/// resumed run. A field that is missing or not a number is an error naming the line.
pub(super) fn read_wall_points(run_dir: &Path) -> Result<Vec<(f64, f64)>> {
    let path = run_dir.join(EPISODES_CSV);
    let (header, rows) = report::read_csv(&path)?;
    let column = |name: &str| {
        header.iter().position(|h| h == name).ok_or_else(|| {
            Error::config(format!(
                "{} has no column `{name}`: it was written by another version of grove",
                path.display()
            ))
        })
    };
    let (wall, ret) = (column("wall_s")?, column("return")?);
    let number = |row: usize, fields: &[String], col: usize| -> Result<f64> {
        let field = fields.get(col).map_or("", String::as_str);
        field.parse().map_err(|_| {
            Error::config(format!(
                "{} line {}: {} = `{field}` is not a number: the file was edited or damaged; \
                 restore it from a copy or start a new run",
                path.display(),
                row + 2,
                header[col]
            ))
        })
    };
    rows.iter()
        .enumerate()
        .map(|(k, fields)| Ok((number(k, fields, wall)?, number(k, fields, ret)?)))
        .collect()
}

/// Cuts `episodes.csv` back to its header and first `episodes` rows, and `decisions.jsonl` to its
/// first `decision_lines` lines: what a checkpoint counted (a resumed run plays the rest again).
pub(super) fn cut_to_checkpoint(run_dir: &Path, episodes: u64, decision_lines: u64) -> Result<()> {
    report::truncate_csv(&run_dir.join(EPISODES_CSV), episodes as usize)?;
    truncate_lines(&run_dir.join(DECISIONS_JSONL), decision_lines)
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
