//! The thesis's figures, drawn from plain records: return, decision entropy and loss over time
//! per n_MCTS (Figs. 4-2, 4-4, 4-5, 4-11, and the panels of 3-2 to 3-7 per variant), final return
//! against n_MCTS (Fig. 4-3), the adaptive-search diagnostics (Fig. 4-10), root Q with its
//! exploration bound (Fig. 3-8), maps of the network over a 2-D state space, one row per n_MCTS
//! (Figs. 4-6 to 4-8, 4-12) and the visited states with search/network disagreements, one panel
//! per n_MCTS (Figs. 3-6, 4-9, 4-13).
//!
//! Every band and error bar is the 95% percentile-bootstrap interval of the mean across seeds
//! ([`seed_ci`]); with one seed there is none. `sweep` loads run folders into these records (the
//! only types from elsewhere are the sweep's n_MCTS setting [`Sims`] and the search's
//! [`QNorm`]); every function here writes `<stem>.png` and `<stem>.svg` and returns the paths.

use crate::error::Result;
use crate::grid::Sims;
use crate::report::plot::{
    self, Chart, Heatmap, HeatmapFigure, LegendEntry, Marker, PointSeries, ScatterChart,
    ScatterPanels, Series,
};
use crate::report::stats;
use crate::search::QNorm;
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
    /// The axis label, with units.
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
    /// Seconds since the run began at the end of this episode.
    pub wall_s: f64,
    /// Simulations of the run up to the end of this episode.
    pub cum_sims: f64,
    /// The episode's return (`episodes.csv`'s `raw_return` where it has one, so `-norm` variants
    /// share one scale).
    pub ret: f64,
    /// Mean H(pi_hat) of the episode's decisions (nats).
    pub entropy: f64,
    /// The value part of loss (2-14) in the epoch after the episode (NaN if none ran).
    pub value_loss: f64,
    /// The policy part of loss (2-14) in the same epoch (NaN if none ran).
    pub policy_loss: f64,
    /// Mean n_adt (4-1) over the episode's decisions.
    pub n_adt: f64,
    /// Mean variance of the root returns over the episode's decisions.
    pub variance: f64,
    /// Mean variance baseline R~_roll (4-1) over the episode's decisions.
    pub baseline: f64,
}

/// The episode records of one run (a sweep cell), with what identifies it.
#[derive(Clone, Debug)]
pub struct RunRecords {
    /// Environment family, without the reward variant (`cartpole`).
    pub env: String,
    /// `original`, `no-bias`, `parent-init`, `reward-norm`, `adaptive-norm`, `chapter4`, ...
    pub variant: String,
    /// The n_MCTS setting: fixed, adaptive n_MCTS with adaptive temperature (4-1, 4-2), or
    /// adaptive n_MCTS alone (4-1).
    pub sims: Sims,
    /// The run's seed.
    pub seed: u64,
    /// What the over-time figures put on the x axis.
    pub axis: TimeAxis,
    /// The run's episodes, in the order they finished.
    pub episodes: Vec<EpisodePoint>,
    /// Mean return over the last 15% of the budget.
    pub final_return: f64,
    /// Simulations per decision actually searched (total simulations / decisions).
    pub sims_per_decision: f64,
}

