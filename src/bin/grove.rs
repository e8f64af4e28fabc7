//! The `grove` command line. Every command writes machine-readable records where it produces
//! results; library modules never read flags.

use clap::{Parser, Subcommand};
use grove::env;
use grove::train::{self, Budget, TrainConfig};
use indicatif::{ProgressBar, ProgressStyle};
use std::path::PathBuf;
use std::process::ExitCode;
use sweep_cli::SweepArgs;

#[derive(Parser)]
#[command(
    name = "grove",
    version,
    about = "AlphaZero-style Monte Carlo tree search over many trees at once",
    long_about = "grove runs AlphaZero-style Monte Carlo tree search over many independent trees at once, \
for single-player deterministic environments, and implements the thesis \"Generalization and locality in \
the AlphaZero algorithm\": its tree-policy modifications, adaptive n_MCTS and temperature, and training \
under a fixed budget."
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// List the environments with state size S, observation size O, actions A, episode limit and
    /// reward variants.
    Envs,
    /// Train an AlphaZero agent under a budget and write a run folder (config.toml, episodes.csv,
    /// decisions.jsonl, weights, returns.png).
    Train(TrainArgs),
    /// Play a trained agent (search + network, no training) and print its mean return.
    Eval {
        /// A run folder written by `grove train`.
        run_dir: PathBuf,
        /// Episodes to play (all at once, one tree each).
        #[arg(long, default_value_t = 20)]
        episodes: usize,
        /// Seed of the start states.
        #[arg(long, default_value_t = 12345)]
        seed: u64,
    },
    /// Run a grid of training runs (environment x n_MCTS x variant x seed) into a sweep folder,
    /// resumably; `grove sweep merge DIR` collects results.csv, figures and report.md.
    Sweep(SweepArgs),
    /// List every wgpu adapter (name, backend, device type, the limits that matter) and say which
    /// one the GPU backend would use.
    Info {
        /// Which adapter the GPU backend should pick: auto, hardware or software.
        #[arg(long, default_value = "auto")]
        adapter: String,
    },
    /// Simulations per second of one search over B fresh roots, per backend x network x B x
    /// n_MCTS, with the share of each phase; a table, `DIR/bench.jsonl` and `DIR/bench.png`.
    Bench(BenchArgs),
    /// Run the thesis's experiments as declared in an experiment file (default: the committed
    /// docs/results/reproduce.toml): every group of cells, shuffled, resumable, then report.md
    /// with intervals and p-values for every declared comparison.
    Reproduce {
        /// A small version (2 seeds, 3% budgets), as the test suite runs it.
        #[arg(long)]
        quick: bool,
        /// The output folder (one sweep folder per group, report.md, comparisons.csv, arms.csv).
        #[arg(long, default_value = "runs/reproduce")]
        out: PathBuf,
        /// Cells at once (each on one thread).
        #[arg(long, default_value_t = 2)]
        jobs: usize,
        /// Another experiment file instead of the committed one.
        #[arg(long)]
        experiment: Option<PathBuf>,
        /// Only rewrite the groups' figures and tables and the report from the finished cells.
        #[arg(long)]
        report_only: bool,
        /// No progress bar.
        #[arg(long)]
        quiet: bool,
        /// Print every cell of the experiment (index, group, name, finished or not) and exit.
        #[arg(long)]
        list: bool,
        /// Run only cell K of `--list` (one task of a Slurm job array); `--report-only` collects.
        #[arg(long)]
        cell: Option<usize>,
    },
    /// Search B fresh roots of an environment once and write the trees as JSON in mctx's `Tree`
    /// layout (node_visits, children_index, children_visits, children_q, embeddings, ...: see
    /// `grove::tree::TreeArrays`), to look inside a search.
    Tree {
        /// Environment (see `grove envs`).
        #[arg(long, default_value = "cartpole")]
        env: String,
        /// Search preset.
        #[arg(long, default_value = "grove")]
        preset: String,
        /// Simulations per tree.
        #[arg(long, default_value_t = 32)]
        sims: u32,
        /// Evaluator: uniform, rollout or mlp (`--weights` for a trained one).
        #[arg(long, default_value = "uniform")]
        evaluator: String,
        /// Weights of the MLP evaluator: a run folder or a safetensors file.
        #[arg(long)]
        weights: Option<PathBuf>,
        /// Trees (B).
        #[arg(long, default_value_t = 1)]
        trees: usize,
        /// Seed of the root states and the search.
        #[arg(long, default_value_t = 0)]
        seed: u64,
        /// The JSON file to write (`-`: standard output).
        #[arg(long, default_value = "-")]
        out: PathBuf,
    },
    /// Draw the figures (PNG and SVG) of a run folder or a sweep folder into DIR/figures/.
    Plot {
        /// A run folder (`grove train`) or a sweep folder (`grove sweep`).
        dir: PathBuf,
    },
}

