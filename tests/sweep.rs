//! Sweeps: cells, parallel runs, skip and resume, merge, figures, report, and the CLI.

mod support;

use grove::sweep::figures::{self, EpisodePoint, MapSnapshot, RootQTrace, StateGrid, Visited};
use grove::sweep::{self, Event, RunOptions, Sims, SweepSpec, Variant};
use grove::train::Budget;
use std::path::{Path, PathBuf};
use std::process::Command;

/// Options that run every cell of a sweep, `jobs` at a time, in grid order.
fn every_cell(jobs: usize) -> RunOptions {
    RunOptions {
        jobs,
        only: None,
        shuffle: None,
    }
}

fn tmp(name: &str) -> PathBuf {
    support::tmp("sweep", name)
}

/// A small, fast grid: cartpole, a 32-unit network, 3000 simulations per cell.
fn spec(sims: &[&str], seeds: &[u64]) -> SweepSpec {
    SweepSpec {
        command: "test".into(),
        envs: vec!["cartpole".into()],
        sims: sims.iter().map(|s| s.to_string()).collect(),
        variants: vec![Variant::AdaptiveNorm],
        seeds: seeds.to_vec(),
        budget: Budget::Simulations(3000),
        threads: 1,
        episode_limit: None,
        overrides: Some("net.hidden = 32\n".into()),
    }
}

fn quiet(_: &Event) {}

fn is_png(path: &Path) -> bool {
    let bytes = std::fs::read(path).unwrap_or_default();
    bytes.len() > 2000 && bytes.starts_with(b"\x89PNG\r\n\x1a\n")
}

fn pngs(dir: &Path) -> Vec<PathBuf> {
    let mut v: Vec<PathBuf> = std::fs::read_dir(dir)
        .map(|r| r.flatten().map(|e| e.path()).collect())
        .unwrap_or_default();
    v.retain(|p| p.extension().is_some_and(|e| e == "png"));
    v.sort();
    v
}

fn mtime(path: &Path) -> std::time::SystemTime {
    std::fs::metadata(path).unwrap().modified().unwrap()
}

#[test]
fn grid_order_names_and_defaults() {
    let mut s = spec(&["16", "4", "adaptive"], &[0, 1]);
    s.variants = vec![Variant::Original, Variant::RewardNorm];
    let cells = s.cells().unwrap();
    assert_eq!(cells.len(), 2 * 3 * 2);
    let names: Vec<String> = cells.iter().map(|c| c.name()).collect();
    assert_eq!(names[0], "cartpole-original-n4-s0");
    assert_eq!(names[1], "cartpole-original-n4-s1");
    assert_eq!(names[2], "cartpole-original-n16-s0");
    assert_eq!(names[4], "cartpole-original-adaptive-s0");
    assert_eq!(names[6], "cartpole-reward-norm-n4-s0");
    assert!(cells.iter().enumerate().all(|(i, c)| c.index == i));
    // reward-norm is `original` on the normalized reward, with c_UCB = 0.5 (Fig. 3-5).
    let cfg = s.config(&cells[6], 1).unwrap();
    assert_eq!(cfg.env, "cartpole-norm");
    assert_eq!(cfg.preset, "reward-norm");
    assert_eq!(cfg.search.c, grove::search::CSchedule::constant(0.5));
    assert!(cfg.search.exploration_bias);
    assert_eq!(cfg.budget, Budget::Simulations(3000));
    assert_eq!(cfg.net.hidden, 32);
    let adaptive = s.config(&cells[4], 1).unwrap();
    assert!(matches!(
        adaptive.search.simulations,
        grove::search::Simulations::Adaptive { .. }
    ));
    // Defaults per environment, and parsing.
    assert_eq!(sweep::default_grid("cartpole"), vec![4, 8, 16, 32, 64]);
    assert_eq!(sweep::default_grid("mountaincar"), vec![16, 32, 64, 128]);
    assert_eq!(sweep::default_grid("racecar"), vec![16, 32, 64, 128]);
    assert_eq!(sweep::default_grid("acrobot"), vec![8, 16, 32, 64, 128]);
    let mut d = spec(&[], &[0]);
    d.envs = vec!["acrobot".into()];
    assert_eq!(d.cells().unwrap().len(), 5);
    assert_eq!("thesis".parse::<Variant>().unwrap(), Variant::Chapter4);
    assert_eq!("adaptive".parse::<Sims>().unwrap(), Sims::Adaptive);
    assert_eq!("adaptive-n".parse::<Sims>().unwrap(), Sims::AdaptiveN);
    assert!("no-such".parse::<Variant>().is_err());
    assert!("0".parse::<Sims>().is_err());
    let mut bad = spec(&["4"], &[0]);
    bad.envs = vec!["cartpole-norm".into()];
    assert!(bad.cells().unwrap_err().to_string().contains("reward-norm"));
}

