//! `grove reproduce`: the thesis's experiments as one declared experiment file. The file names
//! every group of cells (a sweep: environment, variants, n_MCTS, seeds, budget) and every
//! comparison to test, before any run; [`run`] runs the groups (each group's cells in a shuffled
//! order, resumably), merges each group's figures, and [`report()`] writes `report.md`,
//! `comparisons.csv` and `arms.csv` with intervals and p-values.
//!
//! The score of a run is the mean raw return over the last 15% of its budget (Fig. 4-3's
//! measure, [`super::final_return`]); an arm's score is the mean over its seeds.

use super::{RunOptions, Sims, SweepSpec, Variant, load};
use crate::error::{Error, Result};
use crate::report::{self, stats};
use crate::sweep::figures::EpisodePoint;
use crate::train::{Budget, CostBudget};
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

/// The committed experiment of the thesis reproduction (`docs/results/reproduce.toml`).
pub const THESIS: &str = include_str!("../../docs/results/reproduce.toml");

/// An experiment file.
#[derive(Clone, Debug, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct Experiment {
    /// The report's title.
    pub title: String,
    /// Seeds per arm (every group; at least 2).
    pub seeds: u64,
    /// Seeds per arm under `--quick` (at least 2).
    pub quick_seeds: u64,
    /// `--quick` multiplies every simulation budget by this (and divides wall-clock budgets).
    pub quick_scale: f64,
    /// Bootstrap resamples for the intervals.
    pub resamples: usize,
    /// The groups of cells (`[[group]]` tables).
    #[serde(rename = "group")]
    pub groups: Vec<Group>,
    /// The declared comparisons (`[[comparison]]` tables).
    #[serde(rename = "comparison", default)]
    pub comparisons: Vec<Comparison>,
    /// The primary questions (`[[primary]]` tables), each tested once, confirmatory.
    #[serde(rename = "primary", default, skip_serializing_if = "Vec::is_empty")]
    pub primaries: Vec<Primary>,
}

/// A primary question: does an interior n_MCTS beat both ends of the grid? The interior arm m is
/// chosen on one set of runs (`select`: the best interior mean there) and tested on another
/// (`test`: fresh seeds of the ends and of m), so the choice costs the test nothing. The test is
/// the intersection-union test (`report::stats::interior_iut`): m beats the left end and the
/// right end, each by a one-sided Welch test at alpha; p = the larger of the two p-values.
#[derive(Clone, Debug, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct Primary {
    /// The question, in words (with the thesis's figure).
    pub question: String,
    /// The arms that choose m: an arm name with `{n}` for n_MCTS (`cm-cartpole/chapter4/{n}/thesis`).
    pub select: String,
    /// The arms that test it: an arm name with `{n}` (`pq-cartpole/chapter4/{n}`).
    pub test: String,
    /// The n_MCTS grid, ascending: its first and last entries are the ends.
    pub grid: Vec<u32>,
    /// The interior n that `select`'s arms chose when this was declared (the report checks it).
    pub interior: u32,
    /// The test's level (0.05).
    pub alpha: f64,
    /// The budget's kind and prices, in words, for the report (e.g. the thesis-like cost model).
    pub budget: String,
}

impl Primary {
    /// The arm `template` names at n_MCTS `n`.
    pub fn arm(template: &str, n: u32) -> String {
        template.replace("{n}", &n.to_string())
    }

    /// Checks the declaration against the experiment's `arms`: a grid of at least 3 ascending
    /// n, `interior` inside it, alpha in (0, 0.5), and every arm it names run by some group; the
    /// error names what is wrong.
    fn check(&self, arms: &[String]) -> std::result::Result<(), String> {
        let ascending = self.grid.windows(2).all(|w| w[0] < w[1]);
        if self.grid.len() < 3 || !ascending {
            return Err("`grid` needs at least 3 n_MCTS values, ascending".into());
        }
        let interior = &self.grid[1..self.grid.len() - 1];
        if !interior.contains(&self.interior) {
            return Err(format!(
                "`interior` = {} is not an interior entry of the grid {:?}",
                self.interior, self.grid
            ));
        }
        if !(self.alpha > 0.0 && self.alpha < 0.5) {
            return Err(format!("`alpha` = {} must lie in (0, 0.5)", self.alpha));
        }
        let (first, last) = (self.grid[0], self.grid[self.grid.len() - 1]);
        let needed = self
            .grid
            .iter()
            .map(|&n| Self::arm(&self.select, n))
            .chain([first, self.interior, last].map(|n| Self::arm(&self.test, n)));
        for arm in needed {
            if !arms.contains(&arm) {
                return Err(format!(
                    "names arm `{arm}`, which no group runs (write arms as group/variant/sims[/cost model], with {{n}} for n_MCTS)"
                ));
            }
        }
        Ok(())
    }
}