#[derive(clap::Args)]
struct BenchArgs {
    /// Environment (see `grove envs`).
    #[arg(long, default_value = "cartpole")]
    env: String,
    /// Trees searched together (B), comma-separated.
    #[arg(long, value_delimiter = ',', default_value = "1,16,256,1024")]
    batch: Vec<usize>,
    /// Simulations per tree (n_MCTS), comma-separated.
    #[arg(long, value_delimiter = ',', default_value = "32")]
    sims: Vec<u32>,
    /// Leaf evaluators, comma-separated: mlp (the two-headed network), uniform, muzero (a learned
    /// model instead of the environment).
    #[arg(long, value_delimiter = ',', default_value = "mlp,uniform")]
    net: Vec<grove::bench::NetKind>,
    /// A learned model to search instead of the environment (replaces --net): muzero.
    #[arg(long)]
    model: Option<String>,
    /// Hidden width h of the MLP.
    #[arg(long, default_value_t = 256)]
    hidden: usize,
    /// Backends, comma-separated: cpu, gpu (wgpu), auto.
    #[arg(long, value_delimiter = ',', default_value = "cpu")]
    backend: Vec<grove::planner::BackendChoice>,
    /// wgpu adapter for the GPU backend: auto, hardware or software (Mesa llvmpipe here).
    #[arg(long, default_value = "auto")]
    adapter: String,
    /// Timed searches per combination (the median is reported).
    #[arg(long, default_value_t = 7)]
    repeats: usize,
    /// CPU threads (default: one per core).
    #[arg(long, default_value_t = 0)]
    threads: usize,
    /// Search presets, comma-separated (e.g. thesis,gumbel: both in one run).
    #[arg(long, value_delimiter = ',', default_value = "thesis")]
    preset: Vec<String>,
    /// Print one JSON line per combination on stdout instead of the table.
    #[arg(long)]
    json: bool,
    /// Folder for bench.jsonl and bench.png / .svg.
    #[arg(long, default_value = "runs/bench")]
    out: PathBuf,
}

