//! `grove reproduce --cell K`: the whole experiment in one numbering, one cell per call (a Slurm
//! array task), and the report over the cells the tasks finished, with the cost-model section.

mod support;

use grove::sweep::reproduce::{self, Experiment};

const EXPERIMENT: &str = r#"
title = "cells one by one"
seeds = 2
quick_seeds = 2
quick_scale = 1.0
resamples = 200

[[group]]
name = "cm"
about = "a tiny cost-model grid"
env = "cartpole"
variants = ["chapter4"]
sims = ["2", "4", "8"]
budget = { cost = 1500, simulation = 1, train_step = 0.1, env_step = 0 }
ratios = [0.1, 10]
overrides = "[net]\nhidden = 16\n"
"#;

#[test]
fn every_cell_runs_alone_and_the_report_collects_them() {
    let e = Experiment::parse(EXPERIMENT, "test").unwrap();
    let cells = reproduce::all_cells(&e, false).unwrap();
    assert_eq!(cells.len(), 6, "3 n x 2 seeds");
    let out = support::tmp("reproduce", "cells");
    for k in 0..cells.len() {
        reproduce::run_cell(&e, &out, false, k, &|_, _| {}).unwrap();
    }
    // A finished cell is skipped; an index past the end says how many there are.
    reproduce::run_cell(&e, &out, false, 0, &|_, _| {}).unwrap();
    let err = reproduce::run_cell(&e, &out, false, 6, &|_, _| {})
        .unwrap_err()
        .to_string();
    assert!(err.contains("has 6 cells"), "{err}");
    let report = std::fs::read_to_string(reproduce::rereport(&e, &out, false).unwrap()).unwrap();
    assert!(report.contains("Chapter 4 under a cost model"), "{report}");
    let csv = std::fs::read_to_string(out.join("costmodel.csv")).unwrap();
    // One row per ratio, each with the grid of three n scored on both seeds.
    assert_eq!(csv.lines().count(), 3, "{csv}");
    assert!(
        csv.lines()
            .skip(1)
            .all(|l| l.contains("2:") && l.contains(":2 ")),
        "{csv}"
    );
    assert!(out.join("figures/best-n-vs-ratio.png").is_file());
    let _ = std::fs::remove_dir_all(&out);
}

/// A primary question (issue 40): the interior arm chosen on one group's cells scored under a
/// named cost model with fixed costs, tested on another group's fresh seeds; the report's
/// section and `primary.csv`; then the records packed and the report rewritten byte for byte.
const PRIMARY: &str = r#"
title = "a primary question"
seeds = 2
quick_seeds = 2
quick_scale = 1.0
resamples = 200

[[group]]
name = "sel"
about = "selection: three n, seeds 0-1, scored under the fixed-cost model too"
env = "cartpole"
variants = ["chapter4"]
sims = ["2", "4", "8"]
budget = { cost = 1500, simulation = 1, train_step = 0.1, env_step = 0 }
cost_models.fixed = { cost = 1500, simulation = 1, train_step = 2, env_step = 0.01, decision = 0.2, episode = 40 }
overrides = "[net]\nhidden = 16\n"

[[group]]
name = "pq"
about = "test: the same n on seeds 2-4 under the fixed-cost model"
env = "cartpole"
variants = ["chapter4"]
sims = ["2", "4", "8"]
budget = { cost = 1500, simulation = 1, train_step = 2, env_step = 0.01, decision = 0.2, episode = 40 }
first_seed = 2
seeds = 3
overrides = "[net]\nhidden = 16\n"

[[primary]]
question = "does n = 4 beat n = 2 and n = 8?"
select = "sel/chapter4/{n}/fixed"
test = "pq/chapter4/{n}"
grid = [2, 4, 8]
interior = 4
alpha = 0.05
budget = "a fixed-cost model"
"#;

