//! `grove bench` as a library: every combination measured once, phase shares that add up, records
//! on disk, and bad specs refused before any case runs.

use grove::backend::gpu::AdapterChoice;
use grove::bench::{self, BenchSpec, NetKind};
use grove::planner::BackendChoice;

fn spec() -> BenchSpec {
    BenchSpec {
        env: "cartpole".into(),
        batches: vec![1, 8],
        sims: vec![4, 8],
        nets: vec![NetKind::Mlp, NetKind::Uniform],
        hidden: 16,
        backends: vec![BackendChoice::Cpu],
        adapter: AdapterChoice::Auto,
        repeats: 3,
        threads: 1,
        presets: vec!["thesis".into(), "gumbel".into()],
    }
}

#[test]
fn every_combination_gets_a_row_with_shares_and_records() {
    let spec = spec();
    let mut seen = 0;
    let rows = bench::run(&spec, |done, total, row| {
        assert!(row.is_ok(), "{:?}", row.err());
        assert_eq!(total, 16);
        seen = done;
    })
    .unwrap();
    assert_eq!(seen, 16);
    assert_eq!(rows.len(), 16);
    assert_eq!(rows.iter().filter(|r| r.preset == "gumbel").count(), 8);
    for r in &rows {
        assert!(r.sims_per_s > 0.0 && r.median_s > 0.0, "{r:?}");
        assert!(r.min_s <= r.median_s && r.median_s <= r.max_s, "{r:?}");
        assert_eq!(r.repeats, 3);
        let expected = r.batch as f64 * r.sims as f64 / r.median_s;
        assert!((r.sims_per_s - expected).abs() <= 1e-6 * expected);
        let sum = r.select + r.expand + r.evaluate + r.backup + r.other;
        assert!((sum - 1.0).abs() < 1e-6, "shares sum to {sum}: {r:?}");
        assert!(r.select > 0.0 && r.evaluate > 0.0, "{r:?}");
        match r.net.as_str() {
            // 2 (O h + h h + (A + 1) h) with O = 4, h = 16, A = 2.
            "mlp" => assert_eq!(r.flop_per_leaf, 2 * (4 * 16 + 16 * 16 + 3 * 16)),
            _ => assert_eq!((r.flop_per_leaf, r.hidden), (0, 0)),
        }
    }
    let table = bench::table(&rows);
    assert_eq!(table.lines().count(), 17, "{table}");

    let dir = std::env::temp_dir().join(format!("grove-test-bench-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let files = bench::write_records(&rows, &dir).unwrap();
    let jsonl = std::fs::read_to_string(dir.join("bench.jsonl")).unwrap();
    assert_eq!(jsonl.lines().count(), 16);
    for line in jsonl.lines() {
        let v: serde_json::Value = serde_json::from_str(line).unwrap();
        for key in [
            "backend",
            "adapter",
            "env",
            "preset",
            "batch",
            "sims",
            "net",
            "hidden",
            "sims_per_s",
            "median_s",
            "min_s",
            "max_s",
            "repeats",
            "select",
            "expand",
            "evaluate",
            "backup",
        ] {
            assert!(v.get(key).is_some(), "no `{key}` in {line}");
        }
    }
    let png = std::fs::read(dir.join("bench.png")).unwrap();
    assert!(png.len() > 1000 && png.starts_with(b"\x89PNG"));
    assert!(files.iter().all(|f| f.exists()));
}

#[test]
fn bad_specs_are_refused_before_any_case() {
    let cases: Vec<(&str, BenchSpec)> = vec![
        (
            "B must be at least 1",
            BenchSpec {
                batches: vec![0],
                ..spec()
            },
        ),
        (
            "n_MCTS must be at least 1",
            BenchSpec {
                sims: vec![4, 0],
                ..spec()
            },
        ),
        (
            "--repeats",
            BenchSpec {
                repeats: 0,
                ..spec()
            },
        ),
        (
            "unknown environment",
            BenchSpec {
                env: "pong".into(),
                ..spec()
            },
        ),
        (
            "--net needs at least one value",
            BenchSpec {
                nets: vec![],
                ..spec()
            },
        ),
    ];
    for (want, bad) in cases {
        let mut ran = false;
        let err = bench::run(&bad, |_, _, _| ran = true)
            .unwrap_err()
            .to_string();
        assert!(err.contains(want), "`{err}` should mention `{want}`");
        assert!(!ran, "a case ran before `{want}` was reported");
    }
    assert!("mlp".parse::<NetKind>().is_ok());
    assert!(
        "resnet"
            .parse::<NetKind>()
            .unwrap_err()
            .to_string()
            .contains("valid: mlp, uniform")
    );
}