/// A group of cells: one sweep folder under the output.
#[derive(Clone, Debug, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct Group {
    /// The group's name: its sweep folder and the first part of its arms' names.
    pub name: String,
    /// What the group reproduces (figure numbers), for the report.
    pub about: String,
    /// Environment family (`cartpole`).
    pub env: String,
    /// The tree-policy variants.
    pub variants: Vec<Variant>,
    /// n_MCTS values: counts, `adaptive` (4-1 with 4-2), `adaptive-n` (4-1 alone).
    pub sims: Vec<String>,
    /// Every cell's budget (scaled under `--quick`).
    pub budget: Budget,
    /// A TOML document applied to every cell's preset (grove's own options, e.g. another value
    /// target); the group's name says what it changes.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub overrides: Option<String>,
    /// Cost ratios c_train / c_sim at which every cell is also scored (a cost budget only), each
    /// as the arm `group/variant/sims/r=<ratio>`: the run under the budget's prices with training
    /// charged `ratio` simulations per step, cut from this run's records by `load::truncate`
    /// (exact: a run is the same until its budget stops it). Every ratio must be at least the
    /// budget's own, whose run is the longest.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub ratios: Vec<f64>,
    /// Shorter budgets, as shares of the cost in (0, 1), at which every ratio is scored as well
    /// (arms `group/variant/sims/r=<ratio>/x<share>`): does the ranking hold as the budget grows?
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub lengths: Vec<f64>,
    /// Named cost models at which every cell is also scored (a cost budget only), each as the
    /// arm `group/variant/sims/<name>`, cut from this run's records by `load::truncate`: full
    /// price lists (e.g. the thesis-like one with its fixed costs), each charging no less than
    /// the budget for anything, a simulation the same, and at most its cost.
    #[serde(default, skip_serializing_if = "BTreeMap::is_empty")]
    pub cost_models: BTreeMap<String, Budget>,
    /// The group's first seed (0 where not given): its cells run seeds `first_seed ..
    /// first_seed + seeds`, so a group can add seeds that another group's cells did not use.
    #[serde(default, skip_serializing_if = "is_zero")]
    pub first_seed: u64,
    /// Seeds per arm of this group (the experiment's `seeds` where not given; `--quick` runs the
    /// experiment's `quick_seeds`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub seeds: Option<u64>,
}

fn is_zero(x: &u64) -> bool {
    *x == 0
}

/// What a comparison tests.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Deserialize, Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum Test {
    /// Welch's t test on the scores (two-sided), Holm-corrected within its family.
    Difference,
    /// Welch two one-sided tests: |a - b| < margin.
    Equivalence,
    /// Fisher's exact test on the share of seeds whose final score exceeds `threshold`.
    Fisher,
}

/// One declared comparison: arm `a` against arm `b`, each `group/variant/sims`.
#[derive(Clone, Debug, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct Comparison {
    /// The thesis's claim, in words (with its figure).
    pub claim: String,
    /// Arm `a`: `group/variant/sims`.
    pub a: String,
    /// Arm `b`: `group/variant/sims`.
    pub b: String,
    /// The test.
    pub test: Test,
    /// Holm correction runs within a family; the family `grove` marks grove's own claims (its
    /// verdicts say "holds", not "reproduced").
    #[serde(default)]
    pub family: String,
    /// The equivalence margin on the score (needed by `equivalence`).
    #[serde(default)]
    pub margin: Option<f64>,
    /// The score a seed must exceed to count as a success (needed by `fisher`).
    #[serde(default)]
    pub threshold: Option<f64>,
    /// The direction the thesis claims: `a>b`, `a<b` or `a=b` (for the verdict).
    pub expect: String,
}

