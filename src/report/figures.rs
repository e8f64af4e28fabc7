//! The thesis's figures, drawn from plain records (no training types): return, decision entropy
//! and loss over time per n_MCTS (Figs. 4-2, 4-4, 4-5, and 3-2 to 3-7 per variant), final return
//! against n_MCTS (Fig. 4-3), the adaptive-search diagnostics (Fig. 4-10), root Q with its
//! exploration bound (Fig. 3-8), maps of the network over a 2-D state space (Figs. 4-6 to 4-8) and
//! the visited states with search/network disagreements (Figs. 4-9, 4-13).
//!
//! `sweep` loads run folders into these records; every function here writes `<stem>.png` and
//! `<stem>.svg` and returns the paths.

use super::plot::{self, Chart, Heatmap, HeatmapFigure, Marker, PointSeries, ScatterChart, Series};
use crate::error::Result;
use std::collections::BTreeSet;
use std::path::{Path, PathBuf};

/// What the x axis of the over-time figures measures.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum TimeAxis {
    /// Seconds since the run began (wall-clock budgets, as in the thesis).
    WallClock,
    /// Simulations searched so far (simulation budgets).
    Simulations,
}

impl TimeAxis {
    pub fn label(self) -> &'static str {
        match self {
            TimeAxis::WallClock => "wall-clock time (s)",
            TimeAxis::Simulations => "simulations searched (cumulative count)",
        }
    }
}

/// One finished episode of a run.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct EpisodePoint {
    pub wall_s: f64,
    /// Simulations of the run up to the end of this episode.
    pub cum_sims: f64,
    pub ret: f64,
    /// Mean H(pi_hat) of the episode's decisions (nats).
    pub entropy: f64,
    /// Loss (2-14) parts of the epoch after the episode (NaN if none ran).
    pub value_loss: f64,
    pub policy_loss: f64,
    pub n_adt: f64,
    pub variance: f64,
    pub baseline: f64,
}

/// The episode records of one run (a sweep cell), with what identifies it.
#[derive(Clone, Debug)]
pub struct RunRecords {
    /// Environment family, without the reward variant (`cartpole`).
    pub env: String,
    /// `original`, `no-bias`, `parent-init`, `reward-norm`, `adaptive-norm`, `uct`.
    pub variant: String,
    /// Fixed n_MCTS; `None`: adaptive (4-1).
    pub sims: Option<u32>,
    pub seed: u64,
    pub axis: TimeAxis,
    pub episodes: Vec<EpisodePoint>,
    /// Mean return over the last 15% of the budget.
    pub final_return: f64,
    /// Simulations per decision actually searched (total simulations / decisions).
    pub sims_per_decision: f64,
}

impl RunRecords {
    pub fn sims_label(&self) -> String {
        sims_label(self.sims)
    }

    fn x(&self, p: &EpisodePoint) -> f64 {
        match self.axis {
            TimeAxis::WallClock => p.wall_s,
            TimeAxis::Simulations => p.cum_sims,
        }
    }
}

/// `n_MCTS = 16` or `adaptive n_MCTS`.
pub fn sims_label(sims: Option<u32>) -> String {
    match sims {
        Some(n) => format!("n_MCTS = {n}"),
        None => "adaptive n_MCTS".into(),
    }
}

/// Running mean of the last `k` values (k >= 1).
pub fn running_mean(points: &[(f64, f64)], k: usize) -> Vec<(f64, f64)> {
    let k = k.max(1);
    let mut out = Vec::with_capacity(points.len());
    let mut sum = 0.0;
    for i in 0..points.len() {
        sum += points[i].1;
        if i >= k {
            sum -= points[i - k].1;
        }
        out.push((points[i].0, sum / (i + 1).min(k) as f64));
    }
    out
}

