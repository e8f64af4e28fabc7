//! The cost-model analysis of `grove reproduce` (chapter 4 under the thesis's kind of budget):
//! for every group with `ratios`, per variant, budget length and cost ratio c_train / c_sim,
//! the best fixed n_MCTS with the uncertainty of that choice, a test for an interior optimum
//! corrected for choosing the best interior arm, and adaptive n_MCTS against the best fixed arm
//! chosen the same way. Writes `costmodel.csv` and `figures/best-n-vs-ratio.png` and returns the
//! report's section.
//!
//! The statistics are `report::stats::{bootstrap_best, interior_iut, detectable_lead,
//! against_best}`; the interior tests and the adaptive comparisons of one group and variant are
//! Holm-corrected over its ratios and lengths. Everything here is secondary (exploratory): the
//! experiment's confirmatory questions are its `[[primary]]` tables (`super::primary`).

use super::reproduce::{Experiment, Group, arm_name};
use super::{Sims, Variant};
use crate::error::Result;
use crate::report::{self, plot, stats};
use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::path::Path;

/// One row of `costmodel.csv`: a (group, variant, length, ratio) and its verdicts.
#[derive(Clone, Debug)]
struct Row {
    group: String,
    env: String,
    variant: Variant,
    /// Share of the cost X (1 = the whole budget).
    length: f64,
    /// c_train / c_sim.
    ratio: f64,
    /// The fixed n_MCTS grid, ascending, and each arm's mean score and seeds.
    grid: Vec<(u32, f64, usize)>,
    /// The best n by mean, the 95% interval of the best n over resamples (2.5% and 97.5%
    /// quantiles along the grid) and the share of resamples that pick it.
    best: u32,
    best_lo: u32,
    best_hi: u32,
    best_share: f64,
    /// Interior optimum ([`stats::interior_iut`]): the lead min(m - m_first, m - m_last) of the
    /// interior arm tested, that arm, the test's p (Bonferroni over the interior arms) and its
    /// Holm adjustment over the ratios.
    t: f64,
    t_n: u32,
    p: f64,
    p_holm: f64,
    /// The lead over both ends of the tested arm that the test would detect with 80% power at
    /// 0.05 (before Holm), by simulation from the arms' spreads and seeds.
    lead80: f64,
    /// Adaptive arms against the best fixed arm.
    adaptive: Vec<Adaptive>,
    /// Arms (n or adaptive) where fewer than 8 of 10 seeds (80%) had levelled off: (sims,
    /// levelled, seeds).
    unsettled: Vec<(Sims, usize, usize)>,
    /// Paired by seed (a secondary view: the cells of one seed share the network's
    /// initialization and the environments' seeds): the best n against the first and the last
    /// n, (other n, mean difference, paired t p, pairs).
    paired: Vec<(u32, f64, f64, usize)>,
}

/// An adaptive arm against the best fixed arm of its row.
#[derive(Clone, Copy, Debug)]
struct Adaptive {
    sims: Sims,
    /// Its mean minus the best fixed arm's, and the 95% bootstrap interval.
    effect: f64,
    ci: (f64, f64),
    /// The bootstrap p, and its Holm adjustment over the group's ratios (and lengths).
    p: f64,
    p_holm: f64,
}

/// The arms of group `g`, variant `v`, under cost-model suffix `suffix`: fixed ones by n
/// ascending, and the adaptive ones.
type ArmScores<'a> = (Vec<(u32, &'a [f64])>, Vec<(Sims, &'a [f64])>);

fn arms_of<'a>(
    g: &Group,
    v: Variant,
    suffix: &str,
    scores: &'a BTreeMap<String, Vec<f64>>,
) -> ArmScores<'a> {
    let mut fixed = vec![];
    let mut adaptive = vec![];
    for s in &g.sims {
        let Ok(sims) = s.parse::<Sims>() else {
            continue;
        };
        let key = arm_name(&g.name, v, sims, Some(suffix));
        let Some(x) = scores.get(&key).filter(|x| x.len() >= 2) else {
            continue;
        };
        match sims.fixed() {
            Some(n) => fixed.push((n, x.as_slice())),
            None => adaptive.push((sims, x.as_slice())),
        }
    }
    fixed.sort_by_key(|&(n, _)| n);
    (fixed, adaptive)
}