#[test]
fn a_primary_question_is_chosen_on_one_group_tested_on_another_and_reads_packed_records() {
    let e = Experiment::parse(PRIMARY, "test").unwrap();
    let cells = reproduce::all_cells(&e, false).unwrap();
    assert_eq!(cells.len(), 15, "3 n x 2 seeds, then 3 n x 3 seeds");
    let names: Vec<String> = cells.iter().map(|(_, c)| c.name()).collect();
    assert!(names.contains(&"cartpole-chapter4-n4-s2".to_string()));
    assert!(!names.iter().any(|n| n.ends_with("-s5")), "{names:?}");
    let out = support::tmp("reproduce", "primary");
    for k in 0..cells.len() {
        reproduce::run_cell(&e, &out, false, k, &|_, _| {}).unwrap();
    }
    let path = reproduce::rereport(&e, &out, false).unwrap();
    let report = std::fs::read_to_string(&path).unwrap();
    assert!(report.contains("## Primary questions"), "{report}");
    assert!(
        report.contains("it chooses n = 4 (the declared m)"),
        "{report}"
    );
    let csv = std::fs::read_to_string(out.join("primary.csv")).unwrap();
    let row: Vec<&str> = csv.lines().nth(1).unwrap().split(',').collect();
    // declared and chosen m, the three n, three seeds each.
    assert_eq!(
        &row[3..11],
        ["4", "4", "2", "4", "8", "3", "3", "3"],
        "{csv}"
    );
    let arms = std::fs::read_to_string(out.join("arms.csv")).unwrap();
    assert!(arms.contains("sel/chapter4/4/fixed,2,"), "{arms}");
    // The pq cells ran under the fixed-cost model itself; the selection cells' cut to it is the
    // same kind of run (the cut is exact, tests/costmodel.rs).
    let cfg =
        grove::train::TrainConfig::read_run(&out.join("pq/cells/cartpole-chapter4-n2-s2")).unwrap();
    assert_eq!(
        cfg.budget.to_string(),
        "cost=1500,simulation=1,train_step=2,env_step=0.01,decision=0.2,episode=40"
    );
    // Packed records read as the plain ones: the report, the tables and the groups' results
    // are rewritten byte for byte.
    let files = [
        "report.md",
        "arms.csv",
        "primary.csv",
        "sel/results.csv",
        "pq/results.csv",
    ];
    let before: Vec<Vec<u8>> = files
        .iter()
        .map(|f| std::fs::read(out.join(f)).unwrap())
        .collect();
    let (packed, _, _) = grove::sweep::pack(&out).unwrap();
    assert_eq!(packed, 15);
    assert!(
        !out.join("pq/cells/cartpole-chapter4-n2-s2/episodes.csv")
            .exists()
    );
    reproduce::rereport(&e, &out, false).unwrap();
    for (f, b) in files.iter().zip(&before) {
        assert_eq!(&std::fs::read(out.join(f)).unwrap(), b, "{f}");
    }
    let _ = std::fs::remove_dir_all(&out);
}

#[test]
fn primary_questions_and_cost_models_that_cannot_hold_are_refused_by_name() {
    let bad = [
        (
            PRIMARY.replace("interior = 4", "interior = 2"),
            "is not an interior entry",
        ),
        (
            PRIMARY.replace("test = \"pq/chapter4/{n}\"", "test = \"pq/chapter4/{n}/x\""),
            "which no group runs",
        ),
        (
            PRIMARY.replace("alpha = 0.05", "alpha = 0.7"),
            "must lie in (0, 0.5)",
        ),
        (
            PRIMARY.replace(
                "train_step = 2, env_step = 0.01, decision = 0.2, episode = 40 }\noverrides",
                "train_step = 0.01, env_step = 0, episode = 40 }\noverrides",
            ),
            "cannot be cut from the group's budget",
        ),
    ];
    for (text, says) in bad {
        let e = Experiment::parse(&text, "my.toml").unwrap_err().to_string();
        assert!(e.contains("my.toml") && e.contains(says), "{says}: {e}");
    }
}
