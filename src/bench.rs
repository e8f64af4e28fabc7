//! `grove bench`: simulations per second of one search over B fresh roots, for every combination
//! of backend x preset x network x B x n_MCTS, with where the time goes (phase shares) and plots.
//!
//! A case is timed as: one warm-up search, then `repeats` timed searches (each over the same B fresh
//! root states: `plan` resets the trees), then one more with phase profiling on (its phases run
//! unfused, or one kernel per submission on the GPU, so it is kept out of the timings).
//! `sims_per_s` = B x n_MCTS / median seconds: simulations summed over trees, per second of wall
//! clock.

use crate::backend::ExecutorInfo;
use crate::backend::gpu::AdapterChoice;
use crate::env::BatchEnv;
use crate::env::game2048;
use crate::error::{Error, Result};
use crate::eval::{Evaluator, UniformEvaluator};
use crate::eval::{EvaluatorKind, EvaluatorSpec, Mlp};
use crate::forest::{Forest, Shape};
use crate::model::{ChanceEnvModel, MuZeroModel, MuZeroShape};
use crate::planner::{Backend, BackendChoice, Planner};
use crate::report::{self, plot};
use crate::search::{SearchConfig, Simulations};
use serde::Serialize;
use std::path::{Path, PathBuf};
use std::sync::Arc;

/// The leaf evaluator of a case.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum NetKind {
    /// pi = 1/A, V = 0: the search and environment alone.
    Uniform,
    /// The two-headed MLP (observation -> h -> h -> A logits + value, ELU), seeded init.
    Mlp,
    /// A learned model instead of the environment: [`crate::model::MuZeroModel`] (three networks
    /// of two h-unit layers, embeddings of [`MUZERO_EMBEDDING`]), seeded init; the roots are the
    /// representation of the environment's start observations. CPU only.
    MuZero,
}

/// The network kind of `grove bench --model NAME`: a learned model (only `muzero`).
pub fn model_net(name: &str) -> Result<NetKind> {
    match name.parse::<NetKind>() {
        Ok(NetKind::MuZero) => Ok(NetKind::MuZero),
        _ => Err(Error::config(format!(
            "unknown model `{name}`; valid: muzero (use --net for evaluators)"
        ))),
    }
}

/// E of the bench's MuZero model.
pub const MUZERO_EMBEDDING: usize = 32;

impl std::str::FromStr for NetKind {
    type Err = Error;
    /// The evaluators the bench times, by the library's names (`eval::EvaluatorKind`).
    fn from_str(s: &str) -> Result<Self> {
        if s.eq_ignore_ascii_case("muzero") {
            return Ok(NetKind::MuZero);
        }
        match s.parse::<EvaluatorKind>() {
            Ok(EvaluatorKind::Uniform) => Ok(NetKind::Uniform),
            Ok(EvaluatorKind::Mlp) => Ok(NetKind::Mlp),
            _ => Err(Error::config(format!(
                "unknown network `{s}`; valid: mlp, uniform, muzero"
            ))),
        }
    }
}

impl NetKind {
    /// The evaluator spec the bench builds (h = `hidden`, ELU, seed 0).
    fn spec(self, hidden: usize) -> EvaluatorSpec {
        let kind = match self {
            NetKind::Uniform | NetKind::MuZero => EvaluatorKind::Uniform,
            NetKind::Mlp => EvaluatorKind::Mlp,
        };
        EvaluatorSpec {
            hidden: Some(hidden),
            ..EvaluatorSpec::new(kind)
        }
    }
}

/// `grove bench --env 2048`: the game searched with chance nodes (not a registered environment).
pub const GAME2048: &str = "2048";

/// What to measure.
#[derive(Clone, Debug)]
pub struct BenchSpec {
    /// Environment name (as `grove envs` lists them), or [`GAME2048`].
    pub env: String,
    /// B values: trees searched together, one case each.
    pub batches: Vec<usize>,
    /// n_MCTS values: simulations per tree per search, one case each.
    pub sims: Vec<u32>,
    /// Leaf evaluators, one case each.
    pub nets: Vec<NetKind>,
    /// h of the MLP.
    pub hidden: usize,
    /// Backends, one case each.
    pub backends: Vec<BackendChoice>,
    /// Which wgpu adapter the GPU backend takes.
    pub adapter: AdapterChoice,
    /// Timed searches per case (the median is reported).
    pub repeats: usize,
    /// CPU threads (0: one per core).
    pub threads: usize,
    /// Search presets, one case each (`thesis` by default; e.g. `thesis,gumbel` compares the two in
    /// one run).
    pub presets: Vec<String>,
}