/// Writes `costmodel.csv` and the best-n figure under `out` from the arms' scores (`arm key ->
/// scores per seed`, with the seed of each score in `seeds`) and how many of each arm's seeds had
/// levelled off (`levelled`, same keys),
/// and returns the report's section; empty when no group has ratios.
pub fn section(
    e: &Experiment,
    scores: &BTreeMap<String, Vec<f64>>,
    seeds: &BTreeMap<String, Vec<u64>>,
    levelled: &BTreeMap<String, usize>,
    out: &Path,
) -> Result<String> {
    let mut rows: Vec<Row> = vec![];
    let seed = 0xc057_u64;
    for g in &e.groups {
        let Ok(models) = g.cost_models() else {
            continue;
        };
        for &v in &g.variants {
            let first = rows.len();
            for (suffix, length, ratio) in &models {
                let (fixed, adaptive) = arms_of(g, v, suffix, scores);
                if fixed.is_empty() {
                    continue;
                }
                let unsettled = fixed
                    .iter()
                    .map(|&(n, x)| (Sims::Fixed(n), x.len()))
                    .chain(adaptive.iter().map(|&(s, x)| (s, x.len())))
                    .filter_map(|(sims, seeds)| {
                        let key = arm_name(&g.name, v, sims, Some(suffix));
                        let done = levelled.get(&key).copied().unwrap_or(0);
                        (done * 10 < seeds * 8).then_some((sims, done, seeds))
                    })
                    .collect();
                let lists: Vec<&[f64]> = fixed.iter().map(|&(_, x)| x).collect();
                let Some((best, picks)) = stats::bootstrap_best(&lists, e.resamples, seed) else {
                    continue;
                };
                let mut sorted = picks.clone();
                sorted.sort_unstable();
                let q = |p: f64| sorted[((sorted.len() - 1) as f64 * p).round() as usize];
                let share =
                    picks.iter().filter(|&&k| k == best).count() as f64 / picks.len() as f64;
                let iut = stats::interior_iut(&lists);
                let (t, t_arm, p) = iut.map_or((f64::NAN, 0, f64::NAN), |t| (t.lead, t.arm, t.p));
                let lead80 = match iut {
                    Some(t) => {
                        let sds: Vec<f64> = lists.iter().map(|x| stats::sd(x)).collect();
                        let ns: Vec<usize> = lists.iter().map(|x| x.len()).collect();
                        stats::detectable_lead(&sds, &ns, t.arm, 0.05, 0.8, POWER_SIMS, seed)
                    }
                    None => f64::NAN,
                };
                let key = |n: u32| arm_name(&g.name, v, Sims::Fixed(n), Some(suffix));
                let by_seed = |n: u32| -> BTreeMap<u64, f64> {
                    let ks = seeds.get(&key(n)).cloned().unwrap_or_default();
                    let xs = scores.get(&key(n)).cloned().unwrap_or_default();
                    ks.into_iter().zip(xs).collect()
                };
                let best_n = fixed[best].0;
                let best_scores = by_seed(best_n);
                let paired = [fixed[0].0, fixed[fixed.len() - 1].0]
                    .into_iter()
                    .filter(|&n| n != best_n)
                    .map(|n| {
                        let other = by_seed(n);
                        let pairs: Vec<(f64, f64)> = best_scores
                            .iter()
                            .filter_map(|(s, &x)| other.get(s).map(|&y| (x, y)))
                            .collect();
                        let (d, p) = stats::paired_t(&pairs);
                        (n, d, p, pairs.len())
                    })
                    .collect();
                rows.push(Row {
                    group: g.name.clone(),
                    env: g.env.clone(),
                    variant: v,
                    length: *length,
                    ratio: *ratio,
                    grid: fixed
                        .iter()
                        .map(|&(n, x)| (n, stats::mean(x), x.len()))
                        .collect(),
                    best: fixed[best].0,
                    best_lo: fixed[q(0.025)].0,
                    best_hi: fixed[q(0.975)].0,
                    best_share: share,
                    t,
                    t_n: fixed.get(t_arm).map_or(0, |f| f.0),
                    p,
                    p_holm: f64::NAN,
                    lead80,
                    adaptive: adaptive
                        .iter()
                        .filter_map(|&(s, x)| {
                            stats::against_best(x, &lists, e.resamples, seed).map(
                                |(effect, ci, p)| Adaptive {
                                    sims: s,
                                    effect,
                                    ci,
                                    p,
                                    p_holm: f64::NAN,
                                },
                            )
                        })
                        .collect(),
                    unsettled,
                    paired,
                });
            }
            // Holm over the ratios (and lengths) of this group and variant.
            let idx: Vec<usize> = (first..rows.len())
                .filter(|&i| rows[i].p.is_finite())
                .collect();
            let adj = stats::holm(&idx.iter().map(|&i| rows[i].p).collect::<Vec<_>>());
            for (&i, p) in idx.iter().zip(adj) {
                rows[i].p_holm = p;
            }
            // Adaptive against the best fixed arm: Holm over the ratios, per adaptive arm.
            let kinds: Vec<Sims> = rows[first..]
                .iter()
                .flat_map(|r| r.adaptive.iter().map(|a| a.sims))
                .fold(vec![], |mut v, s| {
                    if !v.contains(&s) {
                        v.push(s);
                    }
                    v
                });
            for kind in kinds {
                let at: Vec<(usize, usize)> = (first..rows.len())
                    .flat_map(|i| {
                        let r = &rows[i];
                        r.adaptive
                            .iter()
                            .position(|a| a.sims == kind && a.p.is_finite())
                            .map(|j| (i, j))
                    })
                    .collect();
                let ps: Vec<f64> = at.iter().map(|&(i, j)| rows[i].adaptive[j].p).collect();
                for (&(i, j), p) in at.iter().zip(stats::holm(&ps)) {
                    rows[i].adaptive[j].p_holm = p;
                }
            }
        }
    }
    if rows.is_empty() {
        return Ok(String::new());
    }
    write_csv(&rows, out)?;
    figure(&rows, out)?;
    Ok(render(&rows))
}

