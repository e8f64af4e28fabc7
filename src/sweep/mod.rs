//! Sweeps: a grid of training runs (cells) = environment x (n_MCTS or adaptive) x variant x seed,
//! each a [`Trainer`] run in its own folder `DIR/cells/<name>/`, run on up to `jobs` threads at
//! once (each cell on its own thread, so wall-clock budgets stay fair).
//!
//! Resumable: a cell is finished when its `summary.json` exists (the trainer writes it atomically,
//! last); rerunning a sweep skips finished cells and reruns an unfinished cell folder from scratch,
//! so a killed sweep loses only the cells in progress. One cell can run alone (`only`, the CLI's
//! `--cell K`, e.g. one task of a Slurm job array) and [`merge()`] collects the folders afterwards:
//! `results.csv`, the figures (`figures/`) and `report.md`.
//!
//! Default grids (`default_grid`): cartpole 4, 8, 16, 32, 64; mountaincar and racecar 16, 32, 64,
//! 128; acrobot 8, 16, 32, 64, 128.

pub mod costmodel;
pub mod figures;
pub mod load;
pub mod merge;
pub mod plots;
pub mod primary;
pub mod reproduce;

pub use load::{final_return, load_run};
pub use merge::{CellResult, Merged, RESULT_COLUMNS, merge, write_report};
pub use plots::plot;

use crate::error::{Error, Result};
use crate::report;
use crate::train::{Budget, Summary, TrainConfig, Trainer};
use serde::{Deserialize, Serialize};
use std::fmt;
use std::path::{Path, PathBuf};
use std::str::FromStr;
use std::sync::Mutex;
use std::sync::atomic::{AtomicUsize, Ordering};

/// The chapter-3 tree-policy variants a sweep can compare.
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Variant {
    /// AlphaZero's UCT-alpha0 (2-15), Q of unvisited edges 0, raw rewards.
    Original,
    /// Exploration bias removed (3-3).
    NoBias,
    /// `original` (the `+ 1` kept) with unvisited Q = the parent's value (3-2-1) (Fig. 3-4).
    ParentInit,
    /// `original` on the environment's fixed reward normalization (A.1, A.2): `<env>-norm`, c_UCB =
    /// 0.5 (Fig. 3-5).
    RewardNorm,
    /// `original` with Q normalized by running moments of root returns, (3-8) as printed, c_UCB =
    /// 0.5 (Fig. 3-7).
    AdaptiveNorm,
    /// The chapter-4 algorithm (the `chapter4` preset): (3-8) with parent-value initialisation and
    /// Table A-1's c decay.
    Chapter4,
    /// Not the thesis's: Gumbel planning (the `gumbel` preset, `search::gumbel`) with the chapter-4
    /// reward handling, to ask whether it moves the best n_MCTS under a budget down.
    Gumbel,
}

/// Every variant, in the order of the thesis, then grove's.
pub const VARIANTS: [Variant; 7] = [
    Variant::Original,
    Variant::NoBias,
    Variant::ParentInit,
    Variant::RewardNorm,
    Variant::AdaptiveNorm,
    Variant::Chapter4,
    Variant::Gumbel,
];

impl Variant {
    /// The variant's name, as in cell folders and on the command line (`no-bias`, ...).
    pub fn name(self) -> &'static str {
        match self {
            Variant::Original => "original",
            Variant::NoBias => "no-bias",
            Variant::ParentInit => "parent-init",
            Variant::RewardNorm => "reward-norm",
            Variant::AdaptiveNorm => "adaptive-norm",
            Variant::Chapter4 => "chapter4",
            Variant::Gumbel => "gumbel",
        }
    }

    /// The search preset and the environment name (reward variant included) of a cell.
    pub fn resolve(self, env: &str) -> (String, &'static str) {
        match self {
            Variant::RewardNorm => (format!("{env}-norm"), "reward-norm"),
            Variant::Original => (env.to_string(), "original"),
            Variant::NoBias => (env.to_string(), "no-bias"),
            Variant::ParentInit => (env.to_string(), "parent-init"),
            Variant::AdaptiveNorm => (env.to_string(), "adaptive-norm"),
            Variant::Chapter4 => (env.to_string(), "chapter4"),
            Variant::Gumbel => (env.to_string(), "gumbel"),
        }
    }
}