impl Experiment {
    /// Parses and checks an experiment file (every arm a comparison names must exist).
    pub fn parse(text: &str, origin: &str) -> Result<Self> {
        let e: Experiment =
            toml::from_str(text).map_err(|err| Error::config(format!("{origin}: {err}")))?;
        if e.seeds < 2 || e.quick_seeds < 2 {
            return Err(Error::config(format!(
                "{origin}: seeds and quick_seeds must be at least 2 (a test needs two per arm)"
            )));
        }
        if !(e.quick_scale > 0.0 && e.quick_scale <= 1.0) || e.resamples < 100 {
            return Err(Error::config(format!(
                "{origin}: quick_scale must lie in (0, 1] and resamples be at least 100"
            )));
        }
        // Every group must make a grid before its arms can be named.
        for g in &e.groups {
            g.spec(&e, false)?.cells()?;
            g.scored_models(None)
                .map_err(|m| Error::config(format!("{origin}: group `{}`: {m}", g.name)))?;
        }
        let arms = e.arms();
        for c in &e.comparisons {
            for arm in [&c.a, &c.b] {
                if !arms.contains(arm) {
                    return Err(Error::config(format!(
                        "{origin}: comparison `{}` names arm `{arm}`, which no group runs (arms are group/variant/sims)",
                        c.claim
                    )));
                }
            }
            let needs = match c.test {
                Test::Equivalence => c.margin.is_none().then_some("margin"),
                Test::Fisher => c.threshold.is_none().then_some("threshold"),
                Test::Difference => None,
            };
            if let Some(key) = needs {
                return Err(Error::config(format!(
                    "{origin}: comparison `{}` needs `{key}`",
                    c.claim
                )));
            }
        }
        for q in &e.primaries {
            q.check(&arms).map_err(|m| {
                Error::config(format!("{origin}: primary question `{}`: {m}", q.question))
            })?;
        }
        Ok(e)
    }

    /// Every arm, `group/variant/sims` (n_MCTS written as [`super::Sims`] displays it).
    pub fn arms(&self) -> Vec<String> {
        let mut out = vec![];
        for g in &self.groups {
            for cell in g
                .spec(self, false)
                .and_then(|s| s.cells())
                .unwrap_or_default()
            {
                let key = arm_key(g, &cell);
                for (suffix, _) in g.scored_models(None).unwrap_or_default() {
                    let k = arm_name(&g.name, cell.variant, cell.sims, Some(&suffix));
                    if !out.contains(&k) {
                        out.push(k);
                    }
                }
                if !out.contains(&key) {
                    out.push(key);
                }
            }
        }
        out
    }
}

impl Group {
    /// The group as a sweep.
    pub fn spec(&self, e: &Experiment, quick: bool) -> Result<SweepSpec> {
        let (seeds, budget) = if quick {
            (e.quick_seeds, self.budget.scaled(e.quick_scale))
        } else {
            (self.seeds.unwrap_or(e.seeds), self.budget)
        };
        Ok(SweepSpec {
            command: format!("grove reproduce{}", if quick { " --quick" } else { "" }),
            envs: vec![self.env.clone()],
            sims: self.sims.clone(),
            variants: self.variants.clone(),
            seeds: (self.first_seed..self.first_seed + seeds).collect(),
            budget,
            threads: 1,
            episode_limit: None,
            overrides: self.overrides.clone(),
        })
    }

    /// The named cost models (`cost_models`) as `(arm suffix, prices)`, in name order; `--quick`
    /// scales their cost as the budget's. Errors say which model the budget cannot be cut to.
    pub fn named_models(
        &self,
        quick_scale: Option<f64>,
    ) -> std::result::Result<Vec<(String, CostBudget)>, String> {
        let mut out = vec![];
        for (name, b) in &self.cost_models {
            let (Budget::Cost(own), Budget::Cost(c)) = (self.budget, *b) else {
                return Err(format!(
                    "cost model `{name}` needs cost budgets, for it and for the group (it is {b}, the group's {})",
                    self.budget
                ));
            };
            if !own.contains(&c) {
                return Err(format!(
                    "cost model `{name}` ({c}) cannot be cut from the group's budget ({own}): it must charge a simulation the same, nothing less, and cost at most as much"
                ));
            }
            if name.contains('/') || name.starts_with("r=") || name.is_empty() {
                return Err(format!(
                    "cost model name `{name}` must be non-empty, without `/` and not start with `r=` (the ratios' arms)"
                ));
            }
            let c = match quick_scale {
                Some(k) => CostBudget {
                    cost: c.cost * k,
                    ..c
                },
                None => c,
            };
            out.push((name.clone(), c));
        }
        Ok(out)
    }

    /// Every cost model the cells are scored under besides their own budget, `(arm suffix,
    /// prices)`: the ratios' (see [`Group::cost_models`]) and the named ones.
    fn scored_models(
        &self,
        quick: Option<f64>,
    ) -> std::result::Result<Vec<(String, CostBudget)>, String> {
        let mut out = vec![];
        if let Budget::Cost(own) = self.budget.scaled(quick.unwrap_or(1.0)) {
            for (suffix, len, r) in self.cost_models()? {
                out.push((suffix, own.at_ratio(r, own.cost * len)));
            }
        }
        out.extend(self.named_models(quick)?);
        Ok(out)
    }