/// Simulated experiments per power evaluation (a row's detectable lead takes about ten).
const POWER_SIMS: usize = 1000;

/// The interior-optimum verdict of a row, at alpha 0.05 after Holm; a verdict that does not
/// decide says how large an interior lead the data cannot exclude.
fn verdict(r: &Row) -> String {
    let first = r.grid.first().map_or(0, |g| g.0);
    let last = r.grid.last().map_or(0, |g| g.0);
    let (lo, hi) = r
        .grid
        .iter()
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), g| {
            (lo.min(g.1), hi.max(g.1))
        });
    if hi - lo < 1e-9 {
        return "every n scored the same (no best n)".into();
    }
    if !r.p_holm.is_finite() {
        return "not tested (fewer than 3 arms)".into();
    }
    let power = if r.lead80.is_finite() {
        format!(
            "; an interior lead smaller than {:.1} is not excluded (80% power)",
            r.lead80
        )
    } else {
        String::new()
    };
    if r.p_holm < 0.05 {
        format!(
            "interior optimum (n = {} beats n = {first} and n = {last})",
            r.t_n
        )
    } else if r.best == first || r.best == last {
        format!("not decided (best at the edge, n = {}{power})", r.best)
    } else {
        format!(
            "not decided (best n = {}, not shown to beat both ends{power})",
            r.best
        )
    }
}