/// Mean over runs with a min-max band, on a grid of `grid` x values over the span all runs cover:
/// at each x, every run whose records span x contributes its last value at or before x.
pub fn mean_band(runs: &[Vec<(f64, f64)>], grid: usize) -> Series {
    // The span every run covers, so the mean never jumps where one run ends (the union if they
    // do not overlap).
    let (mut lo, mut hi) = (f64::NEG_INFINITY, f64::INFINITY);
    let (mut ulo, mut uhi) = (f64::INFINITY, f64::NEG_INFINITY);
    for r in runs {
        if let (Some(a), Some(b)) = (r.first(), r.last()) {
            (lo, hi) = (lo.max(a.0), hi.min(b.0));
            (ulo, uhi) = (ulo.min(a.0), uhi.max(b.0));
        }
    }
    if !(lo.is_finite() && hi.is_finite() && lo <= hi) {
        (lo, hi) = (ulo, uhi);
    }
    let mut s = Series::default();
    if !lo.is_finite() {
        return s;
    }
    let grid = grid.max(2);
    for g in 0..grid {
        let x = if hi > lo {
            lo + (hi - lo) * g as f64 / (grid - 1) as f64
        } else {
            lo
        };
        let vals: Vec<f64> = runs
            .iter()
            .filter(|r| r.first().is_some_and(|p| p.0 <= x) && r.last().is_some_and(|p| p.0 >= x))
            .filter_map(|r| {
                let i = r.partition_point(|p| p.0 <= x);
                r.get(i.checked_sub(1)?).map(|p| p.1)
            })
            .collect();
        if vals.is_empty() {
            continue;
        }
        let mean = vals.iter().sum::<f64>() / vals.len() as f64;
        let (mn, mx) = vals
            .iter()
            .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), &v| {
                (a.min(v), b.max(v))
            });
        s.points.push((x, mean));
        if runs.len() > 1 {
            s.band.push((x, mn, mx));
        }
    }
    s
}

/// Sorted sims settings: fixed ascending, adaptive last.
fn sims_order(a: &Option<u32>) -> u64 {
    a.map_or(u64::MAX, |n| n as u64)
}

/// Runs grouped by a key, groups in a stable order.
fn group<'a, K: Ord + Clone>(
    runs: &[&'a RunRecords],
    key: impl Fn(&RunRecords) -> K,
) -> Vec<(K, Vec<&'a RunRecords>)> {
    let keys: BTreeSet<K> = runs.iter().map(|r| key(r)).collect();
    keys.into_iter()
        .map(|k| {
            let members = runs.iter().copied().filter(|r| key(r) == k).collect();
            (k, members)
        })
        .collect()
}

/// One series per group: the metric (finite values only, smoothed over `smooth` episodes) as mean
/// over the group's runs with a min-max band.
fn metric_series(
    groups: &[(String, Vec<&RunRecords>)],
    metric: &dyn Fn(&EpisodePoint) -> f64,
    smooth: usize,
) -> Vec<Series> {
    groups
        .iter()
        .map(|(name, runs)| {
            let curves: Vec<Vec<(f64, f64)>> = runs
                .iter()
                .map(|r| {
                    let pts: Vec<(f64, f64)> = r
                        .episodes
                        .iter()
                        .map(|p| (r.x(p), metric(p)))
                        .filter(|p| p.0.is_finite() && p.1.is_finite())
                        .collect();
                    running_mean(&pts, smooth)
                })
                .filter(|c| !c.is_empty())
                .collect();
            let mut s = mean_band(&curves, 120);
            s.name = if runs.len() > 1 {
                format!("{name} (mean, min-max of {} seeds)", runs.len())
            } else {
                format!("{name} (seed {})", runs[0].seed)
            };
            s
        })
        .filter(|s| !s.points.is_empty())
        .collect()
}

fn axis_of(runs: &[&RunRecords]) -> TimeAxis {
    if runs.iter().all(|r| r.axis == TimeAxis::WallClock) {
        TimeAxis::WallClock
    } else {
        TimeAxis::Simulations
    }
}

/// File-name-safe form of a label.
pub fn slug(s: &str) -> String {
    s.chars()
        .map(|c| {
            if c.is_ascii_alphanumeric() || c == '-' {
                c.to_ascii_lowercase()
            } else {
                '-'
            }
        })
        .collect::<String>()
        .split('-')
        .filter(|p| !p.is_empty())
        .collect::<Vec<_>>()
        .join("-")
}

fn sims_slug(sims: Option<u32>) -> String {
    sims.map_or("adaptive".into(), |n| format!("n{n}"))
}