impl BenchSpec {
    /// Checks every value before any case runs.
    pub fn validate(&self) -> Result<()> {
        if self.env == GAME2048 {
            if self.nets.contains(&NetKind::MuZero) {
                return Err(Error::config(
                    "--env 2048 is searched with chance nodes over the game itself: use --net uniform or mlp, not muzero",
                ));
            }
        } else {
            crate::env::lookup(&self.env)?;
        }
        for p in &self.presets {
            SearchConfig::preset(p)?;
        }
        let empty = |what: &str| Error::config(format!("--{what} needs at least one value"));
        if self.batches.is_empty() {
            return Err(empty("batch"));
        }
        if self.sims.is_empty() {
            return Err(empty("sims"));
        }
        if self.nets.is_empty() {
            return Err(empty("net"));
        }
        if self.backends.is_empty() {
            return Err(empty("backend"));
        }
        if self.presets.is_empty() {
            return Err(empty("preset"));
        }
        if let Some(b) = self.batches.iter().find(|&&b| b == 0) {
            return Err(Error::config(format!("--batch {b}: B must be at least 1")));
        }
        if self.sims.contains(&0) {
            return Err(Error::config("--sims 0: n_MCTS must be at least 1"));
        }
        if self.repeats == 0 {
            return Err(Error::config("--repeats must be at least 1"));
        }
        if self.nets.iter().any(|n| *n != NetKind::Uniform) && self.hidden == 0 {
            return Err(Error::config("--hidden must be at least 1"));
        }
        Ok(())
    }

    /// Cases in the order they run: backend, preset, network, B, n_MCTS.
    pub fn cases(&self) -> usize {
        self.backends.len()
            * self.presets.len()
            * self.nets.len()
            * self.batches.len()
            * self.sims.len()
    }
}

/// One measured combination (one JSON line of `bench.jsonl`).
#[derive(Clone, Debug, Serialize)]
pub struct BenchRow {
    /// `cpu` or `gpu`.
    pub backend: String,
    /// The wgpu adapter (GPU backend), or `null`.
    pub adapter: Option<String>,
    /// The GPU backend's forest layout (`rows` or `blocked`, `GROVE_GPU_LAYOUT`), or `null`.
    pub gpu_layout: Option<String>,
    /// The GPU backend's MLP kernel (`tiled`, `lanes`, `rows` or `per-tree`, `GROVE_GPU_MLP`), or `null`.
    pub gpu_mlp: Option<String>,
    /// Environment name.
    pub env: String,
    /// The search preset.
    pub preset: String,
    /// B: trees searched together.
    pub batch: usize,
    /// n_MCTS: simulations per tree.
    pub sims: u32,
    /// `uniform` or `mlp`.
    pub net: String,
    /// h (0 for `uniform`).
    pub hidden: usize,
    /// CPU threads of the search (and of the MLP on the CPU backend).
    pub threads: usize,
    /// B x n_MCTS / median_s.
    pub sims_per_s: f64,
    /// Median seconds of one timed search over the `repeats`.
    pub median_s: f64,
    /// Fastest of the timed searches, in seconds.
    pub min_s: f64,
    /// Slowest of the timed searches, in seconds.
    pub max_s: f64,
    /// Timed searches (the median is over these).
    pub repeats: usize,
    /// Share of select (tree policy) in the profiled search's time; the five shares sum to 1.
    pub select: f64,
    /// Share of expand (environment steps and new nodes).
    pub expand: f64,
    /// Share of evaluate (evaluator calls with gather and scatter).
    pub evaluate: f64,
    /// Share of backup.
    pub backup: f64,
    /// Share of everything else (steps 1 and 4, uploads, readbacks).
    pub other: f64,
    /// FLOP of one MLP forward row (2 per multiply-add), 0 for `uniform`.
    pub flop_per_leaf: usize,
    /// B x n_MCTS x flop_per_leaf over the profiled search's evaluate time, in GFLOP/s (an upper
    /// estimate of the rate: terminal leaves are not evaluated); 0 for `uniform`.
    pub eval_gflop_s: f64,
    /// Bytes of the forest's arrays per tree (`Forest::bytes_for` over B): capacity x bytes per
    /// node, what both executors allocate for the search arrays.
    pub forest_bytes_per_tree: f64,
    /// Bytes of the nodes the trees hold after a search (mean nodes per tree x bytes per node).
    pub held_bytes_per_tree: f64,
    /// The process's resident memory after the case (VmRSS, bytes; 0 where the OS does not say).
    pub resident_bytes: u64,
    /// The machine (cores, CPU model).
    pub machine: String,
}