    /// The cost models the group's cells are scored under besides their own budget: for each
    /// length (the whole cost first, then `lengths`) and each of `ratios`, `(arm suffix, length,
    /// ratio)`. Errors say what is wrong with `ratios` or `lengths`.
    pub fn cost_models(&self) -> std::result::Result<Vec<(String, f64, f64)>, String> {
        if self.ratios.is_empty() {
            if !self.lengths.is_empty() {
                return Err("`lengths` needs `ratios`".into());
            }
            return Ok(vec![]);
        }
        let Budget::Cost(own) = self.budget else {
            return Err(format!(
                "`ratios` needs a cost budget (`budget = {{ cost = X, simulation = 1, train_step = r, env_step = 0 }}`), not {}",
                self.budget
            ));
        };
        if let Some(r) = self
            .ratios
            .iter()
            .find(|&&r| !(r.is_finite() && r >= own.ratio()))
        {
            return Err(format!(
                "ratio {r} is below the budget's own c_train / c_sim = {}: the cells would stop before it does (lower the budget's train_step)",
                own.ratio()
            ));
        }
        if let Some(x) = self.lengths.iter().find(|&&x| !(x > 0.0 && x < 1.0)) {
            return Err(format!(
                "length {x} must lie in (0, 1) (a share of the cost)"
            ));
        }
        let mut out = vec![];
        for &len in std::iter::once(&1.0).chain(&self.lengths) {
            for &r in &self.ratios {
                let suffix = if len == 1.0 {
                    format!("r={r}")
                } else {
                    format!("r={r}/x{len}")
                };
                out.push((suffix, len, r));
            }
        }
        Ok(out)
    }
}

/// Runs every group into `out/<group>` (cells in a shuffled order, finished cells skipped), merges
/// each group's figures and writes the report. `on_event` sees each group's sweep events.
pub fn run(
    e: &Experiment,
    out: &Path,
    quick: bool,
    jobs: usize,
    on_event: &(dyn Fn(&str, &super::Event) + Sync),
) -> Result<PathBuf> {
    report::create_dir(out)?;
    let text = toml::to_string_pretty(e).map_err(|err| Error::config(err.to_string()))?;
    report::write_atomic(&out.join("experiment.toml"), text.as_bytes())?;
    let mut failed = vec![];
    for (k, g) in e.groups.iter().enumerate() {
        let spec = g.spec(e, quick)?;
        let opts = RunOptions {
            jobs,
            only: None,
            shuffle: Some(0x5eed ^ k as u64),
        };
        let outcome = super::run(&spec, &out.join(&g.name), &opts, &|ev| {
            on_event(&g.name, ev)
        })?;
        failed.extend(outcome.failed);
        super::merge(&out.join(&g.name))?;
    }
    let path = report(e, out, quick)?;
    if !failed.is_empty() {
        let names: Vec<String> = failed.iter().map(|(n, m)| format!("{n}: {m}")).collect();
        return Err(Error::config(format!(
            "{} cells failed (the others and the report are written; rerun to retry them): {}",
            failed.len(),
            names.join("; ")
        )));
    }
    Ok(path)
}

/// Every cell of the experiment in one numbering (group by group, each group's cells in its
/// sweep's order): `(group index, cell)`. `grove reproduce --list` prints it and `--cell K`
/// runs entry K, so one Slurm job array covers the whole experiment.
pub fn all_cells(e: &Experiment, quick: bool) -> Result<Vec<(usize, super::Cell)>> {
    let mut out = vec![];
    for (k, g) in e.groups.iter().enumerate() {
        out.extend(g.spec(e, quick)?.cells()?.into_iter().map(|c| (k, c)));
    }
    Ok(out)
}

/// Runs cell `k` of [`all_cells`] alone into its group's folder under `out` (a finished cell is
/// skipped, one another task holds is left to it); `grove reproduce --report-only` collects.
pub fn run_cell(
    e: &Experiment,
    out: &Path,
    quick: bool,
    k: usize,
    on_event: &(dyn Fn(&str, &super::Event) + Sync),
) -> Result<()> {
    let cells = all_cells(e, quick)?;
    let Some((g, cell)) = cells.get(k) else {
        return Err(Error::config(format!(
            "cell {k} is out of range: the experiment has {} cells (0..{}); `grove reproduce --list` prints them",
            cells.len(),
            cells.len()
        )));
    };
    report::create_dir(out)?;
    let text = toml::to_string_pretty(e).map_err(|err| Error::config(err.to_string()))?;
    report::write_atomic(&out.join("experiment.toml"), text.as_bytes())?;
    let group = &e.groups[*g];
    let opts = RunOptions {
        jobs: 1,
        only: Some(cell.index),
        shuffle: None,
    };
    let outcome = super::run(
        &group.spec(e, quick)?,
        &out.join(&group.name),
        &opts,
        &|ev| on_event(&group.name, ev),
    )?;
    match outcome.failed.first() {
        Some((name, m)) => Err(Error::config(format!("cell {name} failed: {m}"))),
        None => Ok(()),
    }
}

