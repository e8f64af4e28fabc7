//! `grove sweep merge DIR`: one row per finished cell in `results.csv`, the figures, and
//! `report.md` (the command, the machine, the figures, and n_MCTS -> final return).

use super::{Sims, load};
use crate::error::Result;
use crate::report::{self, stats};
use crate::sweep::figures::{self, EpisodePoint};
use std::collections::{BTreeMap, BTreeSet};
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

/// Columns of `results.csv`.
pub const RESULT_COLUMNS: &[&str] = &[
    "env",
    "variant",
    "sims",
    "seed",
    "episodes",
    "env_steps",
    "simulations",
    "elapsed_s",
    "sims_per_decision",
    "final_return",
    "best_mean20",
    "mean_last20",
    "cell",
    "search_share",
];

/// One finished cell (a row of `results.csv`).
#[derive(Clone, Debug, PartialEq)]
pub struct CellResult {
    /// Environment family (`cartpole`).
    pub env: String,
    /// The tree-policy variant's name.
    pub variant: String,
    /// The fixed n_MCTS, `n_mcts.fixed()`; `None` for both adaptive settings (kept for callers
    /// that only tell fixed from adaptive).
    pub sims: Option<u32>,
    /// The n_MCTS setting: fixed, `adaptive` (4-1 with the adaptive temperature 4-2) or
    /// `adaptive-n` (4-1 alone); the `sims` column of `results.csv`.
    pub n_mcts: Sims,
    /// The run's seed.
    pub seed: u64,
    /// Episodes finished.
    pub episodes: u64,
    /// Real environment steps taken.
    pub env_steps: u64,
    /// Simulations searched, over all trees.
    pub simulations: u64,
    /// Seconds the run took.
    pub elapsed_s: f64,
    /// Simulations per decision actually searched (total simulations / decisions).
    pub sims_per_decision: f64,
    /// Mean return over the last 15% of the budget.
    pub final_return: f64,
    /// The best mean of 20 consecutive returns (raw rewards, from `episodes.csv`; the summary's
    /// value where the file has no episodes).
    pub best_mean20: f64,
    /// The mean of the last 20 returns (raw rewards, from `episodes.csv`; the summary's value where
    /// the file has no episodes).
    pub mean_last20: f64,
    /// The cell's folder name.
    pub cell: String,
    /// The share of the cell's wall-clock spent searching (`summary.json`; NaN for runs written
    /// before grove recorded it): near 1 is the thesis's search-dominated regime.
    pub search_share: f64,
}

impl CellResult {
    fn fields(&self) -> Vec<String> {
        vec![
            self.env.clone(),
            self.variant.clone(),
            self.n_mcts.to_string(),
            self.seed.to_string(),
            self.episodes.to_string(),
            self.env_steps.to_string(),
            self.simulations.to_string(),
            format!("{:.3}", self.elapsed_s),
            format!("{:.3}", self.sims_per_decision),
            format!("{:.4}", self.final_return),
            format!("{:.4}", self.best_mean20),
            format!("{:.4}", self.mean_last20),
            self.cell.clone(),
            format!("{:.3}", self.search_share),
        ]
    }
}

/// What [`merge`] found and wrote.
#[derive(Clone, Debug, Default)]
pub struct Merged {
    /// One row per finished cell, sorted by environment, variant, n_MCTS and seed.
    pub results: Vec<CellResult>,
    /// Cells of the sweep's grid (from `sweep.toml`) without a finished folder.
    pub missing: Vec<String>,
    /// The figures drawn (PNG and SVG).
    pub figures: Vec<PathBuf>,
    /// The path of `results.csv`.
    pub results_csv: PathBuf,
    /// The path of `report.md`.
    pub report_md: PathBuf,
}

/// The best mean return of `k` consecutive episodes (all of them if fewer; `None` for none).
fn best_window_mean(eps: &[EpisodePoint], k: usize) -> Option<f64> {
    let k = k.min(eps.len()).max(1);
    eps.windows(k)
        .map(|w| w.iter().map(|e| e.ret).sum::<f64>() / k as f64)
        .reduce(f64::max)
}