/// The figures drawn from `episodes.csv` alone, for every environment among `runs`, into `out`:
/// per variant, return / decision entropy / loss over time per n_MCTS (Figs. 4-2, 4-4, 4-5); with
/// several variants, return over time per variant for each n_MCTS (Figs. 3-2 to 3-7); final return
/// against n_MCTS (Fig. 4-3); and for adaptive runs the root-return variance, its baseline and
/// n_adt (Fig. 4-10).
pub fn episode_figures(runs: &[RunRecords], out: &Path) -> Result<Vec<PathBuf>> {
    let mut files = vec![];
    let all: Vec<&RunRecords> = runs.iter().collect();
    for (env, env_runs) in group(&all, |r| r.env.clone()) {
        let axis = axis_of(&env_runs);
        let variants = group(&env_runs, |r| r.variant.clone());
        for (variant, vruns) in &variants {
            let by_sims: Vec<(String, Vec<&RunRecords>)> =
                group(vruns, |r| (sims_order(&r.sims), r.sims))
                    .into_iter()
                    .map(|((_, s), rs)| (sims_label(s), rs))
                    .collect();
            let stem = out.join(format!("{}-{}", slug(&env), slug(variant)));
            files.extend(plot::line_chart(
                &Chart {
                    title: format!(
                        "{env} ({variant}): return per episode (20-episode running mean)"
                    ),
                    x_label: axis.label().into(),
                    y_label: "episode return (sum of rewards)".into(),
                    series: metric_series(&by_sims, &|p| p.ret, 20),
                },
                &stem.with_file_name(format!("{}-return", file_name(&stem))),
            )?);
            files.extend(plot::line_chart(
                &Chart {
                    title: format!(
                        "{env} ({variant}): mean decision entropy H(pi_hat) (20-episode mean)"
                    ),
                    x_label: axis.label().into(),
                    y_label: "entropy of the search policy (nats)".into(),
                    series: metric_series(&by_sims, &|p| p.entropy, 20),
                },
                &stem.with_file_name(format!("{}-entropy", file_name(&stem))),
            )?);
            let loss_panel = |title: &str, f: &dyn Fn(&EpisodePoint) -> f64| Chart {
                title: title.into(),
                x_label: axis.label().into(),
                y_label: "loss per minibatch (mean over the epoch)".into(),
                series: metric_series(&by_sims, f, 10),
            };
            files.extend(plot::line_panels(
                &format!(
                    "{env} ({variant}): training loss (2-14) after each episode (10-episode mean)"
                ),
                &[
                    loss_panel("value loss (V - V_hat)^2", &|p| p.value_loss),
                    loss_panel("policy loss: cross-entropy to pi_hat (nats)", &|p| {
                        p.policy_loss
                    }),
                ],
                2,
                &stem.with_file_name(format!("{}-loss", file_name(&stem))),
            )?);
            let adaptive: Vec<&RunRecords> =
                vruns.iter().copied().filter(|r| r.sims.is_none()).collect();
            if !adaptive.is_empty() {
                let one = vec![("adaptive".to_string(), adaptive.clone())];
                let mut var = metric_series(&one, &|p| p.variance, 10);
                let mut base = metric_series(&one, &|p| p.baseline, 10);
                for s in var.iter_mut() {
                    s.name = format!("root-return variance, {}", s.name);
                }
                for s in base.iter_mut() {
                    s.name = format!("variance baseline, {}", s.name);
                }
                var.extend(base);
                let panels = [
                    Chart {
                        title: "mean root-return variance and its baseline per episode".into(),
                        x_label: axis.label().into(),
                        y_label: "variance of root returns (return^2)".into(),
                        series: var,
                    },
                    Chart {
                        title: "mean extra simulations n_adt per decision".into(),
                        x_label: axis.label().into(),
                        y_label: "n_adt (simulations per decision)".into(),
                        series: metric_series(&one, &|p| p.n_adt, 10),
                    },
                ];
                files.extend(plot::line_panels(
                    &format!(
                        "{env} ({variant}): adaptive n_MCTS (4-1) over training (10-episode mean)"
                    ),
                    &panels,
                    2,
                    &stem.with_file_name(format!("{}-adaptive", file_name(&stem))),
                )?);
            }
        }
        if variants.len() > 1 {
            for ((_, sims), sruns) in group(&env_runs, |r| (sims_order(&r.sims), r.sims)) {
                let by_variant: Vec<(String, Vec<&RunRecords>)> =
                    group(&sruns, |r| r.variant.clone());
                files.extend(plot::line_chart(
                    &Chart {
                        title: format!(
                            "{env}, {}: return per episode by tree policy (20-episode mean)",
                            sims_label(sims)
                        ),
                        x_label: axis.label().into(),
                        y_label: "episode return (sum of rewards)".into(),
                        series: metric_series(&by_variant, &|p| p.ret, 20),
                    },
                    &out.join(format!(
                        "{}-variants-{}-return",
                        slug(&env),
                        sims_slug(sims)
                    )),
                )?);
            }
        }
        files.extend(final_return_figure(&env, &env_runs, out)?);
    }
    Ok(files)
}