impl fmt::Display for Variant {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

impl FromStr for Variant {
    type Err = Error;
    fn from_str(s: &str) -> Result<Self> {
        crate::error::check_name("variant", s)?;
        let t = if s == "thesis" { "chapter4" } else { s };
        VARIANTS.into_iter().find(|v| v.name() == t).ok_or_else(|| {
            Error::config(format!(
                "unknown variant `{s}`; variants: {}",
                VARIANTS.map(|v| v.name()).join(", ")
            ))
        })
    }
}

/// The n_MCTS settings of a sweep's cells (what `grove sweep --n-mcts --adaptive` and
/// `grove.sweep(n_mcts=, adaptive=)` ask for): `n_mcts` as given, and with `adaptive` an
/// `adaptive` cell added, over the environment's default grid ([`default_grid`]) when `n_mcts`
/// is empty (several environments then need an explicit list: their grids differ).
pub fn sims_for(envs: &[String], n_mcts: &[String], adaptive: bool) -> Result<Vec<String>> {
    let mut sims = n_mcts.to_vec();
    if adaptive {
        if sims.is_empty() {
            if envs.len() > 1 {
                return Err(Error::config(
                    "adaptive with several environments needs an explicit n_mcts list (the default grids differ)",
                ));
            }
            for env in envs {
                sims.extend(default_grid(env).iter().map(|n| n.to_string()));
            }
        }
        sims.push("adaptive".into());
    }
    Ok(sims)
}

pub use crate::grid::Sims;

/// The default n_MCTS grid of an environment family (the thesis's chapter-4 ranges).
pub fn default_grid(env: &str) -> Vec<u32> {
    let base = env.trim().to_ascii_lowercase();
    let base = base.strip_suffix("-norm").unwrap_or(&base);
    match base {
        "cartpole" => vec![4, 8, 16, 32, 64],
        "mountaincar" | "racecar" => vec![16, 32, 64, 128],
        "acrobot" => vec![8, 16, 32, 64, 128],
        _ => vec![8, 16, 32, 64],
    }
}

/// What a sweep runs: the grid and the settings every cell shares.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct SweepSpec {
    /// The command line that made it (for `report.md`).
    #[serde(default)]
    pub command: String,
    /// Environment families (`cartpole`, ...; not `-norm`: that is the `reward-norm` variant).
    pub envs: Vec<String>,
    /// n_MCTS values (and/or `adaptive`); empty: each environment's [`default_grid`].
    #[serde(default)]
    pub sims: Vec<String>,
    /// The tree-policy variants.
    pub variants: Vec<Variant>,
    /// Seeds, one cell each per environment x n_MCTS x variant.
    pub seeds: Vec<u64>,
    /// Every cell's budget: wall-clock seconds or simulations.
    pub budget: Budget,
    /// CPU threads per cell (0: cores / jobs, at least 1).
    #[serde(default)]
    pub threads: usize,
    /// Decisions per episode for every cell; `None`: each environment's default.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub episode_limit: Option<usize>,
    /// A TOML document applied to every cell's preset before the grid's own settings.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub overrides: Option<String>,
}

/// One cell of the grid.
#[derive(Clone, Debug, PartialEq)]
pub struct Cell {
    /// Position in [`SweepSpec::cells`] (what `--cell K` names).
    pub index: usize,
    /// Environment family (`cartpole`).
    pub env: String,
    /// The n_MCTS setting.
    pub sims: Sims,
    /// The tree-policy variant.
    pub variant: Variant,
    /// The run's seed.
    pub seed: u64,
}