/// Runs every case of `spec`, calling `progress` after each (done, total, the row or why it was
/// skipped). A backend that cannot start (no adapter, a forest larger than the adapter allows) is
/// reported through `progress` and skipped; it is an error only when no case could run.
pub fn run(
    spec: &BenchSpec,
    mut progress: impl FnMut(usize, usize, std::result::Result<&BenchRow, &Error>),
) -> Result<Vec<BenchRow>> {
    spec.validate()?;
    // 2048 is not a `BatchEnv`: its chance nodes run through `model::ChanceEnvModel`.
    let env: Option<Arc<dyn BatchEnv>> = match spec.env.as_str() {
        GAME2048 => None,
        name => Some(Arc::from(crate::env::make(name)?)),
    };
    let machine = report::machine();
    let total = spec.cases();
    let mut rows = Vec::new();
    let mut first_error = None;
    let mut done = 0;
    for (&backend, preset) in spec
        .backends
        .iter()
        .flat_map(|b| spec.presets.iter().map(move |p| (b, p)))
    {
        for &net in &spec.nets {
            let mlp = match (net, &env) {
                (NetKind::Uniform | NetKind::MuZero, _) => None,
                (NetKind::Mlp, Some(env)) => Some(net.spec(spec.hidden).mlp(env.as_ref())?),
                (NetKind::Mlp, None) => Some(net.spec(spec.hidden).mlp_for(
                    game2048::CELLS,
                    game2048::ACTIONS,
                    GAME2048,
                )?),
            };
            for &b in &spec.batches {
                for &n in &spec.sims {
                    crate::interrupt::check(|| {
                        format!("bench stopped after {done} of {total} cases")
                    })?;
                    let row = case(
                        spec,
                        preset,
                        &env,
                        backend,
                        net,
                        mlp.as_ref(),
                        b,
                        n,
                        &machine,
                    );
                    done += 1;
                    match row {
                        Ok(row) => {
                            progress(done, total, Ok(&row));
                            rows.push(row);
                        }
                        Err(e) => {
                            progress(done, total, Err(&e));
                            first_error.get_or_insert(e);
                        }
                    }
                }
            }
        }
    }
    match (rows.is_empty(), first_error) {
        (true, Some(e)) => Err(e),
        _ => Ok(rows),
    }
}

/// One case: warm-up, `repeats` timed searches, one profiled search.
#[allow(clippy::too_many_arguments)]
fn case(
    spec: &BenchSpec,
    preset: &str,
    env: &Option<Arc<dyn BatchEnv>>,
    backend: BackendChoice,
    net: NetKind,
    mlp: Option<&Mlp>,
    b: usize,
    n: u32,
    machine: &str,
) -> Result<BenchRow> {
    // Every timed search starts from fresh roots and none advances, so no tree keeps a subtree:
    // without reuse the forest is sized for one search (n + 1 nodes per tree).
    let cfg = SearchConfig {
        simulations: Simulations::Fixed { n },
        tree_reuse: false,
        ..SearchConfig::preset(preset)?
    };
    let evaluator: Box<dyn Evaluator> = match mlp {
        Some(m) => Box::new(m.clone()),
        None => Box::new(UniformEvaluator),
    };
    let keys: Vec<u64> = (0..b as u64).collect();
    let Some(env) = env else {
        let model = ChanceEnvModel::new(Arc::new(game2048::Game2048), evaluator);
        let backend = Backend::from_choice(backend, spec.adapter);
        let planner =
            Planner::for_stochastic_on(backend, Box::new(model), cfg, keys, spec.threads)?;
        let flop = mlp.map_or(0, |m| m.flops_per_row());
        let roots = game2048::midgame_boards(b, 40, 0);
        return measure(spec, planner, &roots, preset, net, b, n, flop, machine);
    };
    let mut roots = vec![0.0; b * env.state_size()];
    env.reset(0, &mut roots)?;
    let (searcher, flop) = if net == NetKind::MuZero {
        let model = MuZeroModel::new(muzero_shape(env.as_ref(), spec.hidden), 0)?;
        let mut obs = vec![0.0; b * env.obs_size()];
        env.observe(&roots, &mut obs)?;
        roots = model.represent(&obs)?;
        let flop = muzero_flops(model.shape());
        (
            Planner::for_model_on(
                Backend::from_choice(backend, spec.adapter),
                Box::new(model),
                cfg,
                keys,
                spec.threads,
            )?,
            flop,
        )
    } else {
        let planner = Planner::on(
            Backend::from_choice(backend, spec.adapter),
            env.clone(),
            evaluator,
            cfg,
            keys,
            spec.threads,
        )?;
        (planner, mlp.map_or(0, |m| m.flops_per_row()))
    };
    measure(spec, searcher, &roots, preset, net, b, n, flop, machine)
}