#[derive(clap::Args)]
struct TrainArgs {
    /// Environment (see `grove envs`), e.g. cartpole or mountaincar-norm.
    #[arg(long, default_value = "cartpole")]
    env: String,
    /// Search preset: original, no-bias, parent-init, reward-norm (with a -norm env),
    /// adaptive-norm, chapter4 (alias thesis), grove, uct, gumbel (Gumbel planning, not the thesis's).
    #[arg(long, default_value = "thesis")]
    preset: String,
    /// A TOML file overriding any part of the resolved config (preset < file < flags).
    #[arg(long)]
    config: Option<PathBuf>,
    /// Search executor: cpu, gpu (wgpu) or auto (a hardware GPU if there is one, else the CPU).
    #[arg(long)]
    backend: Option<grove::planner::BackendChoice>,
    /// wgpu adapter for the GPU backend: auto, hardware or software (Mesa llvmpipe here).
    #[arg(long)]
    adapter: Option<String>,
    /// Fixed simulations per decision (n_MCTS).
    #[arg(long, conflicts_with = "adaptive")]
    n_mcts: Option<u32>,
    /// Adaptive n_MCTS (4-1) with the environment's Table A-1 values.
    #[arg(long)]
    adaptive: bool,
    /// Adaptive temperature (4-2).
    #[arg(long)]
    adaptive_tau: bool,
    /// Budget: wall-clock (`120s`, `5m`), simulations (`200000sims`, `200ksims`) or a cost model
    /// (`cost=400000,simulation=1,train_step=10,env_step=0`: every simulation, training step and
    /// real environment step charged its price, in one unit; `decision=..` and `episode=..` add
    /// fixed prices per decision and per episode begun).
    #[arg(long)]
    budget: Option<Budget>,
    #[arg(long)]
    seed: Option<u64>,
    /// Environments played in parallel, one tree each (1 = the thesis).
    #[arg(long)]
    actors: Option<usize>,
    /// Hidden units h1 = h2.
    #[arg(long)]
    hidden: Option<usize>,
    /// Adam learning rate.
    #[arg(long)]
    lr: Option<f64>,
    /// Decisions per episode (default: the environment's).
    #[arg(long)]
    episode_limit: Option<usize>,
    /// CPU threads (0: one per core).
    #[arg(long)]
    threads: Option<usize>,
    /// Who runs the training steps: fused (one pass, one thread) or candle (autograd; the
    /// reference). Recorded in config.toml as net.trainer.
    #[arg(long)]
    trainer: Option<train::TrainerKind>,
    /// Folder for run folders.
    #[arg(long, default_value = "runs")]
    out: PathBuf,
    /// Continue the run in this folder from its last checkpoint (other flags are ignored).
    #[arg(long)]
    resume: Option<PathBuf>,
    /// No progress bar.
    #[arg(long)]
    quiet: bool,
    /// Check the config and print it resolved, with the memory the run would need; run nothing.
    #[arg(long)]
    dry_run: bool,
}

fn main() -> ExitCode {
    grove::init_threads(0);
    match run(Cli::parse()) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e}");
            ExitCode::FAILURE
        }
    }
}

fn run(cli: Cli) -> grove::Result<()> {
    match cli.command {
        Command::Info { adapter } => {
            let choice = grove::backend::gpu::AdapterChoice::parse(&adapter)?;
            let (all, pick) = grove::backend::gpu::list_adapters(choice);
            if all.is_empty() {
                println!(
                    "no wgpu adapter found; {}",
                    grove::backend::gpu::INSTALL_HINT
                );
            }
            for (i, a) in all.iter().enumerate() {
                let mark = if Some(i) == pick { "*" } else { " " };
                println!("{mark} [{i}] {a}");
            }
            match pick {
                Some(i) => {
                    println!("the GPU backend (--adapter {adapter}) would use adapter [{i}]")
                }
                None => println!(
                    "no adapter matches --adapter {adapter}: `--backend auto` would fall back to the CPU backend"
                ),
            }
            println!(
                "CPU backend: {} threads",
                std::thread::available_parallelism().map_or(1, |n| n.get())
            );
            Ok(())
        }
        Command::Tree {
            env,
            preset,
            sims,
            evaluator,
            weights,
            trees,
            seed,
            out,
        } => {
            let spec = grove::eval::EvaluatorSpec {
                weights,
                ..grove::eval::EvaluatorSpec::new(evaluator.parse()?)
            };
            let json =
                grove::planner::search_env(&env, &preset, sims, &spec, trees, seed)?.to_json()?;
            if out.as_os_str() == "-" {
                println!("{json}");
            } else {
                std::fs::write(&out, json)
                    .map_err(|e| grove::Error::io(out.display().to_string(), e))?;
                println!("wrote {}", out.display());
            }
            Ok(())
        }
        Command::Envs => {
            println!(
                "{:<18} {:>2} {:>2} {:>2} {:>6}  description / rewards",
                "name", "S", "O", "A", "limit"
            );
            for spec in env::registry() {
                let e = env::make(spec.name)?;
                println!(
                    "{:<18} {:>2} {:>2} {:>2} {:>6}  {}",
                    if spec.norm {
                        format!("{}[-norm]", spec.name)
                    } else {
                        spec.name.to_string()
                    },
                    e.state_size(),
                    e.obs_size(),
                    e.num_actions(),
                    e.episode_limit(),
                    spec.description
                );
                println!("{:<37}{}", "", spec.rewards);
            }
            Ok(())
        }
        Command::Train(args) => train_cmd(args),
        Command::Bench(args) => bench_cmd(args),
        Command::Sweep(args) => sweep_cli::sweep_cmd(args),
        Command::Plot { dir } => sweep_cli::plot_cmd(&dir),
        Command::Reproduce {
            quick,
            out,
            jobs,
            experiment,
            report_only,
            quiet,
            list,
            cell,
        } => reproduce_cmd(
            quick,
            &out,
            jobs,
            experiment.as_deref(),
            ReproduceMode {
                report_only,
                list,
                cell,
            },
            quiet,
        ),
        Command::Eval {
            run_dir,
            episodes,
            seed,
        } => {
            let returns = train::evaluate(&run_dir, episodes, seed)?;
            let mean = returns.iter().sum::<f64>() / returns.len() as f64;
            let sd = (returns.iter().map(|r| (r - mean).powi(2)).sum::<f64>()
                / returns.len() as f64)
                .sqrt();
            println!(
                "{}: {} episodes, mean return {mean:.2} (sd {sd:.2})",
                run_dir.display(),
                returns.len()
            );
            println!("returns: {returns:?}");
            Ok(())
        }
    }
}