#[test]
fn final_return_is_the_mean_over_the_last_15_percent_of_the_budget() {
    let ep = |wall_s: f64, cum_sims: f64, ret: f64| EpisodePoint {
        wall_s,
        cum_sims,
        ret,
        ..EpisodePoint::default()
    };
    let eps = [
        ep(10.0, 100.0, 1.0),
        ep(80.0, 500.0, 2.0),
        ep(86.0, 900.0, 4.0),
        ep(99.0, 1000.0, 6.0),
    ];
    // Time budget 100 s: episodes ending at or after 85 s.
    assert_eq!(sweep::final_return(Budget::Seconds(100.0), &eps), 5.0);
    // Simulation budget 1000: episodes ending at or after 850 simulations.
    assert_eq!(sweep::final_return(Budget::Simulations(1000), &eps), 5.0);
    assert_eq!(sweep::final_return(Budget::Simulations(1100), &eps), 6.0);
    // None in the window: the last episode.
    assert_eq!(sweep::final_return(Budget::Seconds(1000.0), &eps[..2]), 2.0);
    assert!(sweep::final_return(Budget::Seconds(1.0), &[]).is_nan());
}

#[test]
fn two_cell_sweep_finishes_merges_plots_and_a_rerun_skips_both() {
    let dir = tmp("two");
    let s = spec(&["4", "8"], &[0]);
    let events = std::sync::Mutex::new(vec![]);
    let record = |e: &Event| {
        let tag = match e {
            Event::Plan { todo, finished } => format!("plan {todo} {finished}"),
            Event::Skipped { cell } => format!("skip {}", cell.index),
            Event::Busy { cell } => format!("busy {}", cell.index),
            Event::Started { cell } => format!("start {}", cell.index),
            Event::Progress { .. } => return,
            Event::Finished { cell, .. } => format!("done {}", cell.index),
            Event::Failed { cell, error } => format!("fail {} {error}", cell.index),
        };
        events.lock().unwrap().push(tag);
    };
    let out = sweep::run(&s, &dir, &every_cell(2), &record).unwrap();
    assert_eq!((out.ran, out.skipped), (2, 0), "{:?}", out.failed);
    assert!(out.failed.is_empty());
    {
        let ev = events.lock().unwrap();
        assert_eq!(ev[0], "plan 2 0");
        assert!(ev.contains(&"done 0".to_string()) && ev.contains(&"done 1".to_string()));
    }
    let cells = s.cells().unwrap();
    for c in &cells {
        assert!(
            sweep::is_finished(&sweep::cell_dir(&dir, c)),
            "{}",
            c.name()
        );
    }
    assert!(dir.join("sweep.toml").is_file());

    let merged = sweep::merge(&dir).unwrap();
    assert!(merged.missing.is_empty());
    assert_eq!(merged.results.len(), 2);
    let sims: Vec<Option<u32>> = merged.results.iter().map(|r| r.sims).collect();
    assert_eq!(sims, vec![Some(4), Some(8)]);
    for r in &merged.results {
        assert_eq!(
            (r.env.as_str(), r.variant.as_str(), r.seed),
            ("cartpole", "adaptive-norm", 0)
        );
        assert!(r.episodes > 0 && r.simulations >= 3000);
        assert!(r.final_return.is_finite() && r.final_return > 0.0);
    }
    let (header, rows) = grove::report::read_csv(&dir.join("results.csv")).unwrap();
    assert_eq!(header, sweep::RESULT_COLUMNS);
    assert_eq!(rows.len(), 2);
    assert_eq!(rows[0][..4], ["cartpole", "adaptive-norm", "4", "0"]);
    assert_eq!(rows[1][..4], ["cartpole", "adaptive-norm", "8", "0"]);

    // Figures: return, entropy, loss, final return, root Q; non-empty PNGs with SVGs beside them.
    let figs = pngs(&dir.join("figures"));
    let names: Vec<String> = figs
        .iter()
        .map(|p| p.file_stem().unwrap().to_string_lossy().into_owned())
        .collect();
    for want in [
        "cartpole-adaptive-norm-return",
        "cartpole-adaptive-norm-entropy",
        "cartpole-adaptive-norm-loss",
        "cartpole-final-return",
        "cartpole-root-q",
    ] {
        assert!(
            names.iter().any(|n| n == want),
            "{want} missing in {names:?}"
        );
    }
    for f in &figs {
        assert!(is_png(f), "{} is not a non-empty PNG", f.display());
        assert!(f.with_extension("svg").is_file());
    }
    let report = std::fs::read_to_string(dir.join("report.md")).unwrap();
    assert!(report.contains("Machine:") && report.contains("cores"));
    assert!(report.contains("| adaptive-norm | 4 | 1 |"), "{report}");
    assert!(report.contains("| adaptive-norm | 8 | 1 |"), "{report}");
    assert_eq!(report.matches("← best").count(), 1, "{report}");
    assert!(report.contains("](figures/cartpole-final-return.png)"));

    // A second run skips both cells and leaves them untouched.
    let summaries: Vec<_> = cells
        .iter()
        .map(|c| mtime(&sweep::cell_dir(&dir, c).join("summary.json")))
        .collect();
    let again = sweep::run(&s, &dir, &every_cell(2), &quiet).unwrap();
    assert_eq!((again.ran, again.skipped), (0, 2));
    for (c, t) in cells.iter().zip(summaries) {
        assert_eq!(mtime(&sweep::cell_dir(&dir, c).join("summary.json")), t);
    }
    // The same folder with other settings is refused rather than mixed.
    let mut other = s.clone();
    other.budget = Budget::Simulations(4000);
    let err = sweep::run(&other, &dir, &every_cell(1), &quiet).unwrap_err();
    assert!(err.to_string().contains("different settings"), "{err}");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_killed_sweep_resumes_and_completes() {
    let dir = tmp("resume");
    let s = spec(&["4"], &[0, 1]);
    let cells = s.cells().unwrap();
    // Only cell 0 ran (as one task of a job array would).
    let one = sweep::run(
        &s,
        &dir,
        &RunOptions {
            jobs: 1,
            only: Some(0),
            shuffle: None,
        },
        &quiet,
    )
    .unwrap();
    assert_eq!((one.ran, one.skipped), (1, 0));
    let partial = sweep::merge(&dir).unwrap();
    assert_eq!(partial.results.len(), 1);
    assert_eq!(partial.missing, vec![cells[1].name()]);
    // Cell 1 was killed mid-way: records without a summary, and a half-written last row.
    let one = sweep::run(
        &s,
        &dir,
        &RunOptions {
            jobs: 1,
            only: Some(1),
            shuffle: None,
        },
        &quiet,
    )
    .unwrap();
    assert_eq!(one.ran, 1);
    let c1 = sweep::cell_dir(&dir, &cells[1]);
    std::fs::remove_file(c1.join("summary.json")).unwrap();
    let mut csv = std::fs::read_to_string(c1.join("episodes.csv")).unwrap();
    csv.push_str("999,0,1.5,12");
    std::fs::write(c1.join("episodes.csv"), csv).unwrap();
    std::fs::write(c1.join("stale-file"), b"x").unwrap();
    let t0 = mtime(&sweep::cell_dir(&dir, &cells[0]).join("summary.json"));

    let resumed = sweep::run(&s, &dir, &every_cell(2), &quiet).unwrap();
    assert_eq!((resumed.ran, resumed.skipped), (1, 1));
    assert_eq!(
        mtime(&sweep::cell_dir(&dir, &cells[0]).join("summary.json")),
        t0
    );
    // The unfinished cell was rerun from scratch.
    assert!(!c1.join("stale-file").exists());
    assert!(sweep::is_finished(&c1));
    let text = std::fs::read_to_string(c1.join("episodes.csv")).unwrap();
    assert!(!text.contains("999,0,1.5,12"));
    let merged = sweep::merge(&dir).unwrap();
    assert!(merged.missing.is_empty());
    let seeds: Vec<u64> = merged.results.iter().map(|r| r.seed).collect();
    assert_eq!(seeds, vec![0, 1]);
    assert!(merged.report_md.is_file());
    // A cell index past the grid is an error naming the size.
    let err = sweep::run(
        &s,
        &dir,
        &RunOptions {
            jobs: 1,
            only: Some(7),
            shuffle: None,
        },
        &quiet,
    )
    .unwrap_err();
    assert!(err.to_string().contains("2 cells"), "{err}");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn state_maps_visited_states_and_root_q_figures_are_drawn() {
    let dir = tmp("maps");
    std::fs::create_dir_all(&dir).unwrap();
    let grid = StateGrid {
        x_label: "car position (m)".into(),
        y_label: "car velocity (m per step)".into(),
        x_range: (-1.2, 0.6),
        y_range: (-0.07, 0.07),
        nx: 20,
        ny: 16,
    };
    let pts = grid.points();
    assert_eq!(pts.len(), 320);
    let snaps: Vec<MapSnapshot> = (0..3)
        .map(|k| MapSnapshot {
            label: format!("after episode {}", 10 * k),
            value: pts.iter().map(|p| p[0] as f64 * k as f64).collect(),
            entropy: pts.iter().map(|p| (p[1] as f64).abs() * 10.0).collect(),
            argmax: pts
                .iter()
                .map(|p| if p[1] > 0.0 { 2.0 } else { 0.0 })
                .collect(),
        })
        .collect();
    let actions: Vec<String> = ["push left", "no push", "push right"]
        .map(String::from)
        .to_vec();
    let files = figures::map_figures("test", &grid, &snaps, &actions, &dir.join("m")).unwrap();
    assert_eq!(files.len(), 6);
    for stem in ["m-value", "m-entropy", "m-argmax"] {
        assert!(is_png(&dir.join(format!("{stem}.png"))), "{stem}");
    }
    let visited = Visited {
        obs: (0..500)
            .map(|i| {
                [
                    -0.5 + 0.5 * (i as f64 * 0.05).sin(),
                    0.05 * (i as f64 * 0.05).cos(),
                ]
            })
            .collect(),
        action: (0..500).map(|i| (i % 3) as u32).collect(),
        disagree: (0..500).map(|i| i % 7 == 0).collect(),
    };
    figures::visited_figure("test", &grid, &visited, &actions, &dir.join("v")).unwrap();
    assert!(is_png(&dir.join("v.png")));
    let trace = |episode| RootQTrace {
        episode,
        steps: (0..10).map(|s| s as f64).collect(),
        q_norm: (0..10).map(|s| vec![0.1 * s as f64, -0.1, 0.0]).collect(),
        // Unvisited edges have an infinite bound.
        explore: (0..10).map(|_| vec![0.2, f64::INFINITY, 0.1]).collect(),
    };
    figures::root_q_figure(
        "test",
        &[("original".into(), trace(0), Some(trace(9)))],
        &actions,
        &dir.join("q"),
    )
    .unwrap();
    assert!(is_png(&dir.join("q.png")));
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn cli_runs_cells_one_by_one_then_merges_and_plots() {
    let dir = tmp("cli");
    std::fs::create_dir_all(&dir).unwrap();
    let cfg = dir.join("small.toml");
    std::fs::write(&cfg, "net.hidden = 32\n").unwrap();
    let out = dir.join("sw");
    let grove = |args: &[&str]| {
        let o = Command::new(env!("CARGO_BIN_EXE_grove"))
            .args(args)
            .output()
            .expect("grove runs");
        let text = format!(
            "{}{}",
            String::from_utf8_lossy(&o.stdout),
            String::from_utf8_lossy(&o.stderr)
        );
        assert!(o.status.success(), "grove {args:?} failed: {text}");
        text
    };
    let base = [
        "sweep",
        "--env",
        "cartpole",
        "--n-mcts",
        "4,8",
        "--seeds",
        "1",
        "--budget",
        "3000sims",
        "--threads",
        "1",
        "--quiet",
        "--config",
        cfg.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
    ];
    let listed = grove(&[&base[..], &["--list"]].concat());
    assert!(listed.contains("2 cells"), "{listed}");
    assert!(listed.contains("cartpole-chapter4-n8-s0"), "{listed}");
    for k in ["0", "1"] {
        let text = grove(&[&base[..], &["--cell", k]].concat());
        assert!(text.contains("1 cell(s) run"), "{text}");
    }
    let text = grove(&["sweep", "merge", out.to_str().unwrap()]);
    assert!(text.contains("merged 2 cells"), "{text}");
    let (_, rows) = grove::report::read_csv(&out.join("results.csv")).unwrap();
    assert_eq!(rows.len(), 2);
    assert!(is_png(&out.join("figures/cartpole-final-return.png")));
    // `grove plot` on a single run folder.
    let run = out.join("cells/cartpole-chapter4-n4-s0");
    let text = grove(&["plot", run.to_str().unwrap()]);
    assert!(text.contains("figure files"), "{text}");
    assert!(is_png(&run.join("figures/cartpole-chapter4-return.png")));
    // The whole sweep again: both skipped, merged at the end.
    let text = grove(&base);
    assert!(text.contains("0 cell(s) run, 2 skipped"), "{text}");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn the_committed_experiment_parses_and_bad_ones_are_refused() {
    use grove::sweep::reproduce::{Experiment, THESIS};
    let e = Experiment::parse(THESIS, "reproduce.toml").unwrap();
    assert!(
        e.seeds >= 10,
        "the thesis's comparisons need at least 10 seeds per arm"
    );
    assert!(e.comparisons.len() >= 15);
    let bad_arm = THESIS.replace(
        "b = \"ch3-cartpole/original/16\"",
        "b = \"ch3-cartpole/original/17\"",
    );
    let err = Experiment::parse(&bad_arm, "x.toml")
        .unwrap_err()
        .to_string();
    assert!(err.contains("original/17"), "{err}");
    let no_margin = THESIS.replace("margin = 20.0", "");
    let err = Experiment::parse(&no_margin, "x.toml")
        .unwrap_err()
        .to_string();
    assert!(err.contains("margin"), "{err}");
    let err = Experiment::parse("title = 3", "x.toml")
        .unwrap_err()
        .to_string();
    assert!(err.contains("x.toml"), "{err}");
}

#[test]
fn reproduce_quick_runs_every_group_and_tests_every_comparison() {
    use grove::sweep::reproduce::{self, Experiment, THESIS};
    let dir = tmp("reproduce-quick");
    let e = Experiment::parse(THESIS, "reproduce.toml").unwrap();
    let report = reproduce::run(&e, &dir, true, 2, &|_, _| {}).unwrap();
    let md = std::fs::read_to_string(&report).unwrap();
    for c in &e.comparisons {
        assert!(md.contains(&c.claim), "report lacks `{}`", c.claim);
    }
    let (header, rows) = grove::report::read_csv(&dir.join("comparisons.csv")).unwrap();
    assert_eq!(rows.len(), e.comparisons.len());
    let p = header.iter().position(|h| h == "p").unwrap();
    assert!(rows.iter().all(|r| r[p].parse::<f64>().is_ok()));
    let (_, arms) = grove::report::read_csv(&dir.join("arms.csv")).unwrap();
    assert_eq!(arms.len(), e.arms().len());
    // Every cell of every group ran (2 seeds per arm) and a rerun skips them all.
    for g in &e.groups {
        let cells = g.spec(&e, true).unwrap().cells().unwrap();
        for c in &cells {
            assert!(grove::sweep::is_finished(&grove::sweep::cell_dir(
                &dir.join(&g.name),
                c
            )));
        }
    }
    let ran = std::sync::atomic::AtomicUsize::new(0);
    reproduce::run(&e, &dir, true, 2, &|_, ev| {
        if matches!(ev, grove::sweep::Event::Started { .. }) {
            ran.fetch_add(1, std::sync::atomic::Ordering::SeqCst);
        }
    })
    .unwrap();
    assert_eq!(ran.into_inner(), 0);
}

/// A figure's SVG text (what its legends and titles say).
fn svg(dir: &Path, stem: &str) -> String {
    std::fs::read_to_string(dir.join("figures").join(format!("{stem}.svg")))
        .unwrap_or_else(|e| panic!("{stem}.svg: {e}"))
}

#[test]
fn adaptive_and_adaptive_n_cells_stay_apart_and_racecar_figures_name_actions() {
    let dir = tmp("adaptive-kinds");
    let mut s = spec(&["4", "adaptive", "adaptive-n"], &[0]);
    s.envs = vec!["racecar".into()];
    s.variants = vec![Variant::Original];
    let out = sweep::run(&s, &dir, &every_cell(2), &quiet).unwrap();
    assert!(out.failed.is_empty(), "{:?}", out.failed);
    let merged = sweep::merge(&dir).unwrap();
    // Two adaptive kinds, two rows, in grid order; `sims` keeps telling fixed from adaptive.
    let kinds: Vec<Sims> = merged.results.iter().map(|r| r.n_mcts).collect();
    assert_eq!(kinds, vec![Sims::Fixed(4), Sims::Adaptive, Sims::AdaptiveN]);
    let sims: Vec<Option<u32>> = merged.results.iter().map(|r| r.sims).collect();
    assert_eq!(sims, vec![Some(4), None, None]);
    let (header, rows) = grove::report::read_csv(&dir.join("results.csv")).unwrap();
    assert_eq!(header, sweep::RESULT_COLUMNS);
    let col: Vec<&str> = rows.iter().map(|r| r[2].as_str()).collect();
    assert_eq!(col, ["4", "adaptive", "adaptive-n"]);
    for r in &rows {
        assert!(r[2].parse::<Sims>().is_ok(), "old readers parse `{}`", r[2]);
    }
    let report = std::fs::read_to_string(dir.join("report.md")).unwrap();
    assert!(
        report.contains("| original | adaptive (4-1, 4-2) | 1 |"),
        "{report}"
    );
    assert!(
        report.contains("| original | adaptive-n (4-1) | 1 |"),
        "{report}"
    );
    assert!(report.contains("95% percentile-bootstrap"), "{report}");
    assert!(!report.contains("min-max"), "{report}");
    // Every figure that compares n_MCTS settings has both adaptive lines, labelled apart.
    let both = "adaptive n_MCTS + tau (4-1, 4-2)";
    let alone = "adaptive n_MCTS (4-1)";
    for stem in [
        "racecar-original-return",
        "racecar-original-entropy",
        "racecar-original-loss",
        "racecar-original-adaptive",
        "racecar-final-return",
        "racecar-original-map-value",
        "racecar-original-visited",
    ] {
        let text = svg(&dir, stem);
        assert!(
            text.contains(both) && text.contains(alone),
            "{stem} lacks a kind"
        );
        assert!(!text.contains("min-max"), "{stem}");
    }
    // One map figure per kind for all three rows, with one colour bar; racecar's actions by name.
    let value = svg(&dir, "racecar-original-map-value");
    assert_eq!(value.matches("V(s) (predicted return)").count(), 1);
    assert!(value.contains("n_MCTS = 4"));
    for stem in ["racecar-original-map-argmax", "racecar-original-visited"] {
        let text = svg(&dir, stem);
        for name in [
            "reverse, steer left",
            "no throttle, straight",
            "forward, steer right",
        ] {
            assert!(text.contains(name), "{stem} lacks `{name}`");
        }
        assert!(!text.contains("action 0"), "{stem}");
    }
    // `original` does not normalize: its root Q is plain root Q.
    let q = svg(&dir, "racecar-root-q");
    assert!(q.contains("root Q; band") && !q.contains("normalized"));
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn mean_band_is_the_bootstrap_interval_of_the_mean_over_seeds() {
    // Ten seeds, each a constant k = 0..9 over x in [0, 10].
    let runs: Vec<Vec<(f64, f64)>> = (0..10)
        .map(|k| (0..=10).map(|x| (x as f64, k as f64)).collect())
        .collect();
    let s = figures::mean_band(&runs, 11);
    assert_eq!(s.points.len(), 11);
    assert_eq!(s.band.len(), 11);
    let vals: Vec<f64> = (0..10).map(|k| k as f64).collect();
    let want = grove::report::stats::bootstrap_mean_ci(
        &vals,
        figures::CI_LEVEL,
        figures::CI_RESAMPLES,
        figures::CI_SEED,
    );
    assert_eq!(figures::seed_ci(&vals), want);
    for (&(x, m), &(bx, lo, hi)) in s.points.iter().zip(&s.band) {
        assert_eq!(x, bx);
        assert!((m - 4.5).abs() < 1e-12);
        assert_eq!((lo, hi), want);
        // Narrower than the min-max range (0, 9) and around the mean.
        assert!(0.0 < lo && lo < m && m < hi && hi < 9.0, "{lo} {hi}");
        assert!(hi - lo < 0.5 * 9.0, "{}", hi - lo);
    }
    // One seed: a line without a band.
    let one = figures::mean_band(&runs[..1], 11);
    assert_eq!(one.points.len(), 11);
    assert!(one.band.is_empty());

    // The legends say so.
    let dir = tmp("band-legend");
    std::fs::create_dir_all(&dir).unwrap();
    let records: Vec<figures::RunRecords> = (0..10)
        .map(|seed| figures::RunRecords {
            env: "cartpole".into(),
            variant: "chapter4".into(),
            sims: Sims::Fixed(16),
            seed,
            axis: figures::TimeAxis::WallClock,
            episodes: (0..30)
                .map(|e| EpisodePoint {
                    wall_s: e as f64,
                    ret: (e + seed) as f64,
                    entropy: 0.5,
                    value_loss: 1.0,
                    policy_loss: 0.5,
                    ..EpisodePoint::default()
                })
                .collect(),
            final_return: seed as f64,
            sims_per_decision: 16.0,
        })
        .collect();
    figures::episode_figures(&records, &dir).unwrap();
    let text = std::fs::read_to_string(dir.join("cartpole-chapter4-return.svg")).unwrap();
    assert!(text.contains("n_MCTS = 16 (mean, 95% CI of 10 seeds)"));
    assert!(!text.contains("min-max"));
    let text = std::fs::read_to_string(dir.join("cartpole-final-return.svg")).unwrap();
    assert!(text.contains("95% CI bars") && !text.contains("min-max"));
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn maps_of_several_n_mcts_share_one_colour_scale_and_visited_panels_one_legend() {
    use grove::sweep::figures::{MapRow, VisitedRow};
    let grid = StateGrid {
        x_label: "x (m)".into(),
        y_label: "y (m)".into(),
        x_range: (0.0, 1.0),
        y_range: (0.0, 1.0),
        nx: 4,
        ny: 4,
    };
    let snap = |label: &str, v: f64| MapSnapshot {
        label: label.into(),
        value: vec![v; 16],
        entropy: vec![v / 100.0; 16],
        argmax: vec![1.0; 16],
    };
    // n = 4 in [0, 1], two snapshots; n = 64 in [100, 200], one.
    let small = [snap("episode 10", 0.0), snap("final", 1.0)];
    let large = [snap("final", 100.0), snap("final", 200.0)];
    let rows = [
        MapRow {
            label: "n_MCTS = 4",
            snaps: &small,
        },
        MapRow {
            label: "n_MCTS = 64",
            snaps: &large[..1],
        },
    ];
    let actions: Vec<String> = ["left", "none", "right"].map(String::from).to_vec();
    let specs = figures::map_specs("test", &grid, &rows, &actions);
    for (_, fig) in &specs {
        // Two rows of two columns in one figure, the missing snapshot an empty panel.
        assert_eq!(fig.panels.len(), 4);
        assert_eq!(fig.cols, 2);
        assert!(fig.panels[3].values.is_empty());
    }
    assert_eq!(specs[0].0, "value");
    assert_eq!(
        grove::report::plot::heatmap_scale(&specs[0].1),
        (0.0, 100.0)
    );
    assert_eq!(specs[0].1.panels[2].title, "n_MCTS = 64: final");
    assert_eq!(specs[2].1.categories.as_deref(), Some(&actions[..]));

    let visited = |n: usize| Visited {
        obs: (0..n).map(|i| [i as f64 / n as f64, 0.5]).collect(),
        action: (0..n).map(|i| (i % 3) as u32).collect(),
        disagree: (0..n).map(|i| i % 2 == 0).collect(),
    };
    let (a, b) = (visited(10), visited(40));
    let vrows = [
        VisitedRow {
            label: "n_MCTS = 4",
            visited: &a,
        },
        VisitedRow {
            label: "n_MCTS = 64",
            visited: &b,
        },
    ];
    let fig = figures::visited_spec("test", &grid, &vrows, &actions);
    assert_eq!(fig.panels.len(), 2);
    assert!(fig.panels[1].title.starts_with("n_MCTS = 64: 40 decisions"));
    let names: Vec<&str> = fig.legend.iter().map(|e| e.name.as_str()).collect();
    assert_eq!(
        names,
        [
            "search chose left",
            "search chose none",
            "search chose right",
            "network argmax differs from the search"
        ]
    );
    // The panels draw no legend of their own.
    assert!(
        fig.panels
            .iter()
            .all(|p| p.series.iter().all(|s| s.name.is_empty()))
    );
    let dir = tmp("shared-scale");
    std::fs::create_dir_all(&dir).unwrap();
    figures::map_rows_figures("test", &grid, &rows, &actions, &dir.join("m")).unwrap();
    figures::visited_rows_figure("test", &grid, &vrows, &actions, &dir.join("v")).unwrap();
    for stem in ["m-value", "m-entropy", "m-argmax", "v"] {
        assert!(is_png(&dir.join(format!("{stem}.png"))), "{stem}");
    }
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn root_q_says_normalized_only_for_runs_that_normalize() {
    use grove::search::QNorm;
    use grove::sweep::figures::RootQLabel;
    let raw = RootQLabel::from("original, n_MCTS = 16");
    assert_eq!(raw.y_label(), "root Q; band: +- exploration term");
    let label = |q_norm, reward_norm| {
        RootQLabel {
            name: "x".into(),
            q_norm,
            reward_norm,
        }
        .y_label()
    };
    assert!(label(QNorm::Moments, false).contains("normalized by moments"));
    assert!(label(QNorm::None, true).contains("normalized rewards"));
    assert!(label(QNorm::MinMax, false).contains("min-max normalized"));
    let both = label(QNorm::Moments, true);
    assert!(both.contains("moments") && both.contains("normalized rewards"));
}
