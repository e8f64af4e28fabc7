//! Cost-model budgets (issue 26): the budget's forms and errors, the stop rule, and the cut of
//! a run to a dearer cost model (`sweep::load::truncate`) against a real run under it.

mod support;

use grove::sweep::load;
use grove::train::{Budget, CostBudget, TrainConfig, Trainer};
use std::path::{Path, PathBuf};

fn tmp(name: &str) -> PathBuf {
    support::tmp("costmodel", name)
}

fn cost(cost: f64, train_step: f64) -> CostBudget {
    CostBudget {
        cost,
        simulation: 1.0,
        train_step,
        env_step: 0.0,
        decision: 0.0,
        episode: 0.0,
    }
}

#[test]
fn cost_budgets_parse_from_flags_and_tables_and_say_what_is_wrong() {
    let b: Budget = "cost=5e5,simulation=1,train_step=10,env_step=0.5"
        .parse()
        .unwrap();
    assert_eq!(
        b,
        Budget::Cost(CostBudget {
            cost: 5e5,
            simulation: 1.0,
            train_step: 10.0,
            env_step: 0.5,
            decision: 0.0,
            episode: 0.0,
        })
    );
    // The fixed costs (issue 40): per decision and per episode, printed only where charged.
    let b: Budget = "cost=5e5,train_step=4.3,decision=0.23,episode=220"
        .parse()
        .unwrap();
    let Budget::Cost(c) = b else { panic!("{b:?}") };
    assert_eq!((c.decision, c.episode), (0.23, 220.0));
    assert_eq!(
        b.to_string(),
        "cost=500000,simulation=1,train_step=4.3,env_step=0,decision=0.23,episode=220"
    );
    assert_eq!(
        Budget::Cost(cost(100.0, 2.0)).to_string(),
        "cost=100,simulation=1,train_step=2,env_step=0"
    );
    // simulation defaults to 1, env_step to 0.
    let b: Budget = "cost=100,train_step=2".parse().unwrap();
    assert_eq!(b, Budget::Cost(cost(100.0, 2.0)));
    // The round trip through a config file, in the table form the issue names.
    let mut cfg = TrainConfig::preset("cartpole", "thesis").unwrap();
    cfg = cfg
        .with_toml(
            "budget = { cost = 2000, simulation = 1, train_step = 0.5, env_step = 0 }",
            "test",
        )
        .unwrap();
    assert_eq!(cfg.budget, Budget::Cost(cost(2000.0, 0.5)));
    let text = cfg.to_toml().unwrap();
    let back: TrainConfig = toml::from_str(&text).unwrap();
    assert_eq!(back.budget, cfg.budget);
    assert_eq!(back.budget.kind(), "cost model");
    for (bad, says) in [
        ("cost=100", "no `train_step`"),
        ("cost=100,train_step=1,speed=3", "unknown key `speed`"),
        ("cost=-1,train_step=1", "must be positive"),
        ("cost=100,train_step=x", "`x` is not a number"),
        ("cost=100,train_step=1,simulation=0", "must be positive"),
        ("cost=100,train_step=1,episode=-5", "episode >= 0"),
        (
            "cost=100,train_step=1,decision=nan",
            "decision and episode >= 0",
        ),
    ] {
        let e = bad.parse::<Budget>().unwrap_err().to_string();
        assert!(e.contains(says), "{bad}: {e}");
    }
    let e = TrainConfig::preset("cartpole", "thesis")
        .unwrap()
        .with_toml("budget = { cost = 10, price = 1 }", "my.toml")
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("my.toml") && e.contains("unknown key `price`"),
        "{e}"
    );
}

/// A small CartPole run (32 hidden units, n = 4) under `budget` in `dir`.
fn run(budget: Budget, dir: &Path) -> grove::train::Summary {
    let mut cfg = TrainConfig::preset("cartpole", "thesis").unwrap();
    cfg.net.hidden = 32;
    cfg.search.simulations = grove::search::Simulations::Fixed { n: 4 };
    cfg.threads = 1;
    cfg.budget = budget;
    Trainer::new_in(cfg, dir).unwrap().run(|_| {}).unwrap()
}

/// The rows of `episodes.csv` without the columns that depend on the machine's speed or on the
/// budget's prices (wall_s, the time split, cost).
fn deterministic_rows(dir: &Path) -> Vec<Vec<String>> {
    let (header, rows) = grove::report::read_csv(&dir.join("episodes.csv")).unwrap();
    let skip = ["wall_s", "search_s", "train_s", "other_s", "cost"];
    let keep: Vec<usize> = (0..header.len())
        .filter(|&i| !skip.contains(&header[i].as_str()))
        .collect();
    rows.iter()
        .map(|r| keep.iter().map(|&i| r[i].clone()).collect())
        .collect()
}

#[test]
fn a_cost_budget_stops_at_its_charge_and_a_dearer_run_is_the_cut_of_a_cheaper_one() {
    let long_dir = tmp("long");
    let own = cost(12_000.0, 0.1);
    let long = run(Budget::Cost(own), &long_dir);
    let charges = load::read_charges(&long_dir).unwrap();
    let long_rows = deterministic_rows(&long_dir);
    // Dearer training: 20 simulations per training step, the same cost; then the thesis-like
    // fixed costs (issue 40): a price per decision and one per episode begun, on top of the
    // run's own prices.
    let fixed = CostBudget {
        decision: 0.7,
        episode: 150.0,
        ..cost(12_000.0, 0.1)
    };
    for (name, dear) in [("short", cost(12_000.0, 20.0)), ("fixed", fixed)] {
        let short_dir = tmp(name);
        let short = run(Budget::Cost(dear), &short_dir);
        assert!(
            short.episodes < long.episodes,
            "{name}: {} vs {}",
            short.episodes,
            long.episodes
        );
        let k = load::truncate(&charges, &dear);
        let short_rows = deterministic_rows(&short_dir);
        assert_eq!(
            k,
            short_rows.len(),
            "{name}: the cut keeps as many rows as the real run wrote"
        );
        assert_eq!(
            &long_rows[..k],
            &short_rows[..],
            "{name}: and the same rows"
        );
        // The real run's recorded charge: below the budget before its last decision, and the
        // recorded `cost` column is the charge under its own prices.
        let short_charges = load::read_charges(&short_dir).unwrap();
        let last = short_charges.last().unwrap();
        let prev_train = short_charges[short_charges.len() - 2].train_steps;
        assert!(last.charge_before_last_decision(&dear, prev_train) < dear.cost);
        let (h, rows) = grove::report::read_csv(&short_dir.join("episodes.csv")).unwrap();
        let c = h.iter().position(|x| x == "cost").unwrap();
        let recorded: f64 = rows.last().unwrap()[c].parse().unwrap();
        assert!(
            (recorded - last.charge(&dear)).abs() < 1e-6 * recorded,
            "{name}: {recorded}"
        );
        let _ = std::fs::remove_dir_all(&short_dir);
    }
    // A cheaper model than the run's own cannot be cut from it, in any price.
    let cfg = TrainConfig::read_run(&long_dir).unwrap();
    for cheaper in [
        cost(12_000.0, 0.05),
        CostBudget {
            cost: 20_000.0,
            ..own
        },
    ] {
        let e = load::check_truncatable(&cfg, &cheaper)
            .unwrap_err()
            .to_string();
        assert!(e.contains("does not cover"), "{e}");
    }
    load::check_truncatable(&cfg, &cost(6_000.0, 40.0)).unwrap();
    load::check_truncatable(&cfg, &fixed).unwrap();
    let _ = std::fs::remove_dir_all(&long_dir);
}
