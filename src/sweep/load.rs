//! Reading run folders back: `config.toml`, `episodes.csv`, `summary.json` and `decisions.jsonl`
//! into the plain records of [`crate::sweep::figures`].

use crate::error::{Error, Result};
use crate::report::read_csv;
use crate::search::{Simulations, Temperature};
use crate::sweep::Sims;
use crate::sweep::figures::{EpisodePoint, RootQTrace, RunRecords, TimeAxis, Visited};
use crate::train::{Budget, CostBudget, Counts, Summary, TrainConfig};
use serde::Deserialize;
use std::io::BufRead;
use std::path::{Path, PathBuf};

/// The share of the budget at its end over which the final return is averaged (Fig. 4-3).
pub const FINAL_SHARE: f64 = 0.15;

/// A finished run's `summary.json`, if there is one.
pub fn read_summary(dir: &Path) -> Result<Option<Summary>> {
    let path = dir.join("summary.json");
    if !path.is_file() {
        return Ok(None);
    }
    let text = std::fs::read_to_string(&path)
        .map_err(|e| Error::io(format!("reading {}", path.display()), e))?;
    serde_json::from_str(&text)
        .map(Some)
        .map_err(|e| Error::config(format!("{}: {e}", path.display())))
}

/// The environment family, the variant name and the n_MCTS setting of a config. Adaptive
/// simulations (4-1) with the adaptive temperature (4-2) are [`Sims::Adaptive`] (a sweep's
/// `adaptive` cell), with a fixed temperature [`Sims::AdaptiveN`] (`adaptive-n`); fixed
/// simulations are [`Sims::Fixed`] whatever the temperature.
pub fn identify(cfg: &TrainConfig) -> (String, String, Sims) {
    let norm = cfg.env.ends_with("-norm");
    let env = crate::env::lookup(&cfg.env)
        .map(|(s, _)| s.name.to_string())
        .unwrap_or_else(|_| cfg.env.trim_end_matches("-norm").to_string());
    let variant = match cfg.preset.as_str() {
        "thesis" | "chapter4" => "chapter4".to_string(),
        "original" | "reward-norm" if norm => "reward-norm".to_string(),
        p if norm => format!("{p}+reward-norm"),
        p => p.to_string(),
    };
    let sims = match (cfg.search.simulations, cfg.search.temperature) {
        (Simulations::Fixed { n }, _) => Sims::Fixed(n),
        (Simulations::Adaptive { .. }, Temperature::Adaptive { .. }) => Sims::Adaptive,
        (Simulations::Adaptive { .. }, Temperature::Fixed { .. }) => Sims::AdaptiveN,
    };
    (env, variant, sims)
}

/// Where in the budget an episode ended, as a fraction: of the seconds (time budgets) or of the
/// simulations (simulation budgets). Cost budgets need the rows' counters: [`positions`].
pub fn budget_position(budget: Budget, p: &EpisodePoint) -> f64 {
    match budget {
        Budget::Seconds(s) => p.wall_s / s,
        Budget::Simulations(n) => p.cum_sims / n as f64,
        Budget::Cost(_) => f64::NAN,
    }
}

/// `[E]` where in the budget each episode ended (see [`budget_position`]); for a cost budget the
/// charge at the row over the budget's cost, from `charges` `[E]` (the rows' counters).
pub fn positions(budget: Budget, episodes: &[EpisodePoint], charges: &[Charges]) -> Vec<f64> {
    match budget {
        Budget::Cost(c) => charges.iter().map(|k| k.charge(&c) / c.cost).collect(),
        b => episodes.iter().map(|p| budget_position(b, p)).collect(),
    }
}

/// The mean return over the last [`FINAL_SHARE`] of the budget: episodes that ended after
/// 85% of the seconds (time budgets) or of the simulations (simulation budgets); the last episode
/// if none did. NaN without episodes. Cost budgets: [`final_return_at`] with [`positions`].
pub fn final_return(budget: Budget, episodes: &[EpisodePoint]) -> f64 {
    let at: Vec<f64> = episodes
        .iter()
        .map(|p| budget_position(budget, p))
        .collect();
    final_return_at(&at, episodes)
}

