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