impl RunRecords {
    /// The legend / title name of the run's n_MCTS setting ([`sims_label`]).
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

/// The legend / title name of an n_MCTS setting: `n_MCTS = 16`, `adaptive n_MCTS + tau (4-1,
/// 4-2)` or `adaptive n_MCTS (4-1)`.
pub fn sims_label(sims: Sims) -> String {
    match sims {
        Sims::Fixed(n) => format!("n_MCTS = {n}"),
        Sims::Adaptive => "adaptive n_MCTS + tau (4-1, 4-2)".into(),
        Sims::AdaptiveN => "adaptive n_MCTS (4-1)".into(),
    }
}

/// The file-name part of an n_MCTS setting, as in cell folder names: `n16`, `adaptive`,
/// `adaptive-n`.
pub fn sims_slug(sims: Sims) -> String {
    match sims {
        Sims::Fixed(n) => format!("n{n}"),
        other => other.to_string(),
    }
}

/// Level of every interval around a mean over seeds (figure bands and bars, the report's column).
pub const CI_LEVEL: f64 = 0.95;
/// Bootstrap resamples per interval.
pub const CI_RESAMPLES: usize = 1000;
/// Seed of the bootstrap resampling: fixed, so a redraw gives the same figure.
pub const CI_SEED: u64 = 0x5eed;

/// The 95% percentile-bootstrap interval `(lo, hi)` of the mean of `x` (one value per seed):
/// [`stats::bootstrap_mean_ci`] with [`CI_LEVEL`], [`CI_RESAMPLES`], [`CI_SEED`]. `(v, v)` for
/// one value, NaN for none.
pub fn seed_ci(x: &[f64]) -> (f64, f64) {
    stats::bootstrap_mean_ci(x, CI_LEVEL, CI_RESAMPLES, CI_SEED)
}

/// What a line over `n` seeds shows, for legends: `mean, 95% CI of 10 seeds` (`seed 3` for one).
fn seeds_legend(runs: &[&RunRecords]) -> String {
    match runs {
        [one] => format!("seed {}", one.seed),
        _ => format!("mean, 95% CI of {} seeds", runs.len()),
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

/// Mean over runs with, as its band, the 95% bootstrap interval of that mean across runs
/// ([`seed_ci`]), on a grid of `grid` x values over the span all runs cover. `runs[k]` is run k's
/// `(x, y)` points sorted by x; at each grid x, every run whose records span x contributes its
/// last value at or before x. With one run there is no band.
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
        s.points.push((x, stats::mean(&vals)));
        if runs.len() > 1 {
            let (ci_lo, ci_hi) = seed_ci(&vals);
            s.band.push((x, ci_lo, ci_hi));
        }
    }
    s
}

/// Runs grouped by a key, groups in the key's order.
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

/// One series per group, named `<group name> (mean, 95% CI of N seeds)`: the metric (finite
/// values only, smoothed over `smooth` episodes) as the mean over the group's runs with its
/// bootstrap band ([`mean_band`], 120 grid points).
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
            s.name = format!("{name} ({})", seeds_legend(runs));
            s
        })
        .filter(|s| !s.points.is_empty())
        .collect()
}

/// Runs grouped by n_MCTS setting (fixed ascending, then adaptive, then adaptive-n), each group
/// named by [`sims_label`].
fn by_sims<'a>(runs: &[&'a RunRecords]) -> Vec<(String, Vec<&'a RunRecords>)> {
    group(runs, |r| r.sims)
        .into_iter()
        .map(|(s, rs)| (sims_label(s), rs))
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

/// The figures drawn from `episodes.csv` alone, for every environment among `runs`, into `out`:
/// per variant, return / decision entropy / loss over time per n_MCTS setting (Figs. 4-2, 4-4,
/// 4-5; 4-11 with adaptive cells) and for adaptive runs the root-return variance, its baseline and
/// n_adt (Fig. 4-10); with several variants, return over time per variant for each n_MCTS setting
/// (the return panels of Figs. 3-2 to 3-7); final return against n_MCTS (Fig. 4-3).
pub fn episode_figures(runs: &[RunRecords], out: &Path) -> Result<Vec<PathBuf>> {
    let mut files = vec![];
    let all: Vec<&RunRecords> = runs.iter().collect();
    for (env, env_runs) in group(&all, |r| r.env.clone()) {
        let axis = axis_of(&env_runs);
        let variants = group(&env_runs, |r| r.variant.clone());
        for (variant, vruns) in &variants {
            let what = format!("{env} ({variant})");
            let stem = format!("{}-{}", slug(&env), slug(variant));
            files.extend(over_time_figures(&what, axis, &by_sims(vruns), out, &stem)?);
            let adaptive: Vec<&RunRecords> = vruns
                .iter()
                .copied()
                .filter(|r| r.sims.fixed().is_none())
                .collect();
            if !adaptive.is_empty() {
                files.extend(adaptive_figure(
                    &what,
                    axis,
                    &by_sims(&adaptive),
                    &out.join(format!("{stem}-adaptive")),
                )?);
            }
        }
        if variants.len() > 1 {
            files.extend(variants_figures(&env, axis, &env_runs, out)?);
        }
        files.extend(final_return_figure(&env, &env_runs, out)?);
    }
    Ok(files)
}

/// Return, decision entropy and loss over time, one line per group (Figs. 4-2, 4-4, 4-5): as
/// `<stem>-return`, `<stem>-entropy`, `<stem>-loss` in `out`.
fn over_time_figures(
    what: &str,
    axis: TimeAxis,
    groups: &[(String, Vec<&RunRecords>)],
    out: &Path,
    stem: &str,
) -> Result<Vec<PathBuf>> {
    let mut files = plot::line_chart(
        &Chart {
            title: format!("{what}: return per episode (20-episode running mean)"),
            x_label: axis.label().into(),
            y_label: "episode return (sum of rewards)".into(),
            series: metric_series(groups, &|p| p.ret, 20),
        },
        &out.join(format!("{stem}-return")),
    )?;
    files.extend(plot::line_chart(
        &Chart {
            title: format!("{what}: mean decision entropy H(pi_hat) (20-episode mean)"),
            x_label: axis.label().into(),
            y_label: "entropy of the search policy (nats)".into(),
            series: metric_series(groups, &|p| p.entropy, 20),
        },
        &out.join(format!("{stem}-entropy")),
    )?);
    let loss_panel = |title: &str, f: &dyn Fn(&EpisodePoint) -> f64| Chart {
        title: title.into(),
        x_label: axis.label().into(),
        y_label: "loss per minibatch (mean over the epoch)".into(),
        series: metric_series(groups, f, 10),
    };
    files.extend(plot::line_panels(
        &format!("{what}: training loss (2-14) after each episode (10-episode mean)"),
        &[
            loss_panel("value loss (V - V_hat)^2", &|p| p.value_loss),
            loss_panel("policy loss: cross-entropy to pi_hat (nats)", &|p| {
                p.policy_loss
            }),
        ],
        2,
        &out.join(format!("{stem}-loss")),
    )?);
    Ok(files)
}

/// Fig. 4-10 for the adaptive groups of one variant: the mean root-return variance and its
/// baseline per episode, and n_adt, one line per adaptive setting, as `stem`.
fn adaptive_figure(
    what: &str,
    axis: TimeAxis,
    groups: &[(String, Vec<&RunRecords>)],
    stem: &Path,
) -> Result<Vec<PathBuf>> {
    let mut var = metric_series(groups, &|p| p.variance, 10);
    let mut base = metric_series(groups, &|p| p.baseline, 10);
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
            series: metric_series(groups, &|p| p.n_adt, 10),
        },
    ];
    plot::line_panels(
        &format!("{what}: adaptive n_MCTS over training (10-episode mean)"),
        &panels,
        2,
        stem,
    )
}