/// [`final_return`] with the episodes' positions in the budget given (`at` `[E]`, fractions).
pub fn final_return_at(at: &[f64], episodes: &[EpisodePoint]) -> f64 {
    let Some(last) = episodes.last() else {
        return f64::NAN;
    };
    let tail: Vec<f64> = episodes
        .iter()
        .zip(at)
        .filter(|(_, x)| **x >= 1.0 - FINAL_SHARE)
        .map(|(p, _)| p.ret)
        .collect();
    if tail.is_empty() {
        last.ret
    } else {
        tail.iter().sum::<f64>() / tail.len() as f64
    }
}

/// The counters of one `episodes.csv` row that a cost model charges, cumulative over the run at
/// the row (B = 1 runs: the simulations summed over the rows are the run's).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Charges {
    /// Simulations of the run so far.
    pub simulations: f64,
    /// Training steps (minibatches) so far, the epoch after this episode included.
    pub train_steps: f64,
    /// Real environment steps so far.
    pub env_steps: f64,
    /// Simulations of the episode's last decision.
    pub last_decision_sims: f64,
    /// Episodes begun when the row was written: B = 1, the row's index + 2 (the row's episode
    /// and the next one, begun as the row's ended).
    pub episodes: f64,
}

impl Charges {
    /// The charge at the row under cost model `c`.
    pub fn charge(&self, c: &CostBudget) -> f64 {
        c.charge(&Counts {
            simulations: self.simulations,
            train_steps: self.train_steps,
            env_steps: self.env_steps,
            episodes: self.episodes,
        })
    }

    /// The charge when the episode's last decision began, where the run checked its budget
    /// before that decision: this row's counters less the last decision's simulation and
    /// environment step (one actor) and the next episode (not begun yet), with the training
    /// steps of the row before (`prev_train`).
    pub fn charge_before_last_decision(&self, c: &CostBudget, prev_train: f64) -> f64 {
        c.charge(&Counts {
            simulations: self.simulations - self.last_decision_sims,
            train_steps: prev_train,
            env_steps: self.env_steps - 1.0,
            episodes: self.episodes - 1.0,
        })
    }
}

/// The rows of a run under a cost budget with dearer training or environment steps (or a smaller
/// cost) than the run's own budget: the run under `c` would have recorded exactly the first
/// `truncate(..)` rows of this one, because the run does not depend on its budget until the
/// budget stops it, and it checks its budget before every decision (see `Trainer::run`). A row
/// is kept while the charge before its last decision is below `c.cost`. One actor (B = 1) and a
/// training epoch after every episode (`train_every = 1`) only: the charge between rows is then
/// known from the rows; [`check_truncatable`] says why not otherwise.
pub fn truncate(charges: &[Charges], c: &CostBudget) -> usize {
    let mut prev_train = 0.0;
    for (k, row) in charges.iter().enumerate() {
        if row.charge_before_last_decision(c, prev_train) >= c.cost {
            return k;
        }
        prev_train = row.train_steps;
    }
    charges.len()
}

/// Whether a run's rows can be cut to another cost model's by [`truncate`]: one actor, one
/// epoch per episode, and a cost model `c` that charges at least the run's own prices for
/// training and environment steps, the same for a simulation, and no more than the run's cost
/// (so that the run was not stopped before `c`'s stop).
pub fn check_truncatable(cfg: &TrainConfig, c: &CostBudget) -> Result<()> {
    let Budget::Cost(own) = cfg.budget else {
        return Err(Error::config(format!(
            "a run under a {} budget ({}) cannot be cut to a cost model: run it under a cost budget",
            cfg.budget.kind(),
            cfg.budget
        )));
    };
    if cfg.actors != 1 || cfg.train_every != 1 {
        return Err(Error::config(format!(
            "a run with actors = {} and train_every = {} cannot be cut to another cost model (the charge between rows is known only for one actor training after every episode)",
            cfg.actors, cfg.train_every
        )));
    }
    if !own.contains(c) {
        return Err(Error::config(format!(
            "the run's budget {own} does not cover the cost model {c}: the run must charge a simulation as much, training and environment steps, decisions and episodes no more, and have at least that cost"
        )));
    }
    Ok(())
}

/// `[E]` the counters of a run folder's rows (see [`Charges`]).
pub fn read_charges(dir: &Path) -> Result<Vec<Charges>> {
    let path = dir.join("episodes.csv");
    let (header, rows) = read_csv(&path)?;
    let idx = |n: &str| column(&header, n, &path);
    let (sims, train, env, last) = (
        idx("simulations")?,
        idx("train_steps")?,
        idx("env_steps")?,
        idx("last_decision_sims")?,
    );
    let mut cum = 0.0;
    Ok(rows
        .iter()
        .enumerate()
        .map(|(k, r)| {
            cum += num(r, sims);
            Charges {
                simulations: cum,
                train_steps: num(r, train),
                env_steps: num(r, env),
                last_decision_sims: num(r, last),
                episodes: (k + 2) as f64,
            }
        })
        .collect())
}