/// Collects the finished cells of the sweep in `dir` into `results.csv`, draws the figures and
/// writes `report.md`; every file is written atomically (figures are redrawn in place).
pub fn merge(dir: &Path) -> Result<Merged> {
    let mut results = vec![];
    for d in load::run_dirs(dir)? {
        if !super::is_finished(&d) {
            continue;
        }
        let (_, rec) = load::load_run(&d)?;
        let Some(s) = load::read_summary(&d)? else {
            continue;
        };
        results.push(CellResult {
            env: rec.env.clone(),
            variant: rec.variant.clone(),
            sims: rec.sims.fixed(),
            n_mcts: rec.sims,
            seed: rec.seed,
            episodes: s.episodes,
            env_steps: s.env_steps,
            simulations: s.simulations,
            elapsed_s: s.elapsed_s,
            sims_per_decision: rec.sims_per_decision,
            final_return: rec.final_return,
            // From the raw returns of `episodes.csv` (the summary's are in training rewards).
            best_mean20: best_window_mean(&rec.episodes, 20).unwrap_or(s.best_mean20),
            mean_last20: if rec.episodes.is_empty() {
                s.mean_last20
            } else {
                let rets: Vec<f64> = rec.episodes.iter().map(|e| e.ret).collect();
                crate::train::mean_last(&rets, 20)
            },
            cell: d
                .file_name()
                .map(|f| f.to_string_lossy().into_owned())
                .unwrap_or_default(),
            search_share: if s.time.search_s > 0.0 {
                s.search_share
            } else {
                f64::NAN
            },
        });
    }
    results.sort_by(|a, b| {
        (&a.env, &a.variant, a.n_mcts, a.seed).cmp(&(&b.env, &b.variant, b.n_mcts, b.seed))
    });
    let mut csv = RESULT_COLUMNS.join(",");
    csv.push('\n');
    for r in &results {
        csv.push_str(&r.fields().join(","));
        csv.push('\n');
    }
    let results_csv = dir.join("results.csv");
    report::write_atomic(&results_csv, csv.as_bytes())?;
    let spec = super::read_spec(dir)?;
    let missing = match &spec {
        Some(spec) => spec
            .cells()?
            .iter()
            .filter(|c| !super::is_finished(&super::cell_dir(dir, c)))
            .map(|c| c.name())
            .collect(),
        None => vec![],
    };
    let figures = super::plot(dir)?;
    let command = spec.as_ref().map(|s| s.command.clone()).unwrap_or_default();
    let report_md = write_report(dir, &command, &results, &missing, &figures)?;
    Ok(Merged {
        results,
        missing,
        figures,
        results_csv,
        report_md,
    })
}

/// Writes `dir/report.md`: the command, the machine, a table per environment of n_MCTS -> final
/// return (mean +- std over seeds) per variant with the best row marked, and the figures.
pub fn write_report(
    dir: &Path,
    command: &str,
    results: &[CellResult],
    missing: &[String],
    figures: &[PathBuf],
) -> Result<PathBuf> {
    let mut md = String::new();
    let name = dir.file_name().map_or(dir.display().to_string(), |f| {
        f.to_string_lossy().into_owned()
    });
    let _ = writeln!(md, "# Sweep `{name}`\n");
    if !command.is_empty() {
        let _ = writeln!(md, "Command:\n\n```sh\n{command}\n```\n");
    }
    let _ = writeln!(md, "Machine: {}.\n", report::machine());
    let budgets: Vec<String> = {
        let mut b: Vec<String> = load::run_dirs(dir)
            .unwrap_or_default()
            .iter()
            .filter_map(|d| crate::train::TrainConfig::read_run(d).ok())
            .map(|c| c.budget.to_string())
            .collect();
        b.sort();
        b.dedup();
        b
    };
    let _ = writeln!(
        md,
        "Cells finished: {}{}. Budget per cell: {}. Final return = mean episode return over the last {:.0}% of the budget (by wall-clock time for time budgets, by simulations for simulation budgets); `results.csv` has one row per cell.\n",
        results.len(),
        if missing.is_empty() {
            String::new()
        } else {
            format!(" ({} not finished: {})", missing.len(), missing.join(", "))
        },
        if budgets.is_empty() {
            "-".into()
        } else {
            budgets.join(", ")
        },
        100.0 * load::FINAL_SHARE
    );
    let _ = writeln!(
        md,
        "Lines in the figures are means over seeds; their shaded bands and error bars, and the tables' interval column, are {:.0}% percentile-bootstrap intervals of the mean across seeds ({} resamples, fixed seed); a single seed has none. `adaptive` cells adapt n_MCTS (4-1) and the policy-target temperature (4-2), `adaptive-n` cells n_MCTS alone (4-1).\n",
        100.0 * figures::CI_LEVEL,
        figures::CI_RESAMPLES
    );
    let mut by_env: BTreeMap<&str, Vec<&CellResult>> = BTreeMap::new();
    for r in results {
        by_env.entry(&r.env).or_default().push(r);
    }
    for (env, rows) in &by_env {
        md.push_str(&final_return_table(env, rows));
    }
    md.push_str(&figures_section(dir, results, figures));
    let path = dir.join("report.md");
    report::write_atomic(&path, md.as_bytes())?;
    Ok(path)
}

