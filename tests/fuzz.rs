//! Fuzzing on stable Rust with proptest: the TOML config loader, the CLI's argument parsing,
//! every environment's step on extreme and non-finite states and any action, and the planner
//! with random configs and shapes. Nothing here may panic: each call returns `Ok` or a grove
//! `Error`. `GROVE_FUZZ_CASES=N` runs N cases per property instead of the short default (the long
//! mode, e.g. `GROVE_FUZZ_CASES=20000 cargo test --release --test fuzz`).

use grove::eval::UniformEvaluator;
use grove::search::{SearchConfig, Simulations};
use grove::train::TrainConfig;
use grove::{BatchEnv, Planner, env};
use proptest::prelude::*;
use std::sync::Arc;

fn cases(short: u32) -> ProptestConfig {
    let n = std::env::var("GROVE_FUZZ_CASES")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(short);
    ProptestConfig {
        cases: n,
        failure_persistence: None,
        ..ProptestConfig::default()
    }
}

/// Config keys a user can write, with values of the wrong types and ranges among them.
fn toml_text() -> impl Strategy<Value = String> {
    let key = prop_oneof![
        Just("actors"),
        Just("threads"),
        Just("replay_size"),
        Just("seed"),
        Just("episode_limit"),
        Just("checkpoint_every_s"),
        Just("net.hidden"),
        Just("net.lr"),
        Just("net.batch_size"),
        Just("net.activation"),
        Just("net.trainer"),
        Just("search.gamma"),
        Just("search.capacity"),
        Just("search.max_depth"),
        Just("search.beta"),
        Just("search.q_norm"),
        Just("search.simulations.n"),
        Just("search.c.c_max"),
        Just("budget"),
        Just("env"),
        Just("no_such_key"),
    ];
    let value = prop_oneof![
        any::<i64>().prop_map(|v| v.to_string()),
        any::<f64>().prop_map(|v| format!("{v:?}")),
        Just("nan".to_string()),
        Just("-inf".to_string()),
        Just("\"\"".to_string()),
        Just("\"cartpole \"".to_string()),
        Just("\"moments\"".to_string()),
        Just("[1, 2]".to_string()),
        Just("{ a = 1 }".to_string()),
        "[a-z0-9 ]{0,12}".prop_map(|s| format!("\"{s}\"")),
    ];
    prop::collection::vec((key, value), 0..6).prop_map(|kv| {
        kv.into_iter()
            .map(|(k, v)| match k.split_once('.') {
                Some((table, rest)) => format!("[{table}]\n{rest} = {v}\n"),
                None => format!("{k} = {v}\n"),
            })
            .collect::<String>()
    })
}