impl Cell {
    /// The cell's folder name: `<env>-<variant>-n<N>|adaptive-s<seed>`.
    pub fn name(&self) -> String {
        let sims = match self.sims {
            Sims::Fixed(n) => format!("n{n}"),
            other => other.to_string(),
        };
        format!("{}-{}-{}-s{}", self.env, self.variant, sims, self.seed)
    }
}

impl SweepSpec {
    /// The grid, environment-major, then variant, then n_MCTS (adaptive last), then seed.
    pub fn cells(&self) -> Result<Vec<Cell>> {
        if self.envs.is_empty() || self.variants.is_empty() || self.seeds.is_empty() {
            return Err(Error::config(
                "a sweep needs at least one environment, one variant and one seed",
            ));
        }
        let mut cells = vec![];
        for env in &self.envs {
            let (spec, reward) = crate::env::lookup(env)?;
            if reward != crate::RewardVariant::Raw {
                return Err(Error::config(format!(
                    "sweep environment `{env}`: give the family (`{}`); the normalized reward is the `reward-norm` variant",
                    spec.name
                )));
            }
            let mut sims: Vec<Sims> = if self.sims.is_empty() {
                default_grid(spec.name)
                    .into_iter()
                    .map(Sims::Fixed)
                    .collect()
            } else {
                self.sims.iter().map(|s| s.parse()).collect::<Result<_>>()?
            };
            sims.sort();
            sims.dedup();
            for &variant in &self.variants {
                for &s in &sims {
                    for &seed in &self.seeds {
                        cells.push(Cell {
                            index: cells.len(),
                            env: spec.name.to_string(),
                            sims: s,
                            variant,
                            seed,
                        });
                    }
                }
            }
        }
        Ok(cells)
    }

    /// Threads per cell for `jobs` parallel cells.
    pub fn threads_for(&self, jobs: usize) -> usize {
        if self.threads > 0 {
            return self.threads;
        }
        let cores = std::thread::available_parallelism().map_or(1, |n| n.get());
        (cores / jobs.max(1)).max(1)
    }

    /// The training config of a cell.
    pub fn config(&self, cell: &Cell, threads: usize) -> Result<TrainConfig> {
        let (env, preset) = cell.variant.resolve(&cell.env);
        let mut cfg = TrainConfig::preset(&env, preset)?;
        if let Some(text) = &self.overrides {
            cfg = cfg.with_toml(text, "the sweep's --config")?;
        }
        match cell.sims {
            Sims::Fixed(n) => cfg.search.simulations = crate::search::Simulations::Fixed { n },
            Sims::Adaptive => {
                // Fig. 4-11 adapts both: n_MCTS (4-1) and the policy-target temperature (4-2).
                cfg.make_adaptive()?;
                cfg.search.temperature = crate::search::Temperature::Adaptive {
                    baseline: crate::search::Baseline::AllHistory,
                };
            }
            Sims::AdaptiveN => cfg.make_adaptive()?,
        }
        cfg.budget = self.budget;
        cfg.seed = cell.seed;
        cfg.threads = threads;
        if self.episode_limit.is_some() {
            cfg.episode_limit = self.episode_limit;
        }
        cfg.validate()?;
        Ok(cfg)
    }
}

/// The folder of a cell.
pub fn cell_dir(sweep_dir: &Path, cell: &Cell) -> PathBuf {
    sweep_dir.join("cells").join(cell.name())
}

/// A cell is finished when its `summary.json` exists.
pub fn is_finished(dir: &Path) -> bool {
    dir.join("summary.json").is_file()
}