/// The `n_MCTS` column of the report: `16`, `adaptive (4-1, 4-2)`, `adaptive-n (4-1)`.
fn sims_cell(sims: Sims) -> String {
    match sims {
        Sims::Fixed(n) => n.to_string(),
        Sims::Adaptive => "adaptive (4-1, 4-2)".into(),
        Sims::AdaptiveN => "adaptive-n (4-1)".into(),
    }
}

/// One environment's table: per (variant, n_MCTS setting), the final return over seeds (mean ±
/// sample std, and its 95% bootstrap interval) with the best mean marked, and the means of the
/// other columns.
fn final_return_table(env: &str, rows: &[&CellResult]) -> String {
    let mut md = String::new();
    let _ = writeln!(md, "## {env}: n_MCTS -> final return\n");
    let _ = writeln!(
        md,
        "| variant | n_MCTS | seeds | final return (mean ± std over seeds) | 95% CI of the mean | best mean of 20 (mean) | simulations per decision | episodes (mean) | time searching (mean) |"
    );
    let _ = writeln!(
        md,
        "| --- | --- | --- | --- | --- | --- | --- | --- | --- |"
    );
    let mut groups: BTreeMap<(&str, Sims), Vec<&CellResult>> = BTreeMap::new();
    for r in rows {
        groups
            .entry((r.variant.as_str(), r.n_mcts))
            .or_default()
            .push(r);
    }
    let finals: Vec<Vec<f64>> = groups
        .values()
        .map(|v| v.iter().map(|r| r.final_return).collect())
        .collect();
    let means: Vec<f64> = finals.iter().map(|f| stats::mean(f)).collect();
    let best = means
        .iter()
        .enumerate()
        .filter(|m| m.1.is_finite())
        .max_by(|a, b| a.1.total_cmp(b.1))
        .map(|(i, _)| i);
    for (i, (((variant, sims), v), fr)) in groups.iter().zip(&finals).enumerate() {
        let mean_of = |f: &dyn Fn(&CellResult) -> f64| {
            stats::mean(&v.iter().map(|r| f(r)).collect::<Vec<f64>>())
        };
        let m = means[i];
        let (cell, ci) = if fr.len() > 1 {
            let (lo, hi) = figures::seed_ci(fr);
            (
                format!("{m:.2} ± {:.2}", stats::sd(fr)),
                format!("[{lo:.2}, {hi:.2}]"),
            )
        } else {
            (format!("{m:.2}"), "-".into())
        };
        let (cell, mark) = if Some(i) == best {
            (format!("**{cell}**"), " ← best")
        } else {
            (cell, "")
        };
        let _ = writeln!(
            md,
            "| {variant} | {} | {} | {cell}{mark} | {ci} | {:.2} | {:.1} | {:.1} | {:.0}% |",
            sims_cell(*sims),
            v.len(),
            mean_of(&|r| r.best_mean20),
            mean_of(&|r| r.sims_per_decision),
            mean_of(&|r| r.episodes as f64),
            100.0 * mean_of(&|r| r.search_share),
        );
    }
    md.push('\n');
    md
}