/// What `grove reproduce` is asked to do besides running everything.
struct ReproduceMode {
    report_only: bool,
    list: bool,
    cell: Option<usize>,
}

fn reproduce_cmd(
    quick: bool,
    out: &std::path::Path,
    jobs: usize,
    experiment: Option<&std::path::Path>,
    mode: ReproduceMode,
    quiet: bool,
) -> grove::Result<()> {
    use grove::sweep::{Event, reproduce};
    let (text, origin) = match experiment {
        Some(p) => (
            std::fs::read_to_string(p)
                .map_err(|e| grove::Error::io(format!("reading {}", p.display()), e))?,
            p.display().to_string(),
        ),
        None => (
            reproduce::THESIS.to_string(),
            "docs/results/reproduce.toml".into(),
        ),
    };
    let e = reproduce::Experiment::parse(&text, &origin)?;
    if mode.report_only {
        let path = reproduce::rereport(&e, out, quick)?;
        println!("report: {}", path.display());
        return Ok(());
    }
    if mode.list {
        let cells = reproduce::all_cells(&e, quick)?;
        for (k, (g, c)) in cells.iter().enumerate() {
            let group = &e.groups[*g].name;
            let done = grove::sweep::is_finished(&grove::sweep::cell_dir(&out.join(group), c));
            println!(
                "{k:>5}  {group}/{}{}",
                c.name(),
                if done { "  (finished)" } else { "" }
            );
        }
        println!(
            "{} cells; Slurm: sbatch --array=0-{} ... grove reproduce --cell $SLURM_ARRAY_TASK_ID, then --report-only",
            cells.len(),
            cells.len().saturating_sub(1)
        );
        return Ok(());
    }
    if let Some(k) = mode.cell {
        reproduce::run_cell(&e, out, quick, k, &|_, _| {})?;
        println!("cell {k} finished under {}", out.display());
        return Ok(());
    }
    let total: usize = e
        .groups
        .iter()
        .map(|g| {
            g.spec(&e, quick)
                .and_then(|s| s.cells())
                .map_or(0, |c| c.len())
        })
        .sum();
    let bar = if quiet {
        ProgressBar::hidden()
    } else {
        ProgressBar::new(total as u64)
    };
    bar.set_style(
        ProgressStyle::with_template(
            "{bar:30} {pos}/{len} cells, {elapsed} elapsed, ETA {eta} {msg}",
        )
        .unwrap_or_else(|_| ProgressStyle::default_bar()),
    );
    let path = reproduce::run(&e, out, quick, jobs, &|group, ev| match ev {
        Event::Skipped { .. } => bar.inc(1),
        Event::Finished { cell, summary } => {
            bar.inc(1);
            bar.set_message(format!(
                "{group}: {} done (final mean20 {:.1})",
                cell.name(),
                summary.mean_last20
            ));
        }
        Event::Failed { cell, error } => {
            bar.inc(1);
            bar.suspend(|| eprintln!("{group}: {} failed: {error}", cell.name()));
        }
        _ => {}
    });
    bar.finish_and_clear();
    let path = path?;
    println!("report: {}", path.display());
    Ok(())
}