fn write_csv(rows: &[Row], out: &Path) -> Result<()> {
    let mut csv = String::from(
        "group,env,variant,length,ratio,grid,best_n,best_n_lo95,best_n_hi95,best_share,interior_lead,interior_n,interior_p,interior_p_holm,interior_lead80,verdict,adaptive,unsettled\n",
    );
    for r in rows {
        let grid: Vec<String> = r
            .grid
            .iter()
            .map(|(n, m, k)| format!("{n}:{m:.3}:{k}"))
            .collect();
        let adaptive: Vec<String> = r
            .adaptive
            .iter()
            .map(|a| {
                let (s, eff, (lo, hi), p, ph) = (a.sims, a.effect, a.ci, a.p, a.p_holm);
                format!("{s}:{eff:.3}:[{lo:.3};{hi:.3}]:p={p:.3}:holm={ph:.3}")
            })
            .collect();
        let _ = writeln!(
            csv,
            "{},{},{},{},{},{},{},{},{},{:.3},{:.4},{},{:.4},{:.4},{:.2},\"{}\",{},{}",
            r.group,
            r.env,
            r.variant,
            r.length,
            r.ratio,
            grid.join(" "),
            r.best,
            r.best_lo,
            r.best_hi,
            r.best_share,
            r.t,
            r.t_n,
            r.p,
            r.p_holm,
            r.lead80,
            verdict(r),
            adaptive.join(" "),
            unsettled_text(r, " ")
        );
    }
    report::write_atomic(&out.join("costmodel.csv"), csv.as_bytes())
}

/// `figures/best-n-vs-ratio.png`: per environment (and variant, whole budget), the best fixed
/// n_MCTS against the cost ratio, with the 95% interval of the choice as error bars.
fn figure(rows: &[Row], out: &Path) -> Result<()> {
    let dir = out.join("figures");
    report::create_dir(&dir)?;
    let mut series: BTreeMap<String, plot::PointSeries> = BTreeMap::new();
    // One series per group and variant with a grid (at least 3 fixed n), whole budgets only.
    let labels: Vec<String> = rows
        .iter()
        .map(|r| format!("{} ({}, {})", r.env, r.group, r.variant))
        .collect();
    let mut names: Vec<&String> = labels.iter().collect();
    names.dedup();
    let drawn = |r: &Row| {
        let spread = r.grid.iter().map(|g| g.1).fold(f64::NEG_INFINITY, f64::max)
            - r.grid.iter().map(|g| g.1).fold(f64::INFINITY, f64::min);
        // A ratio at which every n scored the same has no best n to draw.
        r.length == 1.0 && r.grid.len() >= 3 && spread > 1e-9
    };
    for (r, label) in rows.iter().zip(&labels).filter(|(r, _)| drawn(r)) {
        // Nudge each series sideways so that equal points stay visible.
        let k = names.iter().position(|n| *n == label).unwrap_or(0) as f64;
        let x = r.ratio.log10() + 0.03 * (k - 1.5);
        let s = series
            .entry(label.clone())
            .or_insert_with(|| plot::PointSeries {
                name: label.clone(),
                line: true,
                size: 5,
                alpha: 1.0,
                ..Default::default()
            });
        s.points.push((x, (r.best as f64).log2()));
        s.errors
            .push((x, (r.best_lo as f64).log2(), (r.best_hi as f64).log2()));
    }
    plot::scatter_chart(
        &plot::ScatterChart {
            title: "Best n_MCTS under a cost budget, against what a training step costs".into(),
            x_label: "log10 (c_train / c_sim): a training step's price in simulations".into(),
            y_label: "best fixed n_MCTS (log2; bars: 95% bootstrap interval of the choice)".into(),
            series: series.into_values().collect(),
            log2_x: false,
            log10_y: false,
        },
        &dir.join("best-n-vs-ratio"),
    )?;
    Ok(())
}

/// The arms that had not levelled off, `n: levelled/seeds` joined by `sep`.
fn unsettled_text(r: &Row, sep: &str) -> String {
    let v: Vec<String> = r
        .unsettled
        .iter()
        .map(|(s, k, n)| format!("{s}: {k}/{n}"))
        .collect();
    v.join(sep)
}