/// The report's figure section: each PNG under a heading that says what it shows and which
/// thesis figure it reproduces.
fn figures_section(dir: &Path, results: &[CellResult], figures: &[PathBuf]) -> String {
    let mut md = String::new();
    let pngs: Vec<&PathBuf> = figures
        .iter()
        .filter(|p| p.extension().is_some_and(|e| e == "png"))
        .collect();
    if pngs.is_empty() {
        return md;
    }
    let _ = writeln!(md, "## Figures\n");
    let _ = writeln!(
        md,
        "Every figure is also in `figures/` as SVG. Redraw them with `grove plot {}`.\n",
        dir.display()
    );
    for p in pngs {
        let rel = p.strip_prefix(dir).unwrap_or(p);
        let rel = rel.to_string_lossy().replace('\\', "/");
        let stem = p
            .file_stem()
            .map(|s| s.to_string_lossy().into_owned())
            .unwrap_or_default();
        let heading = match describe_figure(&stem, results) {
            Some(d) => format!("{stem}: {d}"),
            None => stem.clone(),
        };
        let _ = writeln!(md, "### {heading}\n\n![{stem}]({rel})\n");
    }
    md
}

/// What the figure file `stem` shows and the thesis figure(s) it reproduces (docs/sweep.md's
/// figure table), from the stem's environment, variant and kind and from which n_MCTS settings
/// `results` has for that variant; `None` for a stem no figure function writes.
fn describe_figure(stem: &str, results: &[CellResult]) -> Option<String> {
    let (env, rest) = stem.split_once('-').unwrap_or((stem, ""));
    let cells = |variant: &str, pick: fn(Sims) -> bool| {
        results
            .iter()
            .any(|r| r.env == env && figures::slug(&r.variant) == variant && pick(r.n_mcts))
    };
    let fixed = |v: &str| cells(v, |s| s.fixed().is_some());
    let adaptive = |v: &str| cells(v, |s| s.fixed().is_none());
    let variant_of = |suffix: &str| rest.strip_suffix(suffix).unwrap_or(rest).to_string();
    let tree_sizes: BTreeSet<u32> = results
        .iter()
        .filter(|r| r.env == env)
        .filter_map(|r| r.n_mcts.fixed())
        .collect();
    let described = if rest == "final-return" && tree_sizes.len() > 1 {
        "final return against n_MCTS (Fig. 4-3)".to_string()
    } else if rest == "final-return" {
        "final return per variant at one n_MCTS (Fig. 4-3's measure; the thesis has no such figure)"
            .to_string()
    } else if rest == "root-q" {
        format!(
            "root Q with its exploration bound ({})",
            on_env(env, "cartpole", "Fig. 3-8")
        )
    } else if rest.starts_with("variants-") {
        "return over time by tree-policy variant (the return panels of Figs. 3-2 to 3-7, side by side)".into()
    } else if let Some(kind) = ["-map-value", "-map-entropy", "-map-argmax"]
        .into_iter()
        .find(|k| rest.ends_with(k))
    {
        let v = variant_of(kind);
        let what = match kind {
            "-map-value" => "value map V(s) over training, one row per n_MCTS",
            "-map-entropy" => "policy-entropy map H(pi(.|s)) over training, one row per n_MCTS",
            _ => "argmax-action map over training, one row per n_MCTS",
        };
        format!(
            "{what} ({})",
            map_figures(env, &v, kind == "-map-argmax", fixed(&v), adaptive(&v))
        )
    } else if rest.ends_with("-visited") {
        let v = variant_of("-visited");
        format!(
            "visited states and search/network disagreements, one panel per n_MCTS ({})",
            visited_figures(env, &v)
        )
    } else if rest.ends_with("-adaptive") {
        "root-return variance, baseline and n_adt (Fig. 4-10)".into()
    } else if let Some((kind, panel, ch4)) = [
        ("-return", "return", "Fig. 4-2"),
        ("-entropy", "entropy", "Fig. 4-4"),
        ("-loss", "loss", "Fig. 4-5"),
    ]
    .into_iter()
    .find(|k| rest.ends_with(k.0))
    {
        let v = variant_of(kind);
        let what = match panel {
            "return" => "return over time per n_MCTS",
            "entropy" => "decision entropy over time",
            _ => "training loss over time",
        };
        let thesis = match chapter3_figure(env, &v, panel) {
            Some(f) => f,
            None if panel == "return" && adaptive(&v) => {
                format!("{ch4}; fixed against adaptive n_MCTS: Fig. 4-11")
            }
            None => ch4.to_string(),
        };
        format!("{what} ({thesis})")
    } else {
        return None;
    };
    Some(described)
}