/// Times `searcher` on `roots`: warm-up, `repeats` timed searches, one profiled search.
#[allow(clippy::too_many_arguments)]
fn measure(
    spec: &BenchSpec,
    mut searcher: Planner,
    roots: &[f32],
    preset: &str,
    net: NetKind,
    b: usize,
    n: u32,
    flop: usize,
    machine: &str,
) -> Result<BenchRow> {
    let (backend_name, gpu, threads) = match searcher.executor() {
        ExecutorInfo::Cpu { threads } => ("cpu", None, threads),
        ExecutorInfo::Gpu {
            adapter,
            layout,
            mlp_kernel,
        } => ("gpu", Some((adapter, layout, mlp_kernel)), 0),
    };
    searcher.plan(roots)?;
    let mut times = Vec::with_capacity(spec.repeats);
    for _ in 0..spec.repeats {
        let t0 = std::time::Instant::now();
        searcher.plan(roots)?;
        times.push(t0.elapsed().as_secs_f64());
    }
    searcher.set_profiling(true);
    let held = searcher
        .plan(roots)?
        .tree_nodes
        .iter()
        .map(|&k| k as f64)
        .sum::<f64>();
    let shape = searcher.shape();
    let forest_bytes = Forest::bytes_for(shape) as f64;
    let tree_bytes = |capacity| {
        Forest::bytes_for(Shape {
            trees: 1,
            capacity,
            ..shape
        })
    };
    let node_bytes = (tree_bytes(2) - tree_bytes(1)) as f64;
    let phases = searcher.phase_times().unwrap_or_default();
    searcher.set_profiling(false);
    times.sort_by(f64::total_cmp);
    let median = times[times.len() / 2];
    let sims = b as f64 * n as f64;
    let [select, expand, evaluate, backup, other] = phases.shares();
    let (adapter, gpu_layout, gpu_mlp) = match gpu {
        Some((adapter, layout, mlp)) => (Some(adapter), Some(layout.into()), Some(mlp.into())),
        None => (None, None, None),
    };
    Ok(BenchRow {
        backend: backend_name.into(),
        adapter,
        gpu_layout,
        gpu_mlp,
        env: spec.env.clone(),
        preset: preset.to_string(),
        batch: b,
        sims: n,
        net: match net {
            NetKind::Uniform => "uniform",
            NetKind::Mlp => "mlp",
            NetKind::MuZero => "muzero",
        }
        .into(),
        hidden: match net {
            NetKind::Uniform => 0,
            _ => spec.hidden,
        },
        threads,
        sims_per_s: sims / median,
        median_s: median,
        min_s: times[0],
        max_s: times[times.len() - 1],
        repeats: times.len(),
        select,
        expand,
        evaluate,
        backup,
        other,
        flop_per_leaf: flop,
        eval_gflop_s: if phases.evaluate > 0.0 && flop > 0 {
            sims * flop as f64 / phases.evaluate / 1e9
        } else {
            0.0
        },
        forest_bytes_per_tree: forest_bytes / b as f64,
        held_bytes_per_tree: held * node_bytes / b as f64,
        resident_bytes: report::resident_bytes(),
        machine: machine.into(),
    })
}

/// The bench's MuZero model for `env`: O and A from it, E = [`MUZERO_EMBEDDING`], h = `hidden`,
/// discount 1 (`scripts/mctx-bench.py` builds the same three networks in JAX).
pub fn muzero_shape(env: &dyn BatchEnv, hidden: usize) -> MuZeroShape {
    MuZeroShape {
        obs: env.obs_size(),
        embedding: MUZERO_EMBEDDING,
        hidden,
        actions: env.num_actions(),
        discount: 1.0,
    }
}

/// FLOP of one wave row of a MuZero model (dynamics then prediction), 2 per multiply-add.
fn muzero_flops(s: MuZeroShape) -> usize {
    let (e, h, a) = (s.embedding, s.hidden, s.actions);
    2 * ((e + a) * h + h * h + h * (e + 1) + e * h + h * h + h * (a + 1))
}