/// Packs the records of every finished cell under `dir` (a sweep folder, a `grove reproduce`
/// output, or any folder above them): each `episodes.csv` beside a `summary.json` becomes
/// `episodes.csv.gz` (`report::pack_record`), which every reader reads as the plain file. Cells
/// still running are left as they are. Returns (files packed, bytes before, bytes after).
pub fn pack(dir: &Path) -> Result<(usize, u64, u64)> {
    let mut todo = vec![dir.to_path_buf()];
    let (mut files, mut before, mut after) = (0, 0, 0);
    while let Some(d) = todo.pop() {
        let entries = std::fs::read_dir(&d)
            .map_err(|e| Error::io(format!("reading the folder {}", d.display()), e))?;
        let mut subdirs: Vec<PathBuf> = entries
            .flatten()
            .map(|e| e.path())
            .filter(|p| p.is_dir())
            .collect();
        subdirs.sort();
        todo.extend(subdirs.into_iter().rev());
        let csv = d.join("episodes.csv");
        if is_finished(&d) && csv.is_file() {
            let size = |p: &Path| std::fs::metadata(p).map_or(0, |m| m.len());
            before += size(&csv);
            report::pack_record(&csv)?;
            after += size(&report::packed_path(&csv));
            files += 1;
        }
    }
    Ok((files, before, after))
}

/// How to run a sweep.
#[derive(Clone, Debug, Default)]
pub struct RunOptions {
    /// Cells at once (at least 1).
    pub jobs: usize,
    /// Run only this cell (an index into [`SweepSpec::cells`]).
    pub only: Option<usize>,
    /// Run the cells in an order shuffled by this seed (so slow phases of the machine do not
    /// line up with one arm); `None`: grid order.
    pub shuffle: Option<u64>,
}

/// What [`run`] reports as it goes (from the cells' threads).
#[derive(Clone, Debug)]
pub enum Event<'a> {
    /// Before any cell runs: the cells to run now and those already finished.
    Plan {
        /// Cells to run now.
        todo: usize,
        /// Cells already finished (skipped).
        finished: usize,
    },
    /// A finished cell that is not run again.
    Skipped {
        /// The finished cell.
        cell: &'a Cell,
    },
    /// A cell another process is running now (its lock is held), left to it.
    Busy {
        /// The cell.
        cell: &'a Cell,
    },
    /// A cell begins to run.
    Started {
        /// The cell.
        cell: &'a Cell,
    },
    /// After every episode of a running cell: the fraction of its budget spent.
    Progress {
        /// The cell.
        cell: &'a Cell,
        /// Fraction of its budget spent, in [0, 1].
        spent: f64,
        /// Mean return of its last 20 episodes.
        mean20: f64,
    },
    /// A cell finished and wrote its `summary.json`.
    Finished {
        /// The cell.
        cell: &'a Cell,
        /// Its summary.
        summary: &'a Summary,
    },
    /// A cell failed (the others still run).
    Failed {
        /// The cell.
        cell: &'a Cell,
        /// The error, as text.
        error: &'a str,
    },
}

/// The end of [`run`].
#[derive(Clone, Debug, Default)]
pub struct Outcome {
    /// Cells that ran to the end now.
    pub ran: usize,
    /// Cells skipped as already finished.
    pub skipped: usize,
    /// Cells left to another process that was running them (their lock was held).
    pub busy: usize,
    /// `(cell name, error)` of the cells that failed (the others still ran).
    pub failed: Vec<(String, String)>,
}

impl Outcome {
    /// `N cell(s) failed: name: error; ...`, or `None` when none failed.
    pub fn failures(&self) -> Option<String> {
        if self.failed.is_empty() {
            return None;
        }
        let each: Vec<String> = self
            .failed
            .iter()
            .map(|(c, e)| format!("{c}: {e}"))
            .collect();
        Some(format!(
            "{} cell(s) failed: {}",
            self.failed.len(),
            each.join("; ")
        ))
    }
}