/// `figure` when `env` is the environment the thesis shows it for, else `as figure, which shows
/// <that environment>`.
fn on_env(env: &str, thesis_env: &str, figure: &str) -> String {
    if env == thesis_env {
        figure.to_string()
    } else {
        format!("as {figure}, which shows {thesis_env}")
    }
}

/// Whether `variant` is one of the chapter-3 modifications (Figs. 3-2 to 3-7).
fn is_chapter3(variant: &str) -> bool {
    [
        "original",
        "no-bias",
        "parent-init",
        "reward-norm",
        "adaptive-norm",
    ]
    .contains(&variant)
}

/// The chapter-3 figure whose `panel` (return, entropy, loss) a chapter-3 variant's over-time
/// figure reproduces: Figs. 3-2 (original), 3-3 (no-bias), 3-4 (parent-init), 3-5 (reward-norm)
/// and 3-7 (adaptive-norm) show cartpole, Fig. 3-6 the returns of reward-norm on mountain car.
/// `None` for other variants (the chapter-4 figures).
fn chapter3_figure(env: &str, variant: &str, panel: &str) -> Option<String> {
    let fig = match variant {
        "original" => "Fig. 3-2",
        "no-bias" => "Fig. 3-3",
        "parent-init" => "Fig. 3-4",
        "reward-norm" if env == "mountaincar" && panel == "return" => {
            return Some("Fig. 3-6".into());
        }
        "reward-norm" => "Fig. 3-5",
        "adaptive-norm" => "Fig. 3-7",
        _ => return None,
    };
    Some(on_env(env, "cartpole", &format!("{fig}, {panel} panel")))
}

/// The thesis figures a variant's state-space maps reproduce (the thesis maps chapter-4 runs on
/// racecar and mountain car only): fixed-n_MCTS rows over training are Fig. 4-7 (racecar) and
/// Fig. 4-8 (mountain car; value and entropy only), their last column (the final network) Fig. 4-6
/// (racecar); adaptive rows Fig. 4-12.
fn map_figures(env: &str, variant: &str, argmax: bool, fixed: bool, adaptive: bool) -> String {
    let mut refs = vec![];
    if !is_chapter3(variant) {
        match (env, argmax, fixed) {
            ("racecar", false, true) => refs.push("Fig. 4-7; last column: Fig. 4-6"),
            ("racecar", true, true) => refs.push("last column: Fig. 4-6's action row"),
            ("mountaincar", false, true) => refs.push("Fig. 4-8"),
            _ => {}
        }
        if adaptive && (env == "racecar" || env == "mountaincar") {
            refs.push("adaptive rows: Fig. 4-12");
        }
    }
    if refs.is_empty() {
        "no thesis figure: the thesis maps chapter-4 runs on racecar and mountain car".into()
    } else {
        refs.join("; ")
    }
}

