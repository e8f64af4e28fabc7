//! `grove sweep merge DIR`: one row per finished cell in `results.csv`, the figures, and
//! `report.md` (the command, the machine, the figures, and n_MCTS -> final return).

use super::load;
use crate::error::Result;
use crate::report;
use crate::report::figures::EpisodePoint;
use std::collections::BTreeMap;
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
    pub env: String,
    pub variant: String,
    /// Fixed n_MCTS; `None`: adaptive.
    pub sims: Option<u32>,
    pub seed: u64,
    pub episodes: u64,
    pub env_steps: u64,
    pub simulations: u64,
    pub elapsed_s: f64,
    pub sims_per_decision: f64,
    /// Mean return over the last 15% of the budget.
    pub final_return: f64,
    pub best_mean20: f64,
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
            self.sims.map_or("adaptive".into(), |n| n.to_string()),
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
    pub results: Vec<CellResult>,
    /// Cells of the sweep's grid (from `sweep.toml`) without a finished folder.
    pub missing: Vec<String>,
    pub figures: Vec<PathBuf>,
    pub results_csv: PathBuf,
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
            sims: rec.sims,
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
        (
            &a.env,
            &a.variant,
            a.sims.map_or(u64::MAX, u64::from),
            a.seed,
        )
            .cmp(&(
                &b.env,
                &b.variant,
                b.sims.map_or(u64::MAX, u64::from),
                b.seed,
            ))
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

/// Mean and sample standard deviation (0 for one value).
fn mean_std(v: &[f64]) -> (f64, f64) {
    let n = v.len() as f64;
    let m = v.iter().sum::<f64>() / n;
    let sd = if v.len() > 1 {
        (v.iter().map(|x| (x - m).powi(2)).sum::<f64>() / (n - 1.0)).sqrt()
    } else {
        0.0
    };
    (m, sd)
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
    let mut by_env: BTreeMap<&str, Vec<&CellResult>> = BTreeMap::new();
    for r in results {
        by_env.entry(&r.env).or_default().push(r);
    }
    for (env, rows) in &by_env {
        let _ = writeln!(md, "## {env}: n_MCTS -> final return\n");
        let _ = writeln!(
            md,
            "| variant | n_MCTS | seeds | final return (mean ± std over seeds) | best mean of 20 (mean) | simulations per decision | episodes (mean) | time searching (mean) |"
        );
        let _ = writeln!(md, "| --- | --- | --- | --- | --- | --- | --- | --- |");
        let mut groups: BTreeMap<(String, u64), Vec<&CellResult>> = BTreeMap::new();
        for r in rows {
            groups
                .entry((r.variant.clone(), r.sims.map_or(u64::MAX, u64::from)))
                .or_default()
                .push(r);
        }
        type Row<'a> = (&'a (String, u64), &'a Vec<&'a CellResult>, f64, f64);
        let stats: Vec<Row> = groups
            .iter()
            .map(|(k, v)| {
                let fr: Vec<f64> = v.iter().map(|r| r.final_return).collect();
                let (m, sd) = mean_std(&fr);
                (k, v, m, sd)
            })
            .collect();
        let best = stats
            .iter()
            .enumerate()
            .filter(|s| s.1.2.is_finite())
            .max_by(|a, b| a.1.2.total_cmp(&b.1.2))
            .map(|(i, _)| i);
        for (i, (k, v, m, sd)) in stats.iter().enumerate() {
            let sims = if k.1 == u64::MAX {
                "adaptive".to_string()
            } else {
                k.1.to_string()
            };
            let mean_of = |f: &dyn Fn(&CellResult) -> f64| {
                v.iter().map(|r| f(r)).sum::<f64>() / v.len() as f64
            };
            let cell = format!("{m:.2} ± {sd:.2}");
            let (cell, mark) = if Some(i) == best {
                (format!("**{cell}**"), " ← best")
            } else {
                (cell, "")
            };
            let _ = writeln!(
                md,
                "| {} | {sims} | {} | {cell}{mark} | {:.2} | {:.1} | {:.1} | {:.0}% |",
                k.0,
                v.len(),
                mean_of(&|r| r.best_mean20),
                mean_of(&|r| r.sims_per_decision),
                mean_of(&|r| r.episodes as f64),
                100.0 * mean_of(&|r| r.search_share),
            );
        }
        let _ = writeln!(md);
    }
    let pngs: Vec<&PathBuf> = figures
        .iter()
        .filter(|p| p.extension().is_some_and(|e| e == "png"))
        .collect();
    if !pngs.is_empty() {
        let _ = writeln!(md, "## Figures\n");
        let _ = writeln!(
            md,
            "Every figure is also in `figures/` as SVG. Redraw them with `grove plot {}`.\n",
            dir.display()
        );
        for p in pngs {
            let rel = p.strip_prefix(dir).unwrap_or(p);
            let rel = rel.to_string_lossy().replace('\\', "/");
            let title = p
                .file_stem()
                .map(|s| s.to_string_lossy().into_owned())
                .unwrap_or_default();
            let _ = writeln!(md, "### {}\n\n![{title}]({rel})\n", describe_figure(&title));
        }
    }
    let path = dir.join("report.md");
    report::write_atomic(&path, md.as_bytes())?;
    Ok(path)
}

/// A heading for a figure file stem, naming the thesis figure it reproduces.
fn describe_figure(stem: &str) -> String {
    let is_map = stem
        .split('-')
        .any(|p| p.len() > 1 && p.starts_with('s') && p[1..].parse::<u64>().is_ok());
    let what = if stem.ends_with("-final-return") {
        "final return against n_MCTS (Fig. 4-3)"
    } else if stem.contains("-variants-") {
        "return over time by tree-policy variant (Figs. 3-2 to 3-7)"
    } else if stem.ends_with("-return") {
        "return over time per n_MCTS (Fig. 4-2)"
    } else if stem.ends_with("-entropy") && !is_map {
        "decision entropy over time (Fig. 4-4)"
    } else if stem.ends_with("-loss") {
        "training loss over time (Fig. 4-5)"
    } else if stem.ends_with("-adaptive") {
        "root-return variance, baseline and n_adt (Fig. 4-10)"
    } else if stem.ends_with("-root-q") {
        "root Q with its exploration bound (Fig. 3-8)"
    } else if stem.ends_with("-value") {
        "value map (Fig. 4-6)"
    } else if stem.ends_with("-entropy") {
        "policy-entropy map (Fig. 4-7)"
    } else if stem.ends_with("-argmax") {
        "argmax-action map (Fig. 4-8)"
    } else if stem.ends_with("-visited") {
        "visited states and search/network disagreements (Figs. 4-9, 4-13)"
    } else {
        ""
    };
    if what.is_empty() {
        stem.to_string()
    } else {
        format!("{stem}: {what}")
    }
}