proptest! {
    #![proptest_config(cases(64))]

    #[test]
    fn the_config_loader_never_panics(text in toml_text(), noise in "\\PC{0,40}") {
        let base = TrainConfig::preset("cartpole", "thesis").unwrap();
        for t in [text.clone(), noise.clone(), format!("{text}{noise}")] {
            if let Ok(cfg) = base.with_toml(&t, "fuzz.toml") {
                let _ = cfg.validate();
            }
        }
    }

    #[test]
    fn environments_step_any_state_and_refuse_bad_actions(
        which in 0usize..8,
        values in prop::collection::vec(
            prop_oneof![
                any::<f32>(),
                Just(f32::NAN),
                Just(f32::INFINITY),
                Just(f32::NEG_INFINITY),
                Just(f32::MAX),
                Just(-f32::MIN_POSITIVE),
                -10.0f32..10.0,
            ],
            1..64,
        ),
        action in any::<u32>(),
    ) {
        let name = &env::names()[which % env::names().len()];
        let e = env::make(name).unwrap();
        let s = e.state_size();
        let b = (values.len() / s).max(1);
        let states: Vec<f32> = (0..b * s).map(|i| values[i % values.len()]).collect();
        let a = e.num_actions() as u32;
        let actions: Vec<u32> = (0..b as u32).map(|i| (action.wrapping_add(i)) % (a + 1)).collect();
        let (mut next, mut r, mut t) = (vec![0.0; b * s], vec![0.0; b], vec![false; b]);
        let out = e.step(&states, &actions, &mut next, &mut r, &mut t);
        if actions.iter().any(|&x| x >= a) {
            prop_assert!(out.is_err(), "{name}: an invalid action was accepted");
        } else {
            prop_assert!(out.is_ok(), "{name}: {:?}", out.err());
        }
        let mut obs = vec![0.0; b * e.obs_size()];
        prop_assert!(e.observe(&states, &mut obs).is_ok());
        // Wrong shapes are errors too.
        prop_assert!(e.step(&states[..b * s - 1], &actions, &mut next, &mut r, &mut t).is_err());
    }

    #[test]
    fn the_planner_takes_random_configs_and_shapes(
        which in 0usize..8,
        preset in prop_oneof![
            Just("original"), Just("no-bias"), Just("parent-init"), Just("adaptive-norm"),
            Just("chapter4"), Just("grove"), Just("uct"), Just("nonsense")
        ],
        trees in 0usize..12,
        n in 0u32..48,
        capacity in 0u32..40,
        gamma in prop_oneof![Just(1.0f32), Just(0.0f32), Just(f32::NAN), 0.1f32..1.5],
        state_scale in prop_oneof![Just(1.0f32), Just(1e30f32), Just(f32::NAN)],
        extra_roots in 0usize..3,
    ) {
        let name = &env::names()[which % env::names().len()];
        let e: Arc<dyn BatchEnv> = Arc::from(env::make(name).unwrap());
        let Ok(base) = SearchConfig::preset(preset) else { return Ok(()) };
        let cfg = SearchConfig {
            simulations: Simulations::Fixed { n },
            capacity,
            gamma,
            ..base
        };
        let Ok(mut p) = Planner::new(e.clone(), Box::new(UniformEvaluator), cfg, trees) else {
            return Ok(());
        };
        let mut roots = vec![0.0; (trees + extra_roots) * e.state_size()];
        e.reset(3, &mut roots).unwrap();
        roots.iter_mut().for_each(|x| *x *= state_scale);
        let planned = p.plan(&roots).map(|r| r.action.clone());
        if extra_roots > 0 {
            prop_assert!(planned.is_err(), "roots of the wrong shape were accepted");
        } else if let Ok(actions) = planned {
            let _ = p.advance(&actions);
            let _ = p.advance(&vec![u32::MAX; trees]);
        }
    }
}

/// The CLI on random argument lists: it exits with a message, never a panic (short mode: a
/// handful of runs, each a process).
#[test]
fn the_cli_never_panics_on_random_arguments() {
    let words = [
        "train",
        "sweep",
        "bench",
        "eval",
        "plot",
        "envs",
        "merge",
        "--env",
        "--budget",
        "--n-mcts",
        "--hidden",
        "--actors",
        "--seeds",
        "--config",
        "--resume",
        "--preset",
        "--trainer",
        "--backend",
        "--dry-run",
        "cartpole",
        "acrobot",
        "0",
        "-1",
        "1e99",
        "nan",
        "2s",
        "0sims",
        "x",
        "",
        " ",
        "--",
        "/nonexistent",
        "4,8,,",
        "thesis",
        "gpu",
    ];
    let runs = std::env::var("GROVE_FUZZ_CASES")
        .ok()
        .and_then(|v| v.parse::<usize>().ok())
        .map_or(24, |n| n / 100)
        .max(24);
    let out = std::env::temp_dir().join(format!("grove-fuzz-cli-{}", std::process::id()));
    for run in 0..runs as u64 {
        let len = 1 + grove::rng::below(7, run, 0, 6) as usize;
        let mut args: Vec<&str> = (0..len)
            .map(|k| words[grove::rng::below(7, run, 1 + k as u64, words.len() as u32) as usize])
            .collect();
        // Never start a long job: a dry run or a tiny budget, in a scratch folder.
        if args.first() == Some(&"train") {
            args.push("--dry-run");
        }
        if args.first() == Some(&"sweep") || args.first() == Some(&"bench") {
            continue;
        }
        let o = std::process::Command::new(env!("CARGO_BIN_EXE_grove"))
            .args(&args)
            .current_dir(std::env::temp_dir())
            .env("GROVE_OUT", &out)
            .output()
            .unwrap();
        let err = String::from_utf8_lossy(&o.stderr);
        assert!(!err.contains("panicked"), "grove {args:?} panicked: {err}");
        assert!(
            o.status.code().is_some(),
            "grove {args:?} was killed by a signal"
        );
    }
    let _ = std::fs::remove_dir_all(&out);
}