/// Field `i` of a CSV row as a number (NaN where it is missing or empty).
fn num(r: &[String], i: usize) -> f64 {
    r.get(i)
        .and_then(|v| v.trim().parse().ok())
        .unwrap_or(f64::NAN)
}

fn column(header: &[String], name: &str, path: &Path) -> Result<usize> {
    header.iter().position(|h| h == name).ok_or_else(|| {
        Error::config(format!(
            "{} has no column `{name}`: it was written by another version of grove",
            path.display()
        ))
    })
}

/// The episodes of a run folder.
pub fn read_episodes(dir: &Path) -> Result<Vec<EpisodePoint>> {
    let path = dir.join("episodes.csv");
    let (header, rows) = read_csv(&path)?;
    let idx = |n: &str| column(&header, n, &path);
    let (wall, ret, ent, vl, pl, sims, nadt, var, base) = (
        idx("wall_s")?,
        // The raw-reward return where the file has it, so `-norm` variants share one scale.
        idx("raw_return").or_else(|_| idx("return"))?,
        idx("mean_entropy")?,
        idx("mean_value_loss")?,
        idx("mean_policy_loss")?,
        idx("simulations")?,
        idx("mean_n_adt")?,
        idx("mean_root_variance")?,
        idx("mean_variance_baseline")?,
    );
    let mut cum = 0.0;
    let mut out = Vec::with_capacity(rows.len());
    for r in &rows {
        let s = num(r, sims);
        if s.is_finite() {
            cum += s;
        }
        out.push(EpisodePoint {
            wall_s: num(r, wall),
            cum_sims: cum,
            ret: num(r, ret),
            entropy: num(r, ent),
            value_loss: num(r, vl),
            policy_loss: num(r, pl),
            n_adt: num(r, nadt),
            variance: num(r, var),
            baseline: num(r, base),
        });
    }
    Ok(out)
}

/// A run folder as [`RunRecords`], with its config.
pub fn load_run(dir: &Path) -> Result<(TrainConfig, RunRecords)> {
    let cfg = TrainConfig::read_run(dir)?;
    let episodes = read_episodes(dir)?;
    let (env, variant, sims) = identify(&cfg);
    let summary = read_summary(dir)?;
    let sims_per_decision = match &summary {
        Some(s) if s.env_steps > 0 => s.simulations as f64 / s.env_steps as f64,
        _ => f64::NAN,
    };
    let axis = match cfg.budget {
        Budget::Seconds(_) => TimeAxis::WallClock,
        // Cost budgets are drawn against simulations (the charge's largest part).
        Budget::Simulations(_) | Budget::Cost(_) => TimeAxis::Simulations,
    };
    let final_return = match cfg.budget {
        Budget::Cost(_) => final_return_at(
            &positions(cfg.budget, &episodes, &read_charges(dir)?),
            &episodes,
        ),
        b => final_return(b, &episodes),
    };
    let rec = RunRecords {
        env,
        variant,
        sims,
        seed: cfg.seed,
        axis,
        final_return,
        episodes,
        sims_per_decision,
    };
    Ok((cfg, rec))
}

/// The run folders under `dir`: `dir` itself if it is one, else its `cells/*` (a sweep) and its
/// direct subfolders that are runs; sorted by path.
pub fn run_dirs(dir: &Path) -> Result<Vec<PathBuf>> {
    let is_run = |d: &Path| {
        d.join("config.toml").is_file() && crate::report::record_exists(&d.join("episodes.csv"))
    };
    if is_run(dir) {
        return Ok(vec![dir.to_path_buf()]);
    }
    if !dir.is_dir() {
        return Err(Error::config(format!(
            "{} is not a folder: give a run folder (from `grove train`) or a sweep folder (from `grove sweep`)",
            dir.display()
        )));
    }
    let mut out = vec![];
    for parent in [dir.join("cells"), dir.to_path_buf()] {
        let Ok(entries) = std::fs::read_dir(&parent) else {
            continue;
        };
        for e in entries.flatten() {
            let p = e.path();
            if p.is_dir() && is_run(&p) {
                out.push(p);
            }
        }
    }
    out.sort();
    Ok(out)
}