/// With several variants, for each n_MCTS setting: return over time, one line per variant, as
/// `<env>-variants-<sims>-return`.
fn variants_figures(
    env: &str,
    axis: TimeAxis,
    runs: &[&RunRecords],
    out: &Path,
) -> Result<Vec<PathBuf>> {
    let mut files = vec![];
    for (sims, sruns) in group(runs, |r| r.sims) {
        let by_variant = group(&sruns, |r| r.variant.clone());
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
            &out.join(format!("{}-variants-{}-return", slug(env), sims_slug(sims))),
        )?);
    }
    Ok(files)
}

/// The marker of an n_MCTS setting in Fig. 4-3: dots for fixed n_MCTS, a cross for adaptive
/// n_MCTS + tau, a triangle for adaptive n_MCTS alone.
fn sims_marker(sims: Sims) -> Marker {
    match sims {
        Sims::Fixed(_) => Marker::Circle,
        Sims::Adaptive => Marker::Cross,
        Sims::AdaptiveN => Marker::Triangle,
    }
}

/// Fig. 4-3: final return (mean over the last 15% of the budget) against n_MCTS, per variant: the
/// mean over seeds joined by a line with 95% bootstrap bars ([`seed_ci`]; none for one seed),
/// every seed as a faint dot; each adaptive setting as its own marker at the simulations per
/// decision it used (mean over seeds).
fn final_return_figure(env: &str, runs: &[&RunRecords], out: &Path) -> Result<Vec<PathBuf>> {
    let mut series = vec![];
    for (k, (variant, vruns)) in group(runs, |r| r.variant.clone()).into_iter().enumerate() {
        let color = palette(k);
        let point = |name: String, marker, size, alpha| PointSeries {
            name,
            marker,
            size,
            color: Some(color),
            alpha,
            ..PointSeries::default()
        };
        let mut mean = PointSeries {
            line: true,
            ..point(String::new(), Marker::Circle, 5, 1.0)
        };
        let mut seeds = point(String::new(), Marker::Circle, 3, 0.35);
        let mut adaptive = vec![];
        for (sims, cell) in group(&vruns, |r| r.sims) {
            let vals: Vec<f64> = cell
                .iter()
                .map(|r| r.final_return)
                .filter(|v| v.is_finite())
                .collect();
            if vals.is_empty() {
                continue;
            }
            let (x, target) = match sims.fixed() {
                Some(n) => {
                    seeds.points.extend(vals.iter().map(|&v| (n as f64, v)));
                    mean.name = format!("{variant}: mean over seeds, 95% CI bars");
                    (n as f64, &mut mean)
                }
                None => {
                    adaptive.push(point(
                        format!(
                            "{variant}, {}: at its simulations per decision",
                            sims_label(sims)
                        ),
                        sims_marker(sims),
                        7,
                        1.0,
                    ));
                    let spd: Vec<f64> = cell.iter().map(|r| r.sims_per_decision).collect();
                    let x = stats::mean(&spd).max(1.0);
                    (x, adaptive.last_mut().expect("just pushed"))
                }
            };
            target.points.push((x, stats::mean(&vals)));
            if vals.len() > 1 {
                let (lo, hi) = seed_ci(&vals);
                target.errors.push((x, lo, hi));
            }
        }
        series.push(mean);
        series.push(seeds);
        series.extend(adaptive);
    }
    series.retain(|s| !s.points.is_empty());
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

/// The root of every decision of one logged episode: Q as the tree policy sees it (normalized
/// only where the run normalizes) and the exploration term per action (non-finite where the edge
/// is unvisited under an unvisited-first policy).
#[derive(Clone, Debug, Default)]
pub struct RootQTrace {
    /// The episode the decisions belong to.
    pub episode: u64,
    /// `[steps]` each decision's step index within the episode.
    pub steps: Vec<f64>,
    /// `[step][action]` root Q as the tree policy saw it.
    pub q_norm: Vec<Vec<f64>>,
    /// `[step][action]` the exploration term (non-finite where the edge is unvisited under an
    /// unvisited-first policy).
    pub explore: Vec<Vec<f64>>,
}

/// One row of Fig. 3-8: its name and how its root Q is scaled.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct RootQLabel {
    /// e.g. `original, n_MCTS = 16`.
    pub name: String,
    /// The search's Q normalization (`search.q_norm`).
    pub q_norm: QNorm,
    /// Trained on the environment's normalized reward (a `-norm` environment, A.1 / A.2).
    pub reward_norm: bool,
}