fn file_name(p: &Path) -> String {
    p.file_name()
        .map(|f| f.to_string_lossy().into_owned())
        .unwrap_or_default()
}

/// Fig. 4-3: final return (mean over the last 15% of the budget) against n_MCTS, per variant: the
/// mean over seeds joined by a line, min-max bars, every seed as a faint dot; adaptive runs as
/// crosses at the simulations per decision they actually used.
fn final_return_figure(env: &str, runs: &[&RunRecords], out: &Path) -> Result<Vec<PathBuf>> {
    let mut series = vec![];
    for (k, (variant, vruns)) in group(runs, |r| r.variant.clone()).into_iter().enumerate() {
        let color = palette(k);
        let mut mean = PointSeries {
            name: format!("{variant}: mean over seeds, min-max bars"),
            line: true,
            size: 5,
            color: Some(color),
            ..PointSeries::default()
        };
        let mut seeds = PointSeries {
            size: 3,
            color: Some(color),
            alpha: 0.35,
            ..PointSeries::default()
        };
        let mut adaptive = PointSeries {
            marker: Marker::Cross,
            size: 7,
            color: Some(color),
            ..PointSeries::default()
        };
        for ((_, sims), cell) in group(&vruns, |r| (sims_order(&r.sims), r.sims)) {
            let vals: Vec<f64> = cell
                .iter()
                .map(|r| r.final_return)
                .filter(|v| v.is_finite())
                .collect();
            if vals.is_empty() {
                continue;
            }
            let m = vals.iter().sum::<f64>() / vals.len() as f64;
            let (lo, hi) = vals
                .iter()
                .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), &v| {
                    (a.min(v), b.max(v))
                });
            match sims {
                Some(n) => {
                    let x = n as f64;
                    mean.points.push((x, m));
                    mean.errors.push((x, lo, hi));
                    seeds.points.extend(vals.iter().map(|&v| (x, v)));
                }
                None => {
                    let x =
                        cell.iter().map(|r| r.sims_per_decision).sum::<f64>() / cell.len() as f64;
                    adaptive.name =
                        format!("{variant}: adaptive, at its mean simulations per decision");
                    adaptive.points.push((x.max(1.0), m));
                    adaptive.errors.push((x.max(1.0), lo, hi));
                }
            }
        }
        series.extend(
            [mean, seeds, adaptive]
                .into_iter()
                .filter(|s| !s.points.is_empty()),
        );
    }
    let budget = if runs.iter().all(|r| r.axis == TimeAxis::WallClock) {
        "time"
    } else {
        "simulation"
    };
    plot::scatter_chart(
        &ScatterChart {
            title: format!("{env}: mean return over the last 15% of the {budget} budget"),
            x_label: "n_MCTS (simulations per decision, log2 scale)".into(),
            y_label: "final return (mean episode return)".into(),
            series,
            log2_x: true,
            log10_y: false,
        },
        &out.join(format!("{}-final-return", slug(env))),
    )
}

fn palette(k: usize) -> (u8, u8, u8) {
    use plotters::style::{Color, Palette, Palette99};
    let c = Palette99::pick(k).to_rgba();
    (c.0, c.1, c.2)
}