fn bench_cmd(args: BenchArgs) -> grove::Result<()> {
    let spec = grove::bench::BenchSpec {
        env: args.env,
        batches: args.batch,
        sims: args.sims,
        nets: match &args.model {
            Some(name) => vec![grove::bench::model_net(name)?],
            None => args.net,
        },
        hidden: args.hidden,
        backends: args.backend,
        adapter: grove::backend::gpu::AdapterChoice::parse(&args.adapter)?,
        repeats: args.repeats,
        threads: args.threads,
        presets: args.preset,
    };
    spec.validate()?;
    let bar = ProgressBar::new(spec.cases() as u64);
    bar.set_style(
        ProgressStyle::with_template(
            "{bar:30} {pos}/{len} cases, {elapsed} elapsed, ETA {eta} {msg}",
        )
        .unwrap_or_else(|_| ProgressStyle::default_bar()),
    );
    let json = args.json;
    let rows = grove::bench::run(&spec, |_, _, row| {
        bar.inc(1);
        match row {
            Ok(r) if json => {
                bar.suspend(|| println!("{}", serde_json::to_string(r).unwrap_or_default()))
            }
            Ok(r) => bar.set_message(format!(
                "{} {} B={} n={}: {:.0} sims/s",
                r.backend, r.net, r.batch, r.sims, r.sims_per_s
            )),
            Err(e) => bar.suspend(|| eprintln!("skipped: {e}")),
        }
    });
    bar.finish_and_clear();
    let rows = rows?;
    if !json {
        print!("{}", grove::bench::table(&rows));
    }
    let files = grove::bench::write_records(&rows, &args.out)?;
    let names: Vec<String> = files.iter().map(|f| f.display().to_string()).collect();
    eprintln!("wrote {}", names.join(", "));
    Ok(())
}

/// The run's config: `TrainArgs` converted into the library's `train::Overrides`.
fn resolve(args: &TrainArgs) -> grove::Result<TrainConfig> {
    let overrides = train::Overrides {
        config: match &args.config {
            Some(path) => Some(train::ConfigDoc::read(path)?),
            None => None,
        },
        n_mcts: args.n_mcts,
        adaptive: args.adaptive,
        adaptive_tau: args.adaptive_tau,
        budget: args.budget,
        seed: args.seed,
        actors: args.actors,
        hidden: args.hidden,
        lr: args.lr,
        episode_limit: args.episode_limit,
        threads: args.threads,
        trainer: args.trainer,
        backend: args.backend,
        adapter: args.adapter.clone(),
    };
    overrides.resolve(&args.env, &args.preset)
}

