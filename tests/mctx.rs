//! grove's `muzero` preset and Gumbel search against mctx's `muzero_policy` and
//! `gumbel_muzero_policy` on hashed MDPs: the cases `scripts/mctx-check.py` wrote with mctx
//! (tests/data/mctx, or the folder `GROVE_MCTX_CASES` names, as CI regenerates them), searched
//! again here with `TableModel` and compared root visit for root visit.
//!
//! mctx breaks near-ties with 1e-7 uniform noise and computes Q as `r + d * V(child)` where
//! grove keeps `W / n`, so a root whose two best scores differ by less than that may split its
//! visits differently; the test allows that on at most 2% of the roots (it has been 0 so far),
//! and prints every mismatch.

use grove::Planner;
use grove::model::TableModel;
use grove::search::{Formula, GumbelParams, QNorm, SearchConfig, Simulations};
use serde::Deserialize;
use std::path::PathBuf;

#[derive(Deserialize)]
struct Case {
    kind: String,
    simulations: u32,
    table: TableModel,
    roots: Vec<u32>,
    legal: Option<Vec<bool>>,
    muzero_visits: Vec<Vec<u32>>,
    gumbel_visits: Vec<Vec<u32>>,
    gumbel_action: Vec<u32>,
    gumbel_weights: Vec<Vec<f32>>,
}

fn cases() -> Vec<(PathBuf, Case)> {
    let dir = std::env::var_os("GROVE_MCTX_CASES")
        .map(PathBuf::from)
        .unwrap_or_else(|| PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("tests/data/mctx"));
    let mut out: Vec<(PathBuf, Case)> = std::fs::read_dir(&dir)
        .unwrap_or_else(|e| panic!("{}: {e}", dir.display()))
        .map(|e| e.unwrap().path())
        .filter(|p| p.extension().is_some_and(|x| x == "json"))
        .map(|p| {
            let text = std::fs::read_to_string(&p).unwrap();
            let case: Case =
                serde_json::from_str(&text).unwrap_or_else(|e| panic!("{}: {e}", p.display()));
            (p, case)
        })
        .collect();
    out.sort_by(|a, b| a.0.cmp(&b.0));
    assert!(
        out.len() >= 6,
        "the mctx cases are missing in {}",
        dir.display()
    );
    out
}

fn search(case: &Case, cfg: SearchConfig) -> grove::search::Results {
    let b = case.roots.len();
    let cfg = SearchConfig {
        simulations: Simulations::Fixed {
            n: case.simulations,
        },
        max_depth: case.simulations + 1,
        tree_reuse: false,
        gamma: 1.0,
        ..cfg
    };
    let keys = (0..b as u64).collect();
    let mut p = Planner::for_model(Box::new(case.table.clone()), cfg, keys, 2).unwrap();
    let roots: Vec<f32> = case.roots.iter().map(|&r| r as f32).collect();
    match &case.legal {
        Some(legal) => p.plan_legal(&roots, legal).unwrap().clone(),
        None => p.plan(&roots).unwrap().clone(),
    }
}

/// Roots whose visit counts differ from mctx's, as `(case, root, grove's, mctx's)`.
fn compare(name: &str, got: &grove::search::Results, want: &[Vec<u32>]) -> Vec<String> {
    let a = got.actions;
    let mut bad = Vec::new();
    for (t, w) in want.iter().enumerate() {
        let g = &got.visits[t * a..(t + 1) * a];
        if g != w.as_slice() {
            bad.push(format!("{name} root {t}: grove {g:?}, mctx {w:?}"));
        }
    }
    bad
}

fn allowed(roots: usize) -> usize {
    roots / 50
}

#[test]
fn muzero_preset_matches_mctx_muzero_policy() {
    let (mut bad, mut roots) = (Vec::new(), 0);
    for (path, case) in cases() {
        let cfg = SearchConfig {
            root_noise: None,
            ..SearchConfig::preset("muzero").unwrap()
        };
        assert_eq!(cfg.q_norm, QNorm::ParentAndSiblings);
        let r = search(&case, cfg);
        let name = format!("{} ({})", path.display(), case.kind);
        bad.extend(compare(&name, &r, &case.muzero_visits));
        roots += case.roots.len();
    }
    for line in &bad {
        eprintln!("{line}");
    }
    eprintln!("muzero: {} of {roots} roots differ from mctx", bad.len());
    assert!(
        bad.len() <= allowed(roots),
        "{} of {roots} roots differ",
        bad.len()
    );
}

#[test]
fn gumbel_matches_mctx_gumbel_muzero_policy() {
    let (mut bad, mut roots) = (Vec::new(), 0);
    for (path, case) in cases() {
        let cfg = SearchConfig {
            formula: Formula::Gumbel,
            q_norm: QNorm::None,
            gumbel: GumbelParams {
                max_considered: 16,
                c_visit: 50.0,
                c_scale: 0.1,
                noise_scale: 0.0,
            },
            ..SearchConfig::preset("gumbel").unwrap()
        };
        let r = search(&case, cfg);
        let name = format!("{} ({})", path.display(), case.kind);
        let mismatched = compare(&name, &r, &case.gumbel_visits);
        let a = r.actions;
        for t in 0..case.roots.len() {
            let row = format!("{name} root {t}");
            if mismatched.iter().any(|m| m.starts_with(&format!("{row}:"))) {
                continue;
            }
            assert_eq!(r.action[t], case.gumbel_action[t], "{row}: the action");
            for k in 0..a {
                let (g, m) = (r.policy[t * a + k], case.gumbel_weights[t][k]);
                assert!(
                    (g - m).abs() < 2e-4,
                    "{row}: policy target {k}: grove {g}, mctx {m}"
                );
            }
        }
        bad.extend(mismatched);
        roots += case.roots.len();
    }
    for line in &bad {
        eprintln!("{line}");
    }
    eprintln!("gumbel: {} of {roots} roots differ from mctx", bad.len());
    assert!(
        bad.len() <= allowed(roots),
        "{} of {roots} roots differ",
        bad.len()
    );
}