/// Runs the cells of `spec` that are not finished into `dir` (writing `sweep.toml` there), up to
/// `opts.jobs` at a time, each on its own thread. A failing cell does not stop the others; see
/// [`Outcome::failed`]. Does not merge: call [`merge()`] when every cell is done.
pub fn run(
    spec: &SweepSpec,
    dir: &Path,
    opts: &RunOptions,
    on_event: &(dyn Fn(&Event) + Sync),
) -> Result<Outcome> {
    let cells = spec.cells()?;
    let jobs = opts.jobs.max(1);
    let threads = spec.threads_for(jobs);
    let selected: Vec<&Cell> = match opts.only {
        Some(k) => vec![cells.get(k).ok_or_else(|| {
            Error::config(format!(
                "--cell {k} is out of range: this sweep has {} cells (0..={})",
                cells.len(),
                cells.len().saturating_sub(1)
            ))
        })?],
        None => cells.iter().collect(),
    };
    // Every config first: a bad setting fails before any work.
    let mut todo: Vec<(&Cell, TrainConfig)> = vec![];
    let mut finished: Vec<&Cell> = vec![];
    for &cell in &selected {
        let cfg = spec.config(cell, threads)?;
        let cdir = cell_dir(dir, cell);
        if is_finished(&cdir) {
            check_same_config(&cdir, &cfg)?;
            finished.push(cell);
        } else {
            todo.push((cell, cfg));
        }
    }
    if let Some(seed) = opts.shuffle {
        // Fisher-Yates with the counter-based generator.
        for i in (1..todo.len()).rev() {
            let j = (crate::rng::mix64(seed ^ (i as u64).wrapping_mul(0x9e37_79b9))
                % (i as u64 + 1)) as usize;
            todo.swap(i, j);
        }
    }
    report::create_dir(&dir.join("cells"))?;
    write_spec(spec, dir)?;
    on_event(&Event::Plan {
        todo: todo.len(),
        finished: finished.len(),
    });
    for cell in &finished {
        on_event(&Event::Skipped { cell });
    }
    let next = AtomicUsize::new(0);
    let (ran, busy, late) = (
        AtomicUsize::new(0),
        AtomicUsize::new(0),
        AtomicUsize::new(0),
    );
    let failed = Mutex::new(Vec::<(String, String)>::new());
    // A failed cell: reported, and remembered for the outcome; the other cells go on.
    let fail = |cell: &Cell, e: Error| {
        let msg = e.to_string();
        on_event(&Event::Failed { cell, error: &msg });
        failed
            .lock()
            .unwrap_or_else(|p| p.into_inner())
            .push((cell.name(), msg));
    };
    std::thread::scope(|scope| {
        for _ in 0..jobs.min(todo.len()) {
            scope.spawn(|| {
                loop {
                    // A stop request (crate::interrupt): no new cell starts.
                    if crate::interrupt::requested() {
                        break;
                    }
                    let i = next.fetch_add(1, Ordering::SeqCst);
                    let Some((cell, cfg)) = todo.get(i) else {
                        break;
                    };
                    // One writer per cell: another process (a second sweep on this folder, a
                    // resubmitted array task) may hold it; the OS drops the lock if it dies.
                    let lock = match lock_cell(dir, cell) {
                        Ok(Some(lock)) => lock,
                        Ok(None) => {
                            busy.fetch_add(1, Ordering::SeqCst);
                            on_event(&Event::Busy { cell });
                            continue;
                        }
                        Err(e) => {
                            fail(cell, e);
                            continue;
                        }
                    };
                    if is_finished(&cell_dir(dir, cell)) {
                        // Finished by another process since this one looked.
                        late.fetch_add(1, Ordering::SeqCst);
                        on_event(&Event::Skipped { cell });
                        drop(lock);
                        continue;
                    }
                    on_event(&Event::Started { cell });
                    let result = run_cell(cell, cfg.clone(), &cell_dir(dir, cell), on_event);
                    drop(lock);
                    match result {
                        Ok(summary) => {
                            ran.fetch_add(1, Ordering::SeqCst);
                            on_event(&Event::Finished {
                                cell,
                                summary: &summary,
                            })
                        }
                        Err(e) => fail(cell, e),
                    }
                }
            });
        }
    });
    let failed = failed.into_inner().unwrap_or_else(|p| p.into_inner());
    Ok(Outcome {
        ran: ran.into_inner(),
        skipped: finished.len() + late.into_inner(),
        busy: busy.into_inner(),
        failed,
    })
}