/// The root of every decision of one logged episode: normalized Q and the exploration term per
/// action (non-finite where the edge is unvisited under an unvisited-first policy).
#[derive(Clone, Debug, Default)]
pub struct RootQTrace {
    pub episode: u64,
    pub steps: Vec<f64>,
    /// `[step][action]`
    pub q_norm: Vec<Vec<f64>>,
    pub explore: Vec<Vec<f64>>,
}

fn root_q_panel(variant: &str, t: &RootQTrace, actions: &[String]) -> Chart {
    let cap = t
        .explore
        .iter()
        .flatten()
        .copied()
        .filter(|e| e.is_finite())
        .fold(0.0f64, f64::max)
        .max(1e-3);
    let series = actions
        .iter()
        .enumerate()
        .map(|(a, name)| {
            let mut s = Series {
                name: name.clone(),
                ..Series::default()
            };
            for (k, &step) in t.steps.iter().enumerate() {
                let q = t.q_norm[k].get(a).copied().unwrap_or(f64::NAN);
                let e = t.explore[k].get(a).copied().unwrap_or(f64::NAN);
                if !q.is_finite() {
                    continue;
                }
                let e = if e.is_finite() { e } else { cap };
                s.points.push((step, q));
                s.band.push((step, q - e, q + e));
            }
            s
        })
        .collect();
    Chart {
        title: format!("{variant}: episode {}", t.episode),
        x_label: "decision step in the episode".into(),
        y_label: "root Q (normalized); band: +- exploration term".into(),
        series,
    }
}

/// Fig. 3-8: root Q (as the tree policy sees it, normalized where the variant normalizes) per
/// action, with the band Q +- exploration term, over the steps of an early and a later episode,
/// one row per variant.
pub fn root_q_figure(
    env: &str,
    rows: &[(String, RootQTrace, Option<RootQTrace>)],
    actions: &[String],
    stem: &Path,
) -> Result<Vec<PathBuf>> {
    let mut panels = vec![];
    for (variant, early, later) in rows {
        panels.push(root_q_panel(variant, early, actions));
        if let Some(l) = later {
            panels.push(root_q_panel(variant, l, actions));
        }
    }
    let cols = if rows.iter().all(|r| r.2.is_some()) {
        2
    } else {
        1
    };
    plot::line_panels(
        &format!(
            "{env}: root Q per action with its exploration bound, early vs later episode (Fig. 3-8)"
        ),
        &panels,
        cols,
        stem,
    )
}

/// Labels of a 2-D observation space (with units) and the grid the maps cover.
#[derive(Clone, Debug)]
pub struct StateGrid {
    pub x_label: String,
    pub y_label: String,
    pub x_range: (f64, f64),
    pub y_range: (f64, f64),
    pub nx: usize,
    pub ny: usize,
}

impl StateGrid {
    /// The cell centres, row by row (`y` outer): what the maps' values are computed at.
    pub fn points(&self) -> Vec<[f32; 2]> {
        let (dx, dy) = (
            (self.x_range.1 - self.x_range.0) / self.nx as f64,
            (self.y_range.1 - self.y_range.0) / self.ny as f64,
        );
        (0..self.ny)
            .flat_map(|iy| {
                (0..self.nx).map(move |ix| {
                    [
                        (self.x_range.0 + (ix as f64 + 0.5) * dx) as f32,
                        (self.y_range.0 + (iy as f64 + 0.5) * dy) as f32,
                    ]
                })
            })
            .collect()
    }
}

/// The network over a [`StateGrid`] at one weight snapshot.
#[derive(Clone, Debug, Default)]
pub struct MapSnapshot {
    /// e.g. `after episode 50`.
    pub label: String,
    pub value: Vec<f64>,
    pub entropy: Vec<f64>,
    pub argmax: Vec<f64>,
}