/// The rows as an aligned text table (one line per case).
pub fn table(rows: &[BenchRow]) -> String {
    let mut out = format!(
        "{:<4} {:<13} {:<9} {:>6} {:>5} {:>12} {:>10} {:>10}   {:>6} {:>6} {:>6} {:>6} {:>6}  {:>8}  {:>15}\n",
        "be",
        "preset",
        "net",
        "B",
        "n",
        "sims/s",
        "median ms",
        "min-max",
        "select",
        "expand",
        "eval",
        "backup",
        "other",
        "GFLOP/s",
        "B/tree held/all"
    );
    for r in rows {
        let net = net_label(r);
        out.push_str(&format!(
            "{:<4} {:<13} {:<9} {:>6} {:>5} {:>12} {:>10.3} {:>10}   {:>5.1}% {:>5.1}% {:>5.1}% {:>5.1}% {:>5.1}%  {:>8}  {:>15}\n",
            r.backend,
            r.preset,
            net,
            r.batch,
            r.sims,
            si(r.sims_per_s),
            r.median_s * 1e3,
            format!("{:.2}-{:.2}", r.min_s * 1e3, r.max_s * 1e3),
            100.0 * r.select,
            100.0 * r.expand,
            100.0 * r.evaluate,
            100.0 * r.backup,
            100.0 * r.other,
            if r.eval_gflop_s > 0.0 {
                format!("{:.1}", r.eval_gflop_s)
            } else {
                "-".into()
            },
            format!(
                "{}/{}",
                si(r.held_bytes_per_tree),
                si(r.forest_bytes_per_tree)
            ),
        ));
    }
    out
}

/// `4.97M`, `480k`.
fn si(x: f64) -> String {
    if x >= 1e6 {
        format!("{:.2}M", x / 1e6)
    } else if x >= 1e3 {
        format!("{:.1}k", x / 1e3)
    } else {
        format!("{x:.1}")
    }
}

/// Writes `dir/bench.jsonl` (one line per row) and `dir/bench.png` / `.svg` (simulations per
/// second against B, one line per backend x preset x network x n_MCTS, min-max bars); returns the
/// files.
pub fn write_records(rows: &[BenchRow], dir: &Path) -> Result<Vec<PathBuf>> {
    report::create_dir(dir)?;
    let mut jsonl = String::new();
    for r in rows {
        let line = serde_json::to_string(r)
            .map_err(|e| Error::config(format!("serializing a bench row: {e}")))?;
        jsonl.push_str(&line);
        jsonl.push('\n');
    }
    let path = dir.join("bench.jsonl");
    report::write_atomic(&path, jsonl.as_bytes())?;
    let mut files = vec![path];
    files.extend(plot_rows(rows, &dir.join("bench"))?);
    Ok(files)
}

fn plot_rows(rows: &[BenchRow], stem: &Path) -> Result<Vec<PathBuf>> {
    let mut series: Vec<plot::PointSeries> = Vec::new();
    let mut keys: Vec<(String, String, String, u32)> = Vec::new();
    for r in rows {
        let key = (r.backend.clone(), r.preset.clone(), net_label(r), r.sims);
        if !keys.contains(&key) {
            keys.push(key);
        }
    }
    let presets = keys.iter().any(|k| k.1 != keys[0].1);
    for (backend, preset, net, n) in &keys {
        let mut pts: Vec<&BenchRow> = rows
            .iter()
            .filter(|r| {
                &r.backend == backend && &r.preset == preset && &net_label(r) == net && r.sims == *n
            })
            .collect();
        pts.sort_by_key(|r| r.batch);
        let sims = |r: &BenchRow, s: f64| r.batch as f64 * r.sims as f64 / s;
        series.push(plot::PointSeries {
            name: if presets {
                format!("{backend} {preset} {net} n={n}")
            } else {
                format!("{backend} {net} n={n}")
            },
            points: pts.iter().map(|r| (r.batch as f64, r.sims_per_s)).collect(),
            errors: pts
                .iter()
                .map(|r| (r.batch as f64, sims(r, r.max_s), sims(r, r.min_s)))
                .collect(),
            line: true,
            size: 4,
            alpha: 1.0,
            ..Default::default()
        });
    }
    let env = rows.first().map_or("", |r| r.env.as_str());
    plot::scatter_chart(
        &plot::ScatterChart {
            title: format!("grove bench: one search of n_MCTS simulations per tree, {env}"),
            x_label: "trees searched together B (log2 axis)".into(),
            y_label: "simulations per second (summed over trees, log axis)".into(),
            series,
            log2_x: true,
            log10_y: true,
        },
        stem,
    )
}

fn net_label(r: &BenchRow) -> String {
    match r.net.as_str() {
        "mlp" | "muzero" => format!("{} h={}", r.net, r.hidden),
        other => other.to_string(),
    }
}
