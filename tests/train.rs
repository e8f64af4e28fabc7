//! The network, loss (2-14), Adam and the training loop.

use grove::eval::mlp::{Activation, Adam, Mlp, MlpShape};
use grove::train::{Budget, TrainConfig, Trainer};
use std::path::Path;

fn tmp(name: &str) -> std::path::PathBuf {
    let dir = std::env::temp_dir().join(format!("grove-test-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    dir
}

#[test]
fn loss_matches_a_hand_computation() {
    let shape = MlpShape {
        obs: 2,
        hidden: 3,
        actions: 2,
        activation: Activation::Elu,
    };
    let net = Mlp::new(shape, 7).unwrap();
    let p = net.flat_params().unwrap();
    let (w1, b1, w2, b2, wp, bp, wv, bv) = (&p[0], &p[1], &p[2], &p[3], &p[4], &p[5], &p[6], &p[7]);
    let elu = |x: f64| if x > 0.0 { x } else { x.exp() - 1.0 };
    let obs = [0.3f32, -1.2, -0.5, 0.8];
    let pi = [0.25f32, 0.75, 1.0, 0.0];
    let v = [1.5f32, -0.5];
    let (mut value_loss, mut policy_loss) = (0.0f64, 0.0f64);
    for r in 0..2 {
        let x = &obs[r * 2..r * 2 + 2];
        let h1: Vec<f64> = (0..3)
            .map(|i| {
                elu(b1[i] as f64
                    + (0..2)
                        .map(|j| w1[i * 2 + j] as f64 * x[j] as f64)
                        .sum::<f64>())
            })
            .collect();
        let h2: Vec<f64> = (0..3)
            .map(|i| elu(b2[i] as f64 + (0..3).map(|j| w2[i * 3 + j] as f64 * h1[j]).sum::<f64>()))
            .collect();
        let logits: Vec<f64> = (0..2)
            .map(|i| bp[i] as f64 + (0..3).map(|j| wp[i * 3 + j] as f64 * h2[j]).sum::<f64>())
            .collect();
        let value = bv[0] as f64 + (0..3).map(|j| wv[j] as f64 * h2[j]).sum::<f64>();
        let lse = logits.iter().map(|l| l.exp()).sum::<f64>().ln();
        value_loss += (value - v[r] as f64).powi(2) / 2.0;
        policy_loss += -(0..2)
            .map(|a| pi[r * 2 + a] as f64 * (logits[a] - lse))
            .sum::<f64>()
            / 2.0;
    }
    let (total, parts) = net.loss(&obs, &pi, &v).unwrap();
    assert!(
        (parts.value as f64 - value_loss).abs() < 1e-5,
        "{} vs {value_loss}",
        parts.value
    );
    assert!(
        (parts.policy as f64 - policy_loss).abs() < 1e-5,
        "{} vs {policy_loss}",
        parts.policy
    );
    let total = total.to_scalar::<f32>().unwrap() as f64;
    assert!((total - value_loss - policy_loss).abs() < 1e-5);
}

#[test]
fn loss_falls_on_a_fixed_dataset() {
    let shape = MlpShape {
        obs: 4,
        hidden: 32,
        actions: 2,
        activation: Activation::Elu,
    };
    let net = Mlp::new(shape, 1).unwrap();
    let mut adam = Adam::new(net.vars(), 1e-2, 1e-8).unwrap();
    // 64 states; target policy: push towards the pole's lean; target value: a smooth function.
    let mut obs = vec![];
    let mut pi = vec![];
    let mut v = vec![];
    for k in 0..64 {
        let s: Vec<f32> = (0..4)
            .map(|j| grove::rng::uniform_in(3, k, j, -1.0, 1.0))
            .collect();
        let right = s[2] + 0.5 * s[3] > 0.0;
        pi.extend_from_slice(if right { &[0.1, 0.9] } else { &[0.9, 0.1] });
        v.push(2.0 - s[2].abs() * 3.0);
        obs.extend_from_slice(&s);
    }
    let (_, first) = net.loss(&obs, &pi, &v).unwrap();
    for _ in 0..300 {
        let (loss, _) = net.loss(&obs, &pi, &v).unwrap();
        adam.step(&net, &loss).unwrap();
    }
    let (_, last) = net.loss(&obs, &pi, &v).unwrap();
    assert!(
        last.value < 0.1 * first.value,
        "value loss {} -> {}",
        first.value,
        last.value
    );
    // The cross-entropy's floor is the targets' entropy, H(0.1, 0.9) = 0.325 nats.
    assert!(
        last.policy < first.policy && last.policy < 0.36,
        "policy loss {} -> {}",
        first.policy,
        last.policy
    );
}

/// Runs the evaluator (the fused forward) and candle's op-by-op forward on the same rows.
fn fused_and_candle(net: &mut Mlp, obs: &[f32]) -> [(Vec<f32>, Vec<f32>); 2] {
    use grove::Evaluator;
    let shape = net.shape();
    let l = obs.len() / shape.obs;
    let keys = vec![0u64; l];
    let mut fused = (vec![0.0; l * shape.actions], vec![0.0; l]);
    let leaves = grove::eval::Leaves {
        states: obs,
        obs,
        keys: &keys,
    };
    net.evaluate(leaves, &mut fused.0, &mut fused.1).unwrap();
    let mut candle = (vec![0.0; l * shape.actions], vec![0.0; l]);
    net.predict(obs, &mut candle.0, &mut candle.1).unwrap();
    [fused, candle]
}

fn largest_difference(a: &[f32], b: &[f32]) -> f32 {
    a.iter()
        .zip(b)
        .map(|(x, y)| (x - y).abs() / y.abs().max(1.0))
        .fold(0.0, f32::max)
}

/// The fused forward (`eval::fused`) against candle, its oracle: every activation, hidden sizes that
/// are not multiples of a SIMD width, and batches of one row, one partial chunk and many chunks.
#[test]
fn fused_forward_matches_candle() {
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(2)
        .build()
        .unwrap();
    for activation in [Activation::Elu, Activation::Relu, Activation::Tanh] {
        for (obs, hidden, actions) in [(4, 1, 2), (2, 7, 3), (6, 33, 3), (4, 256, 2), (3, 64, 9)] {
            let shape = MlpShape {
                obs,
                hidden,
                actions,
                activation,
            };
            let mut net = Mlp::new(shape, hidden as u64).unwrap();
            for l in [1usize, 5, 129, 1000] {
                let x: Vec<f32> = (0..l * obs)
                    .map(|k| grove::rng::uniform_in(9, l as u64, k as u64, -3.0, 3.0))
                    .collect();
                let [fused, candle] = pool.install(|| fused_and_candle(&mut net, &x));
                let dp = largest_difference(&fused.0, &candle.0);
                let dv = largest_difference(&fused.1, &candle.1);
                assert!(
                    dp < 1e-5 && dv < 1e-5,
                    "{shape:?}, {l} rows: priors differ by {dp}, values by {dv}"
                );
            }
        }
    }
}

/// An evaluator clone re-packs its weights after a training step and after `load`, and a NaN weight
/// reaches the output (where the executor's check names it) instead of being swallowed.
#[test]
fn fused_forward_follows_the_weights() {
    let shape = MlpShape {
        obs: 4,
        hidden: 16,
        actions: 2,
        activation: Activation::Elu,
    };
    let net = Mlp::new(shape, 3).unwrap();
    let mut evaluator = net.clone();
    let x: Vec<f32> = (0..40).map(|k| (k as f32 * 0.37).sin()).collect();
    let [before, _] = fused_and_candle(&mut evaluator, &x);
    let mut adam = Adam::new(net.vars(), 1e-2, 1e-8).unwrap();
    let (loss, _) = net.loss(&x, &[0.5, 0.5].repeat(10), &[1.0; 10]).unwrap();
    adam.step(&net, &loss).unwrap();
    let [after, candle] = fused_and_candle(&mut evaluator, &x);
    assert!(
        largest_difference(&after.1, &before.1) > 1e-4,
        "the step changed nothing"
    );
    assert!(
        largest_difference(&after.1, &candle.1) < 1e-5,
        "stale weights after a step"
    );

    let dir = tmp("fused-load");
    std::fs::create_dir_all(&dir).unwrap();
    let other = Mlp::new(shape, 4).unwrap();
    other.save(&dir.join("w.safetensors")).unwrap();
    net.load(&dir.join("w.safetensors")).unwrap();
    let [loaded, candle] = fused_and_candle(&mut evaluator, &x);
    assert!(
        largest_difference(&loaded.1, &candle.1) < 1e-5,
        "stale weights after load"
    );

    let w = net.vars()[2]
        .as_tensor()
        .flatten_all()
        .unwrap()
        .to_vec1::<f32>()
        .unwrap();
    let mut bad = w.clone();
    bad[0] = f32::NAN;
    let t = candle_core::Tensor::from_vec(bad, (16, 16), &candle_core::Device::Cpu).unwrap();
    net.vars()[2].set(&t).unwrap();
    net.weights_changed();
    let [nan, _] = fused_and_candle(&mut evaluator, &x);
    assert!(
        nan.1.iter().any(|v| v.is_nan()),
        "a NaN weight vanished: {:?}",
        nan.1
    );
}

#[test]
fn network_round_trips_through_safetensors() {
    let shape = MlpShape {
        obs: 2,
        hidden: 8,
        actions: 3,
        activation: Activation::Tanh,
    };
    let a = Mlp::new(shape, 1).unwrap();
    let b = Mlp::new(shape, 2).unwrap();
    let dir = tmp("weights");
    std::fs::create_dir_all(&dir).unwrap();
    a.save(&dir.join("w.safetensors")).unwrap();
    b.load(&dir.join("w.safetensors")).unwrap();
    assert_eq!(a.flat_params().unwrap(), b.flat_params().unwrap());
    let other = Mlp::new(MlpShape { hidden: 9, ..shape }, 1).unwrap();
    let err = other.load(&dir.join("w.safetensors")).unwrap_err();
    assert!(err.to_string().contains("hidden size"), "{err}");
}

fn quick(env: &str, budget: Budget) -> TrainConfig {
    let mut cfg = TrainConfig::preset(env, "thesis").unwrap();
    cfg.budget = budget;
    cfg.threads = 2;
    cfg
}

fn csv_without_wall(path: &Path) -> Vec<String> {
    std::fs::read_to_string(path)
        .unwrap()
        .lines()
        .map(|l| {
            l.split(',')
                .enumerate()
                .filter(|(i, _)| *i != 2)
                .map(|(_, f)| f)
                .collect::<Vec<_>>()
                .join(",")
        })
        .collect()
}

#[test]
fn same_seed_and_simulation_budget_give_the_same_records() {
    let out = tmp("determinism");
    let run = || {
        let mut t = Trainer::new(quick("cartpole", Budget::Simulations(30_000)), &out).unwrap();
        let s = t.run(|_| {}).unwrap();
        csv_without_wall(&s.run_dir.join("episodes.csv"))
    };
    let (a, b) = (run(), run());
    assert!(a.len() > 5, "too few episodes: {}", a.len());
    assert_eq!(a, b);
}

#[test]
fn a_run_writes_its_records_and_resumes() {
    let out = tmp("records");
    let mut cfg = quick("mountaincar", Budget::Simulations(40_000));
    cfg.checkpoint_every = 2;
    cfg.episode_limit = Some(60);
    cfg.actors = 2;
    let mut t = Trainer::new(cfg, &out).unwrap();
    let s = t.run(|_| {}).unwrap();
    let dir = s.run_dir.clone();
    for f in [
        "config.toml",
        "episodes.csv",
        "decisions.jsonl",
        "weights.safetensors",
        "returns.png",
        "returns.svg",
        "summary.json",
        "checkpoint.json",
    ] {
        let meta = std::fs::metadata(dir.join(f)).unwrap_or_else(|e| panic!("{f}: {e}"));
        assert!(meta.len() > 0, "{f} is empty");
    }
    let png = std::fs::read(dir.join("returns.png")).unwrap();
    assert_eq!(&png[..4], b"\x89PNG");
    let rows = std::fs::read_to_string(dir.join("episodes.csv"))
        .unwrap()
        .lines()
        .count()
        - 1;
    assert_eq!(rows as u64, s.episodes);
    let line = std::fs::read_to_string(dir.join("decisions.jsonl")).unwrap();
    let first: serde_json::Value = serde_json::from_str(line.lines().next().unwrap()).unwrap();
    assert_eq!(first["pi_hat"].as_array().unwrap().len(), 3);
    // Raise the budget and continue from the checkpoint: the records grow, nothing is lost.
    let text = std::fs::read_to_string(dir.join("config.toml")).unwrap();
    std::fs::write(
        dir.join("config.toml"),
        text.replace("\"40000sims\"", "\"80000sims\""),
    )
    .unwrap();
    let mut t = Trainer::resume(&dir).unwrap();
    let s2 = t.run(|_| {}).unwrap();
    assert!(s2.episodes > s.episodes);
    assert!(s2.simulations >= 80_000);
    let rows2 = std::fs::read_to_string(dir.join("episodes.csv"))
        .unwrap()
        .lines()
        .count()
        - 1;
    assert_eq!(rows2 as u64, s2.episodes);
    let returns = grove::train::evaluate(&dir, 2, 0).unwrap();
    assert_eq!(returns.len(), 2);
}

#[test]
fn cartpole_training_makes_real_progress() {
    // The mean return of the last 10 episodes at least twice that of the first 10. n_MCTS = 4 (the
    // bottom of the thesis's grid): too few simulations for the search alone to balance the pole
    // (about 11 steps with an untrained network), so the gain is learned. A simulation budget (about
    // 20 s on a quiet 2-core machine) makes the outcome independent of the machine's load.
    let out = tmp("progress");
    let mut cfg = quick("cartpole", Budget::Simulations(100_000));
    cfg.search.simulations = grove::search::Simulations::Fixed { n: 4 };
    let mut t = Trainer::new(cfg, &out).unwrap();
    let s = t.run(|_| {}).unwrap();
    let (_, rows) = grove::report::read_csv(&s.run_dir.join("episodes.csv")).unwrap();
    let returns: Vec<f64> = rows.iter().map(|r| r[4].parse().unwrap()).collect();
    assert!(returns.len() >= 20, "only {} episodes", returns.len());
    let first = returns[..10].iter().sum::<f64>() / 10.0;
    let last = returns[returns.len() - 10..].iter().sum::<f64>() / 10.0;
    assert!(last >= 2.0 * first, "first 10: {first}, last 10: {last}");
}

#[test]
fn bad_configs_fail_before_any_work() {
    assert!(
        TrainConfig::preset("pong", "thesis")
            .unwrap_err()
            .to_string()
            .contains("cartpole")
    );
    assert!(
        TrainConfig::preset("cartpole", "alpha")
            .unwrap_err()
            .to_string()
            .contains("thesis")
    );
    assert!("0s".parse::<Budget>().is_err());
    assert!("12 parsecs".parse::<Budget>().is_err());
    assert_eq!(
        "200ksims".parse::<Budget>().unwrap(),
        Budget::Simulations(200_000)
    );
    assert_eq!("2m".parse::<Budget>().unwrap(), Budget::Seconds(120.0));
    let base = TrainConfig::preset("cartpole", "thesis").unwrap();
    let err = base
        .with_toml("replay_size = 4\n", "t.toml")
        .unwrap()
        .validate()
        .unwrap_err();
    assert!(err.to_string().contains("replay_size"), "{err}");
    let err = base.with_toml("[net]\nhiden = 3\n", "t.toml").unwrap_err();
    assert!(err.to_string().contains("hiden"), "{err}");
    let cfg = base
        .with_toml(
            "seed = 9\n[net]\nhidden = 64\n[search.c]\nc_max = 2.0\n",
            "t.toml",
        )
        .unwrap();
    assert_eq!(
        (
            cfg.seed,
            cfg.net.hidden,
            cfg.search.c.c_max,
            cfg.search.c.c_min
        ),
        (9, 64, 2.0, 0.05)
    );
    let out = tmp("bad");
    let mut bad = base.clone();
    bad.actors = 0;
    assert!(Trainer::new(bad, &out).is_err());
    assert!(
        !out.exists() || std::fs::read_dir(&out).unwrap().count() == 0,
        "no run folder for a bad config"
    );
}

#[test]
fn training_runs_with_the_gpu_backend() {
    use grove::backend::gpu::{AdapterChoice, GpuContext, INSTALL_HINT};
    if let Err(e) = GpuContext::new(AdapterChoice::Software) {
        assert!(
            std::env::var_os("CI").is_none(),
            "CI has no wgpu adapter: {e}"
        );
        eprintln!("skipped: no wgpu adapter ({INSTALL_HINT})");
        return;
    }
    let out = tmp("gpu-train");
    let mut cfg = quick("cartpole", Budget::Simulations(6_000));
    cfg.backend = grove::planner::BackendChoice::Gpu;
    cfg.adapter = "software".into();
    cfg.net.hidden = 64;
    let mut t = Trainer::new(cfg, &out).unwrap();
    assert!(t.backend().contains("GPU"), "{}", t.backend());
    let s = t.run(|_| {}).unwrap();
    assert!(s.episodes >= 3 && s.simulations >= 6_000, "{s:?}");
}