/// `vs n: +d (p = .., k pairs)` for each paired comparison of the best n.
fn paired_text(r: &Row) -> String {
    let v: Vec<String> = r
        .paired
        .iter()
        .map(|(n, d, p, k)| format!("vs {n}: {d:+.1} (p = {p:.3}, {k} pairs)"))
        .collect();
    if v.is_empty() {
        "-".into()
    } else {
        v.join("; ")
    }
}

fn render(rows: &[Row]) -> String {
    let mut md = String::from(
        "\n## Chapter 4 under a cost model (budget kind: cost model; secondary, exploratory)\n\n\
         Every cell ran under a cost budget (prices per simulation, training step and real \
         environment step); each ratio c_train / c_sim below is the same run cut where that cost \
         model's budget would have stopped it (`sweep::load::truncate`). These rows are \
         exploratory: the cuts of one group are the same runs, and the confirmatory questions \
         are the primary ones above. Best n: the fixed n_MCTS \
         of highest mean score; its interval is the 2.5% and 97.5% quantiles of the best n over \
         bootstrap resamples of the seeds, and \"share\" the resamples that pick it. Interior \
         optimum: the intersection-union test (`stats::interior_iut`): an interior n beats each \
         end by a one-sided Welch test, p the larger of the two, Bonferroni over the interior \
         arms for choosing n; \"lead\" is that n's min(mean_n - mean_first, mean_n - mean_last); \
         Holm over the ratios; \"lead80\" the lead over both ends the test detects with 80% \
         power at 0.05 before Holm (simulated from the arms' spreads and seeds). Adaptive \
         n_MCTS: its mean minus the best fixed arm's, the choice made inside every resample, \
         Holm over the ratios. \
         Paired by seed, a secondary view: the best n against each end, over the seeds both \
         finished (cells of one seed share the network's initialization and the environments' \
         seeds), paired t test, uncorrected. Not levelled: the arms where fewer than 8 of 10 \
         seeds had levelled off (their last 15% of \
         the budget not above the 15% before it by more than 5% of the run's range), with the \
         count.\n\n\
         | group | variant | budget | c_train/c_sim | mean score by n | best n [95%] (share) | interior lead (n) | p (Holm) | lead80 | verdict | adaptive - best fixed (Holm) | not levelled | paired by seed: best - other |\n\
         |---|---|---|---|---|---|---|---|---|---|---|---|---|\n",
    );
    for r in rows {
        let grid: Vec<String> = r
            .grid
            .iter()
            .map(|(n, m, _)| format!("{n}: {m:.1}"))
            .collect();
        let adaptive: Vec<String> = r
            .adaptive
            .iter()
            .map(|a| {
                let (s, eff, (lo, hi), p, ph) = (a.sims, a.effect, a.ci, a.p, a.p_holm);
                format!("{s}: {eff:+.1} [{lo:.1}, {hi:.1}], p = {p:.3} ({ph:.3})")
            })
            .collect();
        let _ = writeln!(
            md,
            "| {} | {} | {} | {} | {} | {} [{}, {}] ({:.0}%) | {:.1} ({}) | {:.4} ({:.4}) | {:.1} | {} | {} | {} | {} |",
            r.group,
            r.variant,
            if r.length == 1.0 {
                "whole".to_string()
            } else {
                format!("{:.0}%", 100.0 * r.length)
            },
            r.ratio,
            grid.join("; "),
            r.best,
            r.best_lo,
            r.best_hi,
            100.0 * r.best_share,
            r.t,
            r.t_n,
            r.p,
            r.p_holm,
            r.lead80,
            verdict(r),
            if adaptive.is_empty() {
                "-".to_string()
            } else {
                adaptive.join("; ")
            },
            match unsettled_text(r, "; ") {
                t if t.is_empty() => "-".to_string(),
                t => t,
            },
            paired_text(r)
        );
    }
    md.push_str("\nFigure: `figures/best-n-vs-ratio.png`; table: `costmodel.csv`.\n");
    md
}