fn train_cmd(args: TrainArgs) -> grove::Result<()> {
    if args.dry_run {
        let cfg = resolve(&args)?;
        cfg.validate()?;
        print!("{}", cfg.to_toml()?);
        let mem = cfg.memory_estimate()?;
        println!(
            "# memory: about {} ({mem})",
            grove::train::config::human_bytes(mem.total())
        );
        return Ok(());
    }
    let mut trainer = match &args.resume {
        Some(dir) => train::Trainer::resume(dir)?,
        None => train::Trainer::new(resolve(&args)?, &args.out)?,
    };
    let cfg = trainer.config().clone();
    println!(
        "training {} ({} preset, {}, budget {}, seed {}, {} actor(s)) -> {}",
        cfg.env,
        cfg.preset,
        train::describe_sims(&cfg),
        cfg.budget,
        cfg.seed,
        cfg.actors,
        trainer.run_dir().display()
    );
    println!("search: {}", trainer.backend());
    let bar = if args.quiet {
        ProgressBar::hidden()
    } else {
        ProgressBar::new(1000)
    };
    bar.set_style(
        ProgressStyle::with_template(
            "{bar:30} {percent:>3}% {msg} [{elapsed_precise}, {eta} left]",
        )
        .expect("a valid template"),
    );
    let summary = trainer.run(|p| {
        bar.set_position((p.spent * 1000.0) as u64);
        bar.set_message(format!(
            "episode {} | return {:.1} | mean20 {:.1} | {:.0} sims/s",
            p.episodes, p.last_return, p.mean20, p.sims_per_s
        ));
    })?;
    bar.finish_and_clear();
    println!(
        "done: {} episodes, {} env steps, {} simulations in {:.1} s; mean return of the last 20 episodes {:.2} (best {:.2})",
        summary.episodes,
        summary.env_steps,
        summary.simulations,
        summary.elapsed_s,
        summary.mean_last20,
        summary.best_mean20
    );
    let t = summary.time;
    println!(
        "time: search {:.1} s ({:.0}%), training ({} trainer) {:.1} s ({:.0}%), other {:.1} s ({:.0}%)",
        t.search_s,
        100.0 * t.search_s / summary.elapsed_s,
        summary.trainer,
        t.train_s,
        100.0 * t.train_s / summary.elapsed_s,
        t.other_s,
        100.0 * t.other_s / summary.elapsed_s
    );
    println!(
        "records: {}/{{config.toml, episodes.csv, decisions.jsonl, weights.safetensors, returns.png, summary.json}}",
        summary.run_dir.display()
    );
    Ok(())
}

/// `grove sweep` and `grove plot` (the CLI side of `grove::sweep`).
mod sweep_cli {
    use grove::sweep::{self, Event, RunOptions, SweepSpec, Variant};
    use grove::train::Budget;
    use indicatif::{ProgressBar, ProgressStyle};
    use std::collections::HashMap;
    use std::path::{Path, PathBuf};
    use std::sync::Mutex;

    #[derive(clap::Args)]
    #[command(args_conflicts_with_subcommands = true)]
    pub struct SweepArgs {
        #[command(subcommand)]
        action: Option<SweepAction>,
        /// Environment families, comma-separated (cartpole, mountaincar, acrobot, racecar).
        #[arg(long, value_delimiter = ',', default_value = "cartpole")]
        env: Vec<String>,
        /// n_MCTS values, comma-separated (`adaptive` allowed); default: each environment's grid
        /// (cartpole 4..64, mountaincar and racecar 16..128, acrobot 8..128).
        #[arg(long, value_delimiter = ',')]
        n_mcts: Vec<String>,
        /// Add adaptive cells: n_MCTS by (4-1) and the policy-target temperature by (4-2).
        #[arg(long)]
        adaptive: bool,
        /// Tree-policy variants, comma-separated: original, no-bias, parent-init, reward-norm,
        /// adaptive-norm, chapter4 (= the `thesis` preset), gumbel (Gumbel planning, grove's).
        #[arg(long, value_delimiter = ',', default_value = "chapter4")]
        variants: Vec<Variant>,
        /// Seeds: a count N (seeds 0..N-1) or a comma-separated list (`0,3,7`).
        #[arg(long, default_value = "3")]
        seeds: String,
        /// Budget per cell: wall-clock (`120s`, `5m`), simulations (`200ksims`) or a cost model
        /// (`cost=400000,simulation=1,train_step=10,env_step=0`).
        #[arg(long, default_value = "120s")]
        budget: Budget,
        /// Cells at once, each on its own thread.
        #[arg(long, default_value_t = 1)]
        jobs: usize,
        /// Run only cell K (0-based; see --list), e.g. one task of a Slurm job array.
        #[arg(long)]
        cell: Option<usize>,
        /// Print the cells (index, name, finished or not) and exit.
        #[arg(long)]
        list: bool,
        /// CPU threads per cell (default: cores / jobs).
        #[arg(long)]
        threads: Option<usize>,
        /// Decisions per episode (default: the environment's).
        #[arg(long)]
        episode_limit: Option<usize>,
        /// A TOML file overriding every cell's preset (the grid's settings still win).
        #[arg(long)]
        config: Option<PathBuf>,
        /// The sweep folder.
        #[arg(long, default_value = "sweeps/sweep")]
        out: PathBuf,
        /// No progress bar.
        #[arg(long)]
        quiet: bool,
    }