/// Figs. 4-6 to 4-8: the value, the policy entropy and the argmax action of the network over the
/// state grid at each snapshot, as `<stem>-value`, `<stem>-entropy`, `<stem>-argmax`.
pub fn map_figures(
    what: &str,
    grid: &StateGrid,
    snaps: &[MapSnapshot],
    actions: &[String],
    stem: &Path,
) -> Result<Vec<PathBuf>> {
    let panels = |f: &dyn Fn(&MapSnapshot) -> &Vec<f64>| -> Vec<Heatmap> {
        snaps
            .iter()
            .map(|s| Heatmap {
                title: s.label.clone(),
                x_range: grid.x_range,
                y_range: grid.y_range,
                nx: grid.nx,
                ny: grid.ny,
                values: f(s).clone(),
            })
            .collect()
    };
    let base = file_name(stem);
    let mut files = vec![];
    let figs = [
        (
            "value",
            format!("{what}: value head V(s) over the state space"),
            "V(s) (predicted return)",
            panels(&|s| &s.value),
            None,
        ),
        (
            "entropy",
            format!("{what}: entropy of the policy head over the state space"),
            "H(pi(.|s)) (nats)",
            panels(&|s| &s.entropy),
            None,
        ),
        (
            "argmax",
            format!("{what}: the policy head's most likely action"),
            "argmax_a pi(a|s)",
            panels(&|s| &s.argmax),
            Some(actions.to_vec()),
        ),
    ];
    for (suffix, title, value_label, panels, categories) in figs {
        files.extend(plot::heatmap_figure(
            &HeatmapFigure {
                title,
                x_label: grid.x_label.clone(),
                y_label: grid.y_label.clone(),
                value_label: value_label.into(),
                panels,
                categories,
                cols: 4,
            },
            &stem.with_file_name(format!("{base}-{suffix}")),
        )?);
    }
    Ok(files)
}

/// Visited states of the logged decisions of a run.
#[derive(Clone, Debug, Default)]
pub struct Visited {
    pub obs: Vec<[f64; 2]>,
    /// The search's action.
    pub action: Vec<u32>,
    /// The network's argmax differs from the search's action.
    pub disagree: Vec<bool>,
}

/// Figs. 4-9 and 4-13: the visited states coloured by the search's action, with the states where
/// the network's argmax differs from the search's choice marked by black crosses.
pub fn visited_figure(
    what: &str,
    grid: &StateGrid,
    visited: &Visited,
    actions: &[String],
    stem: &Path,
) -> Result<Vec<PathBuf>> {
    let n = visited.obs.len();
    // At most about 30k points per figure (SVG size); every k-th decision.
    let every = n.div_ceil(30_000).max(1);
    let mut series: Vec<PointSeries> = actions
        .iter()
        .enumerate()
        .map(|(a, name)| PointSeries {
            name: format!("search chose {name}"),
            size: 2,
            color: Some(palette(a)),
            alpha: 0.45,
            ..PointSeries::default()
        })
        .collect();
    let mut cross = PointSeries {
        name: "network argmax differs from the search".into(),
        marker: Marker::Cross,
        size: 2,
        color: Some((0, 0, 0)),
        alpha: 0.5,
        ..PointSeries::default()
    };
    let mut disagreements = 0usize;
    for i in 0..n {
        let p = (visited.obs[i][0], visited.obs[i][1]);
        if visited.disagree[i] {
            disagreements += 1;
            if i % every == 0 {
                cross.points.push(p);
            }
        }
        if i % every == 0
            && let Some(s) = series.get_mut(visited.action[i] as usize)
        {
            s.points.push(p);
        }
    }
    series.retain(|s| !s.points.is_empty());
    let pct = if n > 0 {
        100.0 * disagreements as f64 / n as f64
    } else {
        0.0
    };
    cross.name =
        format!("network argmax differs from the search ({disagreements} of {n}, {pct:.1}%)");
    series.push(cross);
    // Fix the axes to the map grid by two invisible corner points.
    series.push(PointSeries {
        points: vec![
            (grid.x_range.0, grid.y_range.0),
            (grid.x_range.1, grid.y_range.1),
        ],
        size: 1,
        color: Some((255, 255, 255)),
        alpha: 0.01,
        ..PointSeries::default()
    });
    plot::scatter_chart(
        &ScatterChart {
            title: format!("{what}: visited states ({n} decisions)"),
            x_label: grid.x_label.clone(),
            y_label: grid.y_label.clone(),
            series,
            log2_x: false,
            log10_y: false,
        },
        stem,
    )
}