/// The part of a `decisions.jsonl` line the figures need.
#[derive(Clone, Debug, Deserialize)]
pub struct DecisionLine {
    /// The episode's id.
    pub episode: u64,
    /// The decision's index in the episode.
    pub step: usize,
    /// The actor that made it (0 in files written before the field existed).
    #[serde(default)]
    pub actor: usize,
    /// `[O]` the root observation.
    pub obs: Vec<f32>,
    /// The action taken.
    pub action: u32,
    /// `[A]` root Q, normalized (JSON has no infinity or NaN: those come back as null).
    pub q_norm: Vec<Option<f32>>,
    /// `[A]` the exploration term per root action (an unvisited edge's +inf comes back as null).
    pub explore: Vec<Option<f32>>,
    /// The argmax of the network's root prior.
    pub net_argmax: u32,
}

/// Streams the decisions of a run (malformed lines, e.g. a line cut by a crash, are skipped).
pub fn for_each_decision(dir: &Path, mut f: impl FnMut(DecisionLine)) -> Result<()> {
    let path = dir.join("decisions.jsonl");
    let Ok(file) = std::fs::File::open(&path) else {
        return Ok(());
    };
    for line in std::io::BufReader::new(file).lines() {
        let line = line.map_err(|e| Error::io(format!("reading {}", path.display()), e))?;
        if let Ok(d) = serde_json::from_str::<DecisionLine>(&line) {
            f(d);
        }
    }
    Ok(())
}

/// What the decision figures need from one run: the root traces of its first and last logged
/// episode (actor 0), and its visited 2-D states.
pub struct DecisionData {
    /// Actor 0's first logged episode.
    pub early: Option<RootQTrace>,
    /// Actor 0's last logged episode after the first (the one before it where the last was cut
    /// short by the end of the budget).
    pub later: Option<RootQTrace>,
    /// The visited states of every logged decision (environments with a 2-D observation only).
    pub visited: Visited,
}

/// Reads [`DecisionData`] from a run folder in one pass.
pub fn read_decisions(dir: &Path) -> Result<DecisionData> {
    // Episodes with a row in episodes.csv are complete; the last logged one may have been cut by
    // the end of the budget.
    let finished: std::collections::HashSet<u64> = read_csv(&dir.join("episodes.csv"))
        .map(|(h, rows)| {
            let i = h.iter().position(|c| c == "episode").unwrap_or(0);
            rows.iter().filter_map(|r| r.get(i)?.parse().ok()).collect()
        })
        .unwrap_or_default();
    let mut early: Option<RootQTrace> = None;
    let mut later: Option<RootQTrace> = None;
    let mut prev: Option<RootQTrace> = None;
    let mut visited = Visited::default();
    let f = |v: &Option<f32>| v.map_or(f64::INFINITY, |x| x as f64);
    for_each_decision(dir, |d| {
        if d.obs.len() == 2 {
            visited.obs.push([d.obs[0] as f64, d.obs[1] as f64]);
            visited.action.push(d.action);
            visited.disagree.push(d.net_argmax != d.action);
        }
        if d.actor != 0 {
            return;
        }
        let push = |t: &mut RootQTrace| {
            t.steps.push(d.step as f64);
            t.q_norm.push(
                d.q_norm
                    .iter()
                    .map(|q| q.map_or(f64::NAN, |x| x as f64))
                    .collect(),
            );
            t.explore.push(d.explore.iter().map(f).collect());
        };
        match &mut early {
            None => {
                let mut t = RootQTrace {
                    episode: d.episode,
                    ..RootQTrace::default()
                };
                push(&mut t);
                early = Some(t);
            }
            Some(t) if t.episode == d.episode => push(t),
            Some(_) => {
                if later.as_ref().is_none_or(|l| l.episode != d.episode) {
                    prev = later.take();
                    later = Some(RootQTrace {
                        episode: d.episode,
                        ..RootQTrace::default()
                    });
                }
                if let Some(l) = later.as_mut() {
                    push(l);
                }
            }
        }
    })?;
    if later
        .as_ref()
        .is_some_and(|l| !finished.contains(&l.episode))
        && prev.is_some()
    {
        later = prev;
    }
    Ok(DecisionData {
        early,
        later,
        visited,
    })
}