/// The thesis figures a variant's visited-states figure reproduces: Fig. 3-6 (mountain car,
/// reward-norm), Fig. 4-9 (mountain car, chapter 4), and for chapter-4 runs on mountain car and
/// racecar the trajectories with the disagreement marks of Fig. 4-13 (there over the entropy map).
fn visited_figures(env: &str, variant: &str) -> String {
    let mut refs = vec![];
    let two_d = env == "mountaincar" || env == "racecar";
    if env == "mountaincar" && variant == "reward-norm" {
        refs.push("Fig. 3-6");
    }
    if env == "mountaincar" && !is_chapter3(variant) {
        refs.push("Fig. 4-9");
    }
    if two_d && !is_chapter3(variant) {
        refs.push("trajectories and disagreement marks as in Fig. 4-13");
    }
    if refs.is_empty() {
        "no thesis figure for this variant".into()
    } else {
        refs.join("; ")
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn cell(env: &str, variant: &str, n_mcts: Sims) -> CellResult {
        CellResult {
            env: env.into(),
            variant: variant.into(),
            sims: n_mcts.fixed(),
            n_mcts,
            seed: 0,
            episodes: 1,
            env_steps: 1,
            simulations: 1,
            elapsed_s: 1.0,
            sims_per_decision: 1.0,
            final_return: 0.0,
            best_mean20: 0.0,
            mean_last20: 0.0,
            cell: String::new(),
            search_share: 1.0,
        }
    }

    /// The figure numbers follow the thesis's captions (`docs/sweep.md`'s figure table).
    #[test]
    fn figure_headings_name_the_thesis_figures() {
        let results = [
            cell("mountaincar", "chapter4", Sims::Fixed(16)),
            cell("mountaincar", "chapter4", Sims::Adaptive),
            cell("racecar", "chapter4", Sims::Fixed(16)),
            cell("cartpole", "chapter4", Sims::Fixed(16)),
            cell("cartpole", "original", Sims::Fixed(16)),
            cell("mountaincar", "reward-norm", Sims::Fixed(32)),
        ];
        let d = |stem: &str| describe_figure(stem, &results).unwrap_or_default();
        let cases = [
            ("cartpole-chapter4-return", "(Fig. 4-2)"),
            (
                "mountaincar-chapter4-return",
                "Fig. 4-2; fixed against adaptive n_MCTS: Fig. 4-11",
            ),
            ("cartpole-chapter4-entropy", "(Fig. 4-4)"),
            ("cartpole-chapter4-loss", "(Fig. 4-5)"),
            ("mountaincar-final-return", "against n_MCTS (Fig. 4-3)"),
            ("cartpole-final-return", "the thesis has no such figure"),
            ("mountaincar-chapter4-adaptive", "(Fig. 4-10)"),
            ("cartpole-original-return", "(Fig. 3-2, return panel)"),
            ("cartpole-original-entropy", "(Fig. 3-2, entropy panel)"),
            ("mountaincar-reward-norm-return", "(Fig. 3-6)"),
            ("mountaincar-reward-norm-visited", "(Fig. 3-6)"),
            ("cartpole-root-q", "(Fig. 3-8)"),
            ("mountaincar-root-q", "as Fig. 3-8, which shows cartpole"),
            (
                "racecar-chapter4-map-value",
                "Fig. 4-7; last column: Fig. 4-6",
            ),
            (
                "mountaincar-chapter4-map-entropy",
                "Fig. 4-8; adaptive rows: Fig. 4-12",
            ),
            (
                "mountaincar-chapter4-map-argmax",
                "(adaptive rows: Fig. 4-12)",
            ),
            ("mountaincar-chapter4-visited", "Fig. 4-9; trajectories"),
            ("mountaincar-reward-norm-map-value", "no thesis figure"),
        ];
        for (stem, want) in cases {
            assert!(d(stem).contains(want), "{stem}: {}", d(stem));
        }
        // Entropy over time is not the entropy map, nor is the map a value/entropy/argmax triple
        // of Figs. 4-6 to 4-8 in that order.
        assert!(!d("cartpole-chapter4-entropy").contains("map"));
        assert!(!d("mountaincar-chapter4-map-value").contains("4-6"));
        assert!(!d("mountaincar-chapter4-map-argmax").contains("4-8"));
        assert!(describe_figure("cartpole-something-else", &results).is_none());
    }
}