/// Redraws every group's figures and tables from its finished cells and rewrites the report
/// (`grove reproduce --report-only`).
pub fn rereport(e: &Experiment, out: &Path, quick: bool) -> Result<PathBuf> {
    for g in &e.groups {
        if out.join(&g.name).is_dir() {
            super::merge(&out.join(&g.name))?;
        }
    }
    report(e, out, quick)
}

/// The scores of one arm's seeds, with what else the report shows of its cells.
#[derive(Clone, Debug, Default)]
struct Arm {
    scores: Vec<f64>,
    /// The seed of each score.
    seeds: Vec<u64>,
    /// Per seed: the search share of the cell's time, and whether the curve had levelled off
    /// (the last 15% of the budget not above the 15% before it by more than 5% of its range).
    search_share: Vec<f64>,
    levelled: Vec<bool>,
    /// Finished cells without a finished episode (no score).
    unscored: usize,
    /// 95% bootstrap interval of the mean score.
    ci: (f64, f64),
}

/// The arm key of a cell of group `g`: `group/variant/sims`.
fn arm_key(g: &Group, cell: &super::Cell) -> String {
    arm_name(&g.name, cell.variant, cell.sims, None)
}

/// An arm's name: `group/variant/sims`, with `/<cost-model suffix>` (`r=10`, `r=10/x0.5`) for a
/// cell cut to another cost model ([`Group::cost_models`]).
pub(super) fn arm_name(group: &str, variant: Variant, sims: Sims, suffix: Option<&str>) -> String {
    match suffix {
        None => format!("{group}/{variant}/{sims}"),
        Some(s) => format!("{group}/{variant}/{sims}/{s}"),
    }
}

/// Reads every finished cell of every group (the cells of the group's sweep, in its folder),
/// scored under its own budget and, for groups with `ratios`, under each cost model cut from it.
fn load_arms(e: &Experiment, out: &Path, quick: bool) -> Result<BTreeMap<String, Arm>> {
    let mut arms: BTreeMap<String, Arm> = BTreeMap::new();
    for g in &e.groups {
        let gdir = out.join(&g.name);
        let spec = g.spec(e, quick)?;
        let models = g
            .scored_models(quick.then_some(e.quick_scale))
            .map_err(Error::config)?;
        for cell in spec.cells()? {
            let dir = super::cell_dir(&gdir, &cell);
            let Some(summary) = load::read_summary(&dir)? else {
                continue;
            };
            let cfg = crate::train::TrainConfig::read_run(&dir)?;
            let eps = load::read_episodes(&dir)?;
            let charges = match cfg.budget {
                Budget::Cost(_) => load::read_charges(&dir)?,
                _ => vec![],
            };
            let at = load::positions(cfg.budget, &eps, &charges);
            arms.entry(arm_key(g, &cell)).or_default().add(
                cell.seed,
                score_rows(&at, &eps),
                summary.search_share,
            );
            if !matches!(cfg.budget, Budget::Cost(_)) {
                continue;
            }
            for &(ref suffix, c) in &models {
                load::check_truncatable(&cfg, &c)?;
                let k = load::truncate(&charges, &c);
                let at = load::positions(Budget::Cost(c), &eps[..k], &charges[..k]);
                let cut = arm_name(&g.name, cell.variant, cell.sims, Some(suffix));
                arms.entry(cut).or_default().add(
                    cell.seed,
                    score_rows(&at, &eps[..k]),
                    search_charge_share(&c, &charges[..k]),
                );
            }
        }
    }
    for a in arms.values_mut() {
        a.ci = stats::bootstrap_mean_ci(&a.scores, 0.95, e.resamples, 7);
    }
    Ok(arms)
}

impl Arm {
    /// Adds the cell of `seed`: its (score, levelled off) if it has a score, and its search
    /// share.
    fn add(&mut self, seed: u64, scored: Option<(f64, bool)>, search_share: f64) {
        match scored {
            None => self.unscored += 1,
            Some((score, levelled)) => {
                self.scores.push(score);
                self.seeds.push(seed);
                self.search_share.push(search_share);
                self.levelled.push(levelled);
            }
        }
    }
}

