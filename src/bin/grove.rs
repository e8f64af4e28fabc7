//! The `grove` command line. Every command writes machine-readable records where it produces
//! results; library modules never read flags.

use clap::{Parser, Subcommand};
use grove::env;
use grove::train::{self, Budget, TrainConfig};
use indicatif::{ProgressBar, ProgressStyle};
use std::path::PathBuf;
use std::process::ExitCode;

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
}

#[derive(clap::Args)]
struct TrainArgs {
    /// Environment (see `grove envs`), e.g. cartpole or mountaincar-norm.
    #[arg(long, default_value = "cartpole")]
    env: String,
    /// Search preset: original, no-bias, parent-init, thesis, uct.
    #[arg(long, default_value = "thesis")]
    preset: String,
    /// A TOML file overriding any part of the resolved config (preset < file < flags).
    #[arg(long)]
    config: Option<PathBuf>,
    /// Fixed simulations per decision (n_MCTS).
    #[arg(long, conflicts_with = "adaptive")]
    n_mcts: Option<u32>,
    /// Adaptive n_MCTS (4-1) with the environment's Table A-1 values.
    #[arg(long)]
    adaptive: bool,
    /// Adaptive temperature (4-2).
    #[arg(long)]
    adaptive_tau: bool,
    /// Budget: wall-clock (`120s`, `5m`) or simulations (`200000sims`, `200ksims`).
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
    /// Folder for run folders.
    #[arg(long, default_value = "runs")]
    out: PathBuf,
    /// Continue the run in this folder from its last checkpoint (other flags are ignored).
    #[arg(long)]
    resume: Option<PathBuf>,
    /// No progress bar.
    #[arg(long)]
    quiet: bool,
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
        Command::Envs => {
            println!(
                "{:<18} {:>2} {:>2} {:>2} {:>6}  description / rewards",
                "name", "S", "O", "A", "limit"
            );
            for spec in env::registry() {
                let e = env::make(spec.name)?;
                println!(
                    "{:<18} {:>2} {:>2} {:>2} {:>6}  {}",
                    format!("{}[-norm]", spec.name),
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

fn resolve(args: &TrainArgs) -> grove::Result<TrainConfig> {
    let mut cfg = TrainConfig::preset(&args.env, &args.preset)?;
    if let Some(path) = &args.config {
        let text = std::fs::read_to_string(path)
            .map_err(|e| grove::Error::io(format!("reading {}", path.display()), e))?;
        cfg = cfg.with_toml(&text, &path.display().to_string())?;
    }
    if let Some(n) = args.n_mcts {
        cfg.search.simulations = grove::search::Simulations::Fixed { n };
    }
    if args.adaptive {
        cfg.make_adaptive()?;
    }
    if args.adaptive_tau {
        cfg.search.temperature = grove::search::Temperature::Adaptive {
            baseline: grove::search::Baseline::AllHistory,
        };
    }
    if let Some(b) = args.budget {
        cfg.budget = b;
    }
    if let Some(s) = args.seed {
        cfg.seed = s;
    }
    if let Some(a) = args.actors {
        cfg.actors = a;
    }
    if let Some(h) = args.hidden {
        cfg.net.hidden = h;
    }
    if let Some(lr) = args.lr {
        cfg.net.lr = lr;
    }
    if args.episode_limit.is_some() {
        cfg.episode_limit = args.episode_limit;
    }
    if let Some(t) = args.threads {
        cfg.threads = t;
    }
    cfg.validate()?;
    Ok(cfg)
}

fn train_cmd(args: TrainArgs) -> grove::Result<()> {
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
    println!(
        "records: {}/{{config.toml, episodes.csv, decisions.jsonl, weights.safetensors, returns.png, summary.json}}",
        summary.run_dir.display()
    );
    Ok(())
}