    #[derive(clap::Subcommand)]
    enum SweepAction {
        /// Collect the finished cells of DIR into results.csv, figures/ and report.md.
        Merge {
            /// The sweep folder.
            dir: PathBuf,
        },
        /// Pack the records of DIR's finished cells (episodes.csv -> episodes.csv.gz, read by
        /// every command as before) to keep committed results small.
        Pack {
            /// A sweep folder, a `grove reproduce` output, or a folder above them.
            dir: PathBuf,
        },
    }

    fn command_line() -> String {
        std::env::args()
            .map(|a| {
                if a.chars()
                    .all(|c| c.is_ascii_alphanumeric() || "-_=.,/:+".contains(c))
                {
                    a
                } else {
                    format!("'{}'", a.replace('\'', "'\\''"))
                }
            })
            .collect::<Vec<_>>()
            .join(" ")
    }

    fn spec_of(a: &SweepArgs) -> grove::Result<SweepSpec> {
        let seeds: Vec<u64> = if a.seeds.contains(',') {
            a.seeds
                .split(',')
                .map(|s| s.trim().parse())
                .collect::<Result<_, _>>()
                .map_err(|_| {
                    grove::Error::config(format!("--seeds `{}`: write a count or a list", a.seeds))
                })?
        } else {
            let n: u64 = a.seeds.trim().parse().map_err(|_| {
                grove::Error::config(format!("--seeds `{}`: write a count or a list", a.seeds))
            })?;
            (0..n).collect()
        };
        let sims = sweep::sims_for(&a.env, &a.n_mcts, a.adaptive)?;
        let overrides = match &a.config {
            Some(p) => Some(grove::train::ConfigDoc::read(p)?.toml_text()?),
            None => None,
        };
        Ok(SweepSpec {
            command: command_line(),
            envs: a.env.clone(),
            sims,
            variants: a.variants.clone(),
            seeds,
            budget: a.budget,
            threads: a.threads.unwrap_or(0),
            episode_limit: a.episode_limit,
            overrides,
        })
    }

    fn print_merged(m: &sweep::Merged) {
        println!(
            "merged {} cells -> {} and {}; {} figure files in figures/",
            m.results.len(),
            m.results_csv.display(),
            m.report_md.display(),
            m.figures.len()
        );
        if !m.missing.is_empty() {
            println!(
                "not finished yet ({}): {}",
                m.missing.len(),
                m.missing.join(", ")
            );
        }
    }