/// The score of a run's episodes `eps` at budget positions `at` (fractions), and whether it had
/// levelled off (the last 15% of the budget not above the 15% before it by more than 5% of the
/// run's return range); `None` without an episode.
fn score_rows(at: &[f64], eps: &[EpisodePoint]) -> Option<(f64, bool)> {
    let score = load::final_return_at(at, eps);
    if !score.is_finite() {
        return None;
    }
    let earlier = window_mean(at, eps, 0.70, 0.85);
    let lo = eps.iter().map(|p| p.ret).fold(f64::INFINITY, f64::min);
    let hi = eps.iter().map(|p| p.ret).fold(f64::NEG_INFINITY, f64::max);
    Some((score, score - earlier <= 0.05 * (hi - lo).max(1e-9)))
}

/// The share of a cost model's charge at the last kept row that went to simulations.
fn search_charge_share(c: &CostBudget, charges: &[load::Charges]) -> f64 {
    charges
        .last()
        .map_or(f64::NAN, |k| c.simulation * k.simulations / k.charge(c))
}

/// The mean return of the episodes between `from` and `to` (fractions of the budget, `at` `[E]`).
fn window_mean(at: &[f64], eps: &[EpisodePoint], from: f64, to: f64) -> f64 {
    let w: Vec<f64> = eps
        .iter()
        .zip(at)
        .filter(|(_, x)| (from..to).contains(*x))
        .map(|(p, _)| p.ret)
        .collect();
    stats::mean(&w)
}

/// One tested comparison, as written to `comparisons.csv`.
#[derive(Clone, Debug, Serialize)]
pub struct Tested {
    /// The comparison's claim.
    pub claim: String,
    /// Arm `a`.
    pub a: String,
    /// Arm `b`.
    pub b: String,
    /// The test.
    pub test: Test,
    /// Seeds with a score in arm `a`.
    pub n_a: usize,
    /// Seeds with a score in arm `b`.
    pub n_b: usize,
    /// Mean score of arm `a` (Fisher: its success share).
    pub mean_a: f64,
    /// Mean score of arm `b` (Fisher: its success share).
    pub mean_b: f64,
    /// mean(a) - mean(b) (Fisher: success share of a minus b).
    pub effect: f64,
    /// Lower end of the effect's 95% interval (bootstrap; equivalence: the 90% Welch interval;
    /// Fisher: NaN).
    pub lo: f64,
    /// Upper end of that interval.
    pub hi: f64,
    /// The test's p-value (NaN with fewer than 2 seeds in an arm).
    pub p: f64,
    /// Holm-adjusted within the family (difference tests; others: = p).
    pub p_adj: f64,
    /// The verdict: reproduced, not reproduced, contradicted, not decided or not run (`holds` /
    /// `does not hold` in the `grove` family).
    pub verdict: String,
}