/// Takes cell `cell`'s lock (`cells/<name>.lock`, an exclusive advisory lock held while the cell
/// runs and released by the OS when its process ends, killed or not); `None` if another process
/// holds it.
fn lock_cell(dir: &Path, cell: &Cell) -> Result<Option<std::fs::File>> {
    let path = dir.join("cells").join(format!("{}.lock", cell.name()));
    let file = std::fs::OpenOptions::new()
        .create(true)
        .truncate(false)
        .write(true)
        .open(&path)
        .map_err(|e| Error::io(format!("opening the cell lock {}", path.display()), e))?;
    match file.try_lock() {
        Ok(()) => Ok(Some(file)),
        Err(std::fs::TryLockError::WouldBlock) => Ok(None),
        Err(std::fs::TryLockError::Error(e)) => {
            Err(Error::io(format!("locking {}", path.display()), e))
        }
    }
}

/// One cell from scratch: an unfinished folder left by a killed sweep is removed first.
fn run_cell(
    cell: &Cell,
    cfg: TrainConfig,
    cdir: &Path,
    on_event: &(dyn Fn(&Event) + Sync),
) -> Result<Summary> {
    if cdir.exists() {
        std::fs::remove_dir_all(cdir).map_err(|e| {
            Error::io(
                format!("removing the unfinished cell {}", cdir.display()),
                e,
            )
        })?;
    }
    let mut trainer = Trainer::new_in(cfg, cdir)?;
    trainer.run(|p| {
        on_event(&Event::Progress {
            cell,
            spent: p.spent,
            mean20: p.mean20,
        })
    })
}

/// A finished cell must have been made by the same settings (threads aside), or its results would
/// be mixed with another sweep's.
fn check_same_config(cdir: &Path, cfg: &TrainConfig) -> Result<()> {
    let path = cdir.join("config.toml");
    let text = std::fs::read_to_string(&path)
        .map_err(|e| Error::io(format!("reading {}", path.display()), e))?;
    let mut old: TrainConfig =
        toml::from_str(&text).map_err(|e| Error::config(format!("{}: {e}", path.display())))?;
    old.threads = cfg.threads;
    if &old != cfg {
        return Err(Error::config(format!(
            "{} finished with different settings (e.g. another budget or --config) than this sweep asks for; \
             use another --out, or delete that cell folder to rerun it",
            cdir.display()
        )));
    }
    Ok(())
}

/// `sweep.toml`: the spec, written atomically (array tasks of one sweep may write it at once).
fn write_spec(spec: &SweepSpec, dir: &Path) -> Result<()> {
    let text = toml::to_string_pretty(spec)
        .map_err(|e| Error::config(format!("serializing the sweep: {e}")))?;
    crate::report::write_atomic(&dir.join("sweep.toml"), text.as_bytes())
}

/// Reads `DIR/sweep.toml` if there is one.
pub fn read_spec(dir: &Path) -> Result<Option<SweepSpec>> {
    let path = dir.join("sweep.toml");
    if !path.is_file() {
        return Ok(None);
    }
    let text = std::fs::read_to_string(&path)
        .map_err(|e| Error::io(format!("reading {}", path.display()), e))?;
    toml::from_str(&text)
        .map(Some)
        .map_err(|e| Error::config(format!("{}: {e}", path.display())))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sims_for_adds_adaptive_over_the_default_grid() {
        let one = vec!["acrobot".to_string()];
        assert_eq!(sims_for(&one, &["4".into()], false).unwrap(), vec!["4"]);
        assert_eq!(
            sims_for(&one, &[], true).unwrap(),
            vec!["8", "16", "32", "64", "128", "adaptive"]
        );
        let two = vec!["acrobot".to_string(), "cartpole".to_string()];
        let e = sims_for(&two, &[], true).unwrap_err().to_string();
        assert!(e.contains("explicit n_mcts list"), "{e}");
        assert_eq!(
            sims_for(&two, &["8".into()], true).unwrap(),
            vec!["8", "adaptive"]
        );
    }
}