    pub fn sweep_cmd(a: SweepArgs) -> grove::Result<()> {
        match &a.action {
            Some(SweepAction::Merge { dir }) => {
                let m = sweep::merge(dir)?;
                print_merged(&m);
                return Ok(());
            }
            Some(SweepAction::Pack { dir }) => {
                let (files, before, after) = sweep::pack(dir)?;
                println!(
                    "packed {files} episodes.csv under {}: {:.1} MB -> {:.1} MB",
                    dir.display(),
                    before as f64 / 1e6,
                    after as f64 / 1e6
                );
                return Ok(());
            }
            None => {}
        }
        let spec = spec_of(&a)?;
        let cells = spec.cells()?;
        if a.list {
            for c in &cells {
                let done = sweep::is_finished(&sweep::cell_dir(&a.out, c));
                println!(
                    "{:>4}  {}{}",
                    c.index,
                    c.name(),
                    if done { "  (finished)" } else { "" }
                );
            }
            println!(
                "{} cells; Slurm: sbatch --array=0-{} ...",
                cells.len(),
                cells.len().saturating_sub(1)
            );
            return Ok(());
        }
        println!(
            "sweep: {} cells ({} env x {} variant x n_MCTS x {} seed), budget {} each, {} at once -> {}",
            cells.len(),
            spec.envs.len(),
            spec.variants.len(),
            spec.seeds.len(),
            spec.budget,
            a.jobs.max(1),
            a.out.display()
        );
        let bar = if a.quiet {
            ProgressBar::hidden()
        } else {
            ProgressBar::new(0)
        };
        bar.set_style(
            ProgressStyle::with_template(
                "{bar:30} {percent:>3}% cells {msg} [{elapsed_precise}, {eta} left]",
            )
            .expect("a valid template"),
        );
        let running: Mutex<(u64, HashMap<usize, f64>)> = Mutex::new((0, HashMap::new()));
        let total = Mutex::new(0u64);
        let on_event = |e: &Event| {
            let mut st = running.lock().unwrap_or_else(|p| p.into_inner());
            match e {
                Event::Plan { todo, finished } => {
                    *total.lock().unwrap_or_else(|p| p.into_inner()) = *todo as u64;
                    bar.set_length(*todo as u64 * 1000);
                    if *finished > 0 {
                        say(
                            &bar,
                            format!("{finished} cell(s) already finished, skipped"),
                        );
                    }
                }
                Event::Skipped { .. } => {}
                Event::Busy { cell } => say(
                    &bar,
                    format!(
                        "busy   {:<40} another process is running it (its lock is held); left to it",
                        cell.name()
                    ),
                ),
                Event::Started { cell } => {
                    st.1.insert(cell.index, 0.0);
                }
                Event::Progress { cell, spent, .. } => {
                    st.1.insert(cell.index, *spent);
                }
                Event::Finished { cell, summary } => {
                    st.1.remove(&cell.index);
                    st.0 += 1;
                    say(
                        &bar,
                        format!(
                            "done   {:<40} {} episodes, mean return of the last 20 {:.2} (best {:.2}), {:.0} s",
                            cell.name(),
                            summary.episodes,
                            summary.mean_last20,
                            summary.best_mean20,
                            summary.elapsed_s
                        ),
                    );
                }
                Event::Failed { cell, error } => {
                    st.1.remove(&cell.index);
                    st.0 += 1;
                    say(&bar, format!("FAILED {}: {error}", cell.name()));
                }
            }
            let pos = st.0 * 1000 + st.1.values().map(|s| (s * 1000.0) as u64).sum::<u64>();
            bar.set_position(pos);
            let total = *total.lock().unwrap_or_else(|p| p.into_inner());
            bar.set_message(format!("{}/{total} done, {} running", st.0, st.1.len()));
        };
        let outcome = sweep::run(
            &spec,
            &a.out,
            &RunOptions {
                jobs: a.jobs,
                only: a.cell,
                shuffle: None,
            },
            &on_event,
        )?;
        bar.finish_and_clear();
        println!(
            "{} cell(s) run, {} skipped (finished before), {} left to another process, {} failed",
            outcome.ran,
            outcome.skipped,
            outcome.busy,
            outcome.failed.len()
        );
        if a.cell.is_some() {
            println!(
                "when every cell is done: grove sweep merge {}",
                a.out.display()
            );
        } else {
            print_merged(&sweep::merge(&a.out)?);
        }
        match outcome.failures() {
            None => Ok(()),
            Some(failed) => Err(grove::Error::config(failed)),
        }
    }

    /// A line above the bar, or on stdout when there is no bar (`--quiet`, or not a terminal,
    /// e.g. a Slurm log).
    fn say(bar: &ProgressBar, line: String) {
        if bar.is_hidden() {
            println!("{line}");
        } else {
            bar.println(line);
        }
    }

    pub fn plot_cmd(dir: &Path) -> grove::Result<()> {
        let files = sweep::plot(dir)?;
        if files.is_empty() {
            println!("{}: no finished runs to plot", dir.display());
        } else {
            println!(
                "{} figure files in {}",
                files.len(),
                dir.join("figures").display()
            );
        }
        Ok(())
    }
}