/// Writes `report.md`, `comparisons.csv` and `arms.csv` from the finished cells under `out`.
pub fn report(e: &Experiment, out: &Path, quick: bool) -> Result<PathBuf> {
    let arms = load_arms(e, out, quick)?;
    let seed = 0xb007_u64;
    let mut tested: Vec<Tested> = vec![];
    for c in &e.comparisons {
        let (a, b) = (arms.get(&c.a), arms.get(&c.b));
        let (xa, xb) = (
            a.map_or(vec![], |a| a.scores.clone()),
            b.map_or(vec![], |b| b.scores.clone()),
        );
        let (ma, mb) = (stats::mean(&xa), stats::mean(&xb));
        let mut t = Tested {
            claim: c.claim.clone(),
            a: c.a.clone(),
            b: c.b.clone(),
            test: c.test,
            n_a: xa.len(),
            n_b: xb.len(),
            mean_a: ma,
            mean_b: mb,
            effect: ma - mb,
            lo: f64::NAN,
            hi: f64::NAN,
            p: f64::NAN,
            p_adj: f64::NAN,
            verdict: String::new(),
        };
        if xa.len() >= 2 && xb.len() >= 2 {
            match c.test {
                Test::Difference => {
                    let w = stats::welch(&xa, &xb);
                    (t.lo, t.hi) = stats::bootstrap_diff_ci(&xa, &xb, 0.95, e.resamples, seed);
                    t.p = w.p;
                }
                Test::Equivalence => {
                    let q = stats::tost(&xa, &xb, c.margin.unwrap_or(0.0));
                    (t.lo, t.hi) = q.ci90;
                    t.p = q.p;
                }
                Test::Fisher => {
                    let th = c.threshold.unwrap_or(0.0);
                    let sa = xa.iter().filter(|&&x| x > th).count();
                    let sb = xb.iter().filter(|&&x| x > th).count();
                    t.mean_a = sa as f64 / xa.len() as f64;
                    t.mean_b = sb as f64 / xb.len() as f64;
                    t.effect = t.mean_a - t.mean_b;
                    t.p =
                        stats::fisher_exact(sa as u64, xa.len() as u64, sb as u64, xb.len() as u64);
                }
            }
        }
        tested.push(t);
    }
    // Holm within each family of difference tests.
    let mut families: BTreeMap<String, Vec<usize>> = BTreeMap::new();
    for (i, (c, t)) in e.comparisons.iter().zip(&tested).enumerate() {
        if c.test == Test::Difference && t.p.is_finite() {
            families.entry(c.family.clone()).or_default().push(i);
        }
    }
    for idx in families.values() {
        let adj = stats::holm(&idx.iter().map(|&i| tested[i].p).collect::<Vec<_>>());
        for (&i, p) in idx.iter().zip(adj) {
            tested[i].p_adj = p;
        }
    }
    for (c, t) in e.comparisons.iter().zip(tested.iter_mut()) {
        if c.test != Test::Difference {
            t.p_adj = t.p;
        }
        t.verdict = verdict(c, t);
        if c.family == "grove" || c.family == "sensitivity" {
            // grove's own claims and the sensitivity questions (does a reading of the text
            // change the score?) are not the thesis's: they hold or not, or the reading matters;
            // nothing is reproduced.
            t.verdict = t
                .verdict
                .replace(
                    "not reproduced (a difference where the thesis claims none)",
                    "differs (the reading changes the score)",
                )
                .replace("reproduced", "holds")
                .replace("contradicted", "does not hold");
        }
    }
    write_tables(out, &arms, &tested)?;
    let scores: BTreeMap<String, Vec<f64>> = arms
        .iter()
        .map(|(k, a)| (k.clone(), a.scores.clone()))
        .collect();
    let levelled: BTreeMap<String, usize> = arms
        .iter()
        .map(|(k, a)| (k.clone(), a.levelled.iter().filter(|&&l| l).count()))
        .collect();
    let seeds: BTreeMap<String, Vec<u64>> = arms
        .iter()
        .map(|(k, a)| (k.clone(), a.seeds.clone()))
        .collect();
    let primary_md = super::primary::section(e, &scores, &levelled, out)?;
    let cost_md = super::costmodel::section(e, &scores, &seeds, &levelled, out)?;
    let path = out.join("report.md");
    let md = render(e, &arms, &tested, quick) + &primary_md + &cost_md;
    report::write_atomic(&path, md.as_bytes())?;
    Ok(path)
}

/// reproduced / not reproduced / contradicted / not decided, at alpha = 0.05.
fn verdict(c: &Comparison, t: &Tested) -> String {
    if !t.p_adj.is_finite() {
        return "not run".into();
    }
    let significant = t.p_adj < 0.05;
    let claimed_up = c.expect == "a>b";
    let claimed_down = c.expect == "a<b";
    match c.test {
        Test::Equivalence if significant => "reproduced (equivalent within the margin)".into(),
        Test::Equivalence => "not decided (equivalence not shown)".into(),
        _ if !significant => "not decided".into(),
        _ if (claimed_up && t.effect > 0.0) || (claimed_down && t.effect < 0.0) => {
            "reproduced".into()
        }
        _ if claimed_up || claimed_down => "contradicted".into(),
        _ => "not reproduced (a difference where the thesis claims none)".into(),
    }
}

fn write_tables(out: &Path, arms: &BTreeMap<String, Arm>, tested: &[Tested]) -> Result<()> {
    let mut csv =
        String::from("claim,a,b,test,n_a,n_b,mean_a,mean_b,effect,lo,hi,p,p_adj,verdict\n");
    for t in tested {
        writeln!(
            csv,
            "\"{}\",{},{},{:?},{},{},{:.4},{:.4},{:.4},{:.4},{:.4},{:.3e},{:.3e},\"{}\"",
            t.claim.replace('"', "'"),
            t.a,
            t.b,
            t.test,
            t.n_a,
            t.n_b,
            t.mean_a,
            t.mean_b,
            t.effect,
            t.lo,
            t.hi,
            t.p,
            t.p_adj,
            t.verdict
        )
        .ok();
    }
    report::write_atomic(&out.join("comparisons.csv"), csv.as_bytes())?;
    let mut csv = String::from("arm,seeds,mean,lo95,hi95,sd,levelled,search_share\n");
    for (name, a) in arms {
        let (lo, hi) = a.ci;
        writeln!(
            csv,
            "{name},{},{:.4},{:.4},{:.4},{:.4},{},{:.3}",
            a.scores.len(),
            stats::mean(&a.scores),
            lo,
            hi,
            stats::sd(&a.scores),
            a.levelled.iter().filter(|&&l| l).count(),
            stats::mean(&a.search_share)
        )
        .ok();
    }
    report::write_atomic(&out.join("arms.csv"), csv.as_bytes())
}