impl From<&str> for RootQLabel {
    /// A row whose Q is raw (no normalization of any kind).
    fn from(name: &str) -> Self {
        RootQLabel {
            name: name.to_string(),
            q_norm: QNorm::None,
            reward_norm: false,
        }
    }
}

impl RootQLabel {
    /// The y-axis label: `root Q`, with what normalizes it only where something does.
    pub fn y_label(&self) -> String {
        let how = match (self.q_norm, self.reward_norm) {
            (QNorm::None, false) => String::new(),
            (QNorm::None, true) => " (of normalized rewards)".into(),
            (q, reward) => format!(
                " ({}{})",
                match q {
                    QNorm::MinMax => "min-max normalized",
                    _ => "normalized by moments",
                },
                if reward {
                    ", of normalized rewards"
                } else {
                    ""
                }
            ),
        };
        format!("root Q{how}; band: +- exploration term")
    }
}

fn root_q_panel(label: &RootQLabel, t: &RootQTrace, actions: &[String]) -> Chart {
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
        title: format!("{}: episode {}", label.name, t.episode),
        x_label: "decision step in the episode".into(),
        y_label: label.y_label(),
        series,
    }
}

/// Fig. 3-8: root Q (as the tree policy sees it: normalized where the row's run normalizes, see
/// [`RootQLabel`]) per action, with the band Q +- exploration term, over the steps of an early
/// and a later episode, one row per variant.
pub fn root_q_figure(
    env: &str,
    rows: &[(RootQLabel, RootQTrace, Option<RootQTrace>)],
    actions: &[String],
    stem: &Path,
) -> Result<Vec<PathBuf>> {
    let mut panels = vec![];
    for (label, early, later) in rows {
        panels.push(root_q_panel(label, early, actions));
        if let Some(l) = later {
            panels.push(root_q_panel(label, l, actions));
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
    /// x-axis label, with units.
    pub x_label: String,
    /// y-axis label, with units.
    pub y_label: String,
    /// `(min, max)` of x the grid spans.
    pub x_range: (f64, f64),
    /// `(min, max)` of y the grid spans.
    pub y_range: (f64, f64),
    /// Cells along x.
    pub nx: usize,
    /// Cells along y.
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

/// The network over a [`StateGrid`] at one weight snapshot; each vector holds one value per
/// [`StateGrid::points`] entry (`nx * ny`, `y` outer).
#[derive(Clone, Debug, Default)]
pub struct MapSnapshot {
    /// e.g. `after episode 50`.
    pub label: String,
    /// V(s) (predicted return).
    pub value: Vec<f64>,
    /// H(pi(.|s)) (nats).
    pub entropy: Vec<f64>,
    /// argmax_a pi(a|s), as the action index.
    pub argmax: Vec<f64>,
}

/// One row of the map figures: a run's snapshots (the columns), named by what the rows vary
/// (`n_MCTS = 16`; empty for a figure of one run).
#[derive(Clone, Copy, Debug)]
pub struct MapRow<'a> {
    /// The row's name (empty for a figure of one run).
    pub label: &'a str,
    /// `[columns]` the run's snapshots, one panel each.
    pub snaps: &'a [MapSnapshot],
}

/// `label: rest`, or `rest` alone for an empty label: a panel title.
fn panel_title(label: &str, rest: &str) -> String {
    if label.is_empty() {
        rest.to_string()
    } else {
        format!("{label}: {rest}")
    }
}

/// Figs. 4-6 to 4-8 for one run: [`map_rows_figures`] with one row.
pub fn map_figures(
    what: &str,
    grid: &StateGrid,
    snaps: &[MapSnapshot],
    actions: &[String],
    stem: &Path,
) -> Result<Vec<PathBuf>> {
    map_rows_figures(what, grid, &[MapRow { label: "", snaps }], actions, stem)
}

/// Figs. 4-6 to 4-8 and 4-12: the value, the policy entropy and the argmax action of the network
/// over the state grid ([`map_specs`]), as `<stem>-value`, `<stem>-entropy`, `<stem>-argmax`.
pub fn map_rows_figures(
    what: &str,
    grid: &StateGrid,
    rows: &[MapRow],
    actions: &[String],
    stem: &Path,
) -> Result<Vec<PathBuf>> {
    let base = file_name(stem);
    let mut files = vec![];
    for (suffix, fig) in map_specs(what, grid, rows, actions) {
        files.extend(plot::heatmap_figure(
            &fig,
            &stem.with_file_name(format!("{base}-{suffix}")),
        )?);
    }
    Ok(files)
}

/// The three map figures of [`map_rows_figures`], with the file suffix of each (`value`,
/// `entropy`, `argmax`): one row per run (e.g. per n_MCTS) and one column per snapshot (rows with
/// fewer snapshots padded with empty panels), so that each figure has one colour scale for all its
/// panels, every row and snapshot, shown once; the argmax legend names `actions`.
pub fn map_specs(
    what: &str,
    grid: &StateGrid,
    rows: &[MapRow],
    actions: &[String],
) -> [(&'static str, HeatmapFigure); 3] {
    let cols = rows.iter().map(|r| r.snaps.len()).max().unwrap_or(0).max(1);
    // Row-major, rows padded to `cols` with empty panels.
    let panels = |f: &dyn Fn(&MapSnapshot) -> &Vec<f64>| -> Vec<Heatmap> {
        rows.iter()
            .flat_map(|row| {
                (0..cols).map(move |c| match row.snaps.get(c) {
                    Some(s) => Heatmap {
                        title: panel_title(row.label, &s.label),
                        x_range: grid.x_range,
                        y_range: grid.y_range,
                        nx: grid.nx,
                        ny: grid.ny,
                        values: f(s).clone(),
                    },
                    None => Heatmap::default(),
                })
            })
            .collect()
    };
    let fig = |title: String, value_label: &str, panels, categories| HeatmapFigure {
        title,
        x_label: grid.x_label.clone(),
        y_label: grid.y_label.clone(),
        value_label: value_label.into(),
        panels,
        categories,
        cols,
    };
    [
        (
            "value",
            fig(
                format!("{what}: value head V(s) over the state space"),
                "V(s) (predicted return)",
                panels(&|s| &s.value),
                None,
            ),
        ),
        (
            "entropy",
            fig(
                format!("{what}: entropy of the policy head over the state space"),
                "H(pi(.|s)) (nats)",
                panels(&|s| &s.entropy),
                None,
            ),
        ),
        (
            "argmax",
            fig(
                format!("{what}: the policy head's most likely action"),
                "argmax_a pi(a|s)",
                panels(&|s| &s.argmax),
                Some(actions.to_vec()),
            ),
        ),
    ]
}

fn file_name(p: &Path) -> String {
    p.file_name()
        .map(|f| f.to_string_lossy().into_owned())
        .unwrap_or_default()
}

/// Visited states of the logged decisions of a run: `obs[i]` the 2-D observation of decision i.
#[derive(Clone, Debug, Default)]
pub struct Visited {
    /// `[decisions]` the 2-D observation of each decision.
    pub obs: Vec<[f64; 2]>,
    /// The search's action.
    pub action: Vec<u32>,
    /// The network's argmax differs from the search's action.
    pub disagree: Vec<bool>,
}

/// One panel of the visited-states figure: a run's visited states, named by what the panels vary
/// (`n_MCTS = 16`; empty for a figure of one run).
#[derive(Clone, Copy, Debug)]
pub struct VisitedRow<'a> {
    /// The panel's name (empty for a figure of one run).
    pub label: &'a str,
    /// The run's visited states.
    pub visited: &'a Visited,
}

/// Figs. 4-9 and 4-13 for one run: [`visited_rows_figure`] with one panel.
pub fn visited_figure(
    what: &str,
    grid: &StateGrid,
    visited: &Visited,
    actions: &[String],
    stem: &Path,
) -> Result<Vec<PathBuf>> {
    let rows = [VisitedRow { label: "", visited }];
    visited_rows_figure(what, grid, &rows, actions, stem)
}

/// Figs. 3-6, 4-9 and 4-13: the visited states of each run ([`visited_spec`]), as `stem`.
pub fn visited_rows_figure(
    what: &str,
    grid: &StateGrid,
    rows: &[VisitedRow],
    actions: &[String],
    stem: &Path,
) -> Result<Vec<PathBuf>> {
    plot::scatter_panels(&visited_spec(what, grid, rows, actions), stem)
}

/// The visited states coloured by the search's action, with the states where the network's argmax
/// differs from the search's choice marked by black crosses: one panel per run (e.g. per n_MCTS),
/// all on the grid's axes with one colour per action, and one legend that names `actions`.
pub fn visited_spec(
    what: &str,
    grid: &StateGrid,
    rows: &[VisitedRow],
    actions: &[String],
) -> ScatterPanels {
    let mut legend: Vec<LegendEntry> = actions
        .iter()
        .enumerate()
        .map(|(a, name)| LegendEntry {
            name: format!("search chose {name}"),
            marker: Marker::Circle,
            color: palette(a),
        })
        .collect();
    legend.push(LegendEntry {
        name: "network argmax differs from the search".into(),
        marker: Marker::Cross,
        color: (0, 0, 0),
    });
    ScatterPanels {
        title: format!("{what}: visited states coloured by the search's action"),
        panels: rows
            .iter()
            .map(|r| visited_panel(grid, r, actions.len()))
            .collect(),
        cols: rows.len().min(3),
        legend,
    }
}

/// One panel of [`visited_spec`]: the states by action (palette colour `a` for action a),
/// the disagreements as crosses, and in the title the decisions and the share of disagreements. At most about 30k points
/// (every k-th decision), for the SVG's size.
fn visited_panel(grid: &StateGrid, row: &VisitedRow, num_actions: usize) -> ScatterChart {
    let v = row.visited;
    let n = v.obs.len();
    let every = n.div_ceil(30_000).max(1);
    let mut series: Vec<PointSeries> = (0..num_actions)
        .map(|a| PointSeries {
            size: 2,
            color: Some(palette(a)),
            alpha: 0.45,
            ..PointSeries::default()
        })
        .collect();
    let mut cross = PointSeries {
        marker: Marker::Cross,
        size: 2,
        color: Some((0, 0, 0)),
        alpha: 0.5,
        ..PointSeries::default()
    };
    let mut disagreements = 0usize;
    for i in 0..n {
        let p = (v.obs[i][0], v.obs[i][1]);
        if v.disagree[i] {
            disagreements += 1;
            if i % every == 0 {
                cross.points.push(p);
            }
        }
        if i % every == 0
            && let Some(s) = series.get_mut(v.action[i] as usize)
        {
            s.points.push(p);
        }
    }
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
    let pct = if n > 0 {
        100.0 * disagreements as f64 / n as f64
    } else {
        0.0
    };
    ScatterChart {
        title: panel_title(
            row.label,
            &format!("{n} decisions, argmax differs at {pct:.1}%"),
        ),
        x_label: grid.x_label.clone(),
        y_label: grid.y_label.clone(),
        series,
        log2_x: false,
        log10_y: false,
    }
}