fn render(e: &Experiment, arms: &BTreeMap<String, Arm>, tested: &[Tested], quick: bool) -> String {
    let mut md = String::new();
    let _ = writeln!(md, "# {}{}\n", e.title, if quick { " (quick)" } else { "" });
    let seeds = if quick { e.quick_seeds } else { e.seeds };
    let mde = (1..=40)
        .map(|k| k as f64 * 0.1)
        .find(|&d| stats::n_per_arm(d, 0.05, 0.8).is_some_and(|n| n <= seeds as usize))
        .map_or("more than 4".to_string(), |d| format!("{d:.1}"));
    let _ = writeln!(
        md,
        "Written by `grove reproduce{}` from `experiment.toml` (declared before any run). {seeds} seeds per arm: \
         a two-sided Welch test at alpha 0.05 then has 80% power for effects of at least {mde} standard \
         deviations (Cohen's d; the thesis's claims are of that size or larger where it calls a result clear). \
         Score of a run: mean raw return over the last 15% of its budget. Intervals: 95% percentile bootstrap \
         ({} resamples). Difference tests are Holm-corrected within their family.\n",
        if quick { " --quick" } else { "" },
        e.resamples
    );
    let _ = writeln!(md, "## Groups\n");
    for g in &e.groups {
        let _ = writeln!(
            md,
            "- `{}` ({}, budget {} per cell, kind: {}{}): {}. Figures: `{}/figures/`.",
            g.name,
            g.env,
            g.spec(e, quick).map_or(g.budget, |s| s.budget),
            g.budget.kind(),
            if quick { ", quick" } else { "" },
            g.about,
            g.name
        );
    }
    let _ = writeln!(
        md,
        "\n## Arms\n\n| arm | seeds scored | mean | 95% CI | sd | levelled off | search share |\n|---|---|---|---|---|---|---|"
    );
    // Arms cut to other cost models are in arms.csv and the cost-model section.
    for (name, a) in arms.iter().filter(|(k, _)| !k.contains("/r=")) {
        let (lo, hi) = a.ci;
        let _ = writeln!(
            md,
            "| {name} | {}{} | {:.2} | [{lo:.2}, {hi:.2}] | {:.2} | {}/{} | {:.0}% |",
            a.scores.len(),
            if a.unscored > 0 {
                format!(" (+{} without an episode)", a.unscored)
            } else {
                String::new()
            },
            stats::mean(&a.scores),
            stats::sd(&a.scores),
            a.levelled.iter().filter(|&&l| l).count(),
            a.levelled.len(),
            100.0 * stats::mean(&a.search_share)
        );
    }
    let _ = writeln!(
        md,
        "\n\"Levelled off\": seeds whose last 15% of the budget scored no more than 5% of the run's return range \
         above the 15% before it. \"Search share\": the cells' time spent in the search (the rest is training and \
         bookkeeping); a simulation budget stands for the thesis's time budget only where this is high.\n"
    );
    let _ = writeln!(
        md,
        "## Comparisons\n\n| claim | a | b | test | effect (a - b) | interval | p | p (Holm) | verdict |\n|---|---|---|---|---|---|---|---|---|"
    );
    for t in tested {
        let kind = match t.test {
            Test::Difference => "Welch",
            Test::Equivalence => "TOST",
            Test::Fisher => "Fisher (success share)",
        };
        let _ = writeln!(
            md,
            "| {} | {} ({:.2}, n={}) | {} ({:.2}, n={}) | {kind} | {:.2} | [{:.2}, {:.2}] | {:.3} | {:.3} | {} |",
            t.claim,
            t.a,
            t.mean_a,
            t.n_a,
            t.b,
            t.mean_b,
            t.n_b,
            t.effect,
            t.lo,
            t.hi,
            t.p,
            t.p_adj,
            t.verdict
        );
    }
    md
}
