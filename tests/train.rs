//! The network, loss (2-14), Adam and the training loop.

mod support;

use grove::eval::mlp::{Activation, Adam, Mlp, MlpShape};
use grove::train::{Budget, TrainConfig, Trainer};
use std::path::Path;

fn tmp(name: &str) -> std::path::PathBuf {
    support::tmp("test", name)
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

/// The rows of a CSV without its timing columns (`wall_s`, `search_s`, `train_s`, `other_s`: the
/// only ones that depend on the machine's speed).
fn csv_without_wall(path: &Path) -> Vec<String> {
    let text = std::fs::read_to_string(path).unwrap();
    let header: Vec<&str> = text.lines().next().unwrap().split(',').collect();
    let keep: Vec<bool> = header
        .iter()
        .map(|c| !["wall_s", "search_s", "train_s", "other_s"].contains(c))
        .collect();
    assert!(keep.iter().any(|k| !k), "no timing column in {header:?}");
    text.lines()
        .map(|l| {
            l.split(',')
                .zip(&keep)
                .filter(|(_, k)| **k)
                .map(|(f, _)| f)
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

// ---------------------------------------------------------------------------------------------
// The fused training step against candle's autograd (its reference).

use grove::eval::FusedTrainer;

/// `max |got - want| / max |want|`: the error relative to the tensor's scale (a sign or index
/// error in any element of note shows up as a relative error of order 1).
fn rel_err(got: &[f32], want: &[f32]) -> f64 {
    assert_eq!(got.len(), want.len());
    let scale = want.iter().fold(0.0f64, |m, &x| m.max(x.abs() as f64));
    let diff = got
        .iter()
        .zip(want)
        .fold(0.0f64, |m, (&a, &b)| m.max((a as f64 - b as f64).abs()));
    if scale == 0.0 { diff } else { diff / scale }
}

/// A random minibatch: observations in [-2, 2], policy targets that sum to 1, values in [-5, 5].
fn minibatch(shape: MlpShape, m: usize, seed: u64) -> (Vec<f32>, Vec<f32>, Vec<f32>) {
    let u = |stream: u64, k: usize, lo: f32, hi: f32| {
        grove::rng::uniform_in(seed, stream, k as u64, lo, hi)
    };
    let obs = (0..m * shape.obs).map(|k| u(1, k, -2.0, 2.0)).collect();
    let mut pi: Vec<f32> = (0..m * shape.actions).map(|k| u(2, k, 0.0, 1.0)).collect();
    for row in pi.chunks_mut(shape.actions) {
        let s: f32 = row.iter().sum();
        row.iter_mut().for_each(|p| *p /= s);
    }
    let v = (0..m).map(|k| u(3, k, -5.0, 5.0)).collect();
    (obs, pi, v)
}

/// candle's loss and gradients of `net` on a minibatch.
fn candle_grads(net: &Mlp, obs: &[f32], pi: &[f32], v: &[f32]) -> (f32, f32, Vec<Vec<f32>>) {
    let (loss, parts) = net.loss(obs, pi, v).unwrap();
    let grads = loss.backward().unwrap();
    let g = net
        .vars()
        .iter()
        .map(|var| {
            grads
                .get(var.as_tensor())
                .unwrap()
                .flatten_all()
                .unwrap()
                .to_vec1::<f32>()
                .unwrap()
        })
        .collect();
    (parts.value, parts.policy, g)
}

/// Loss (2-14) and its gradients in f64, written out by hand: the exact reference both trainers
/// are measured against (candle's own f32 rounding is visible where `p - pi_hat` cancels).
fn exact_grads(
    shape: MlpShape,
    p: &[Vec<f32>],
    obs: &[f32],
    pi: &[f32],
    v: &[f32],
) -> (f64, f64, Vec<Vec<f64>>) {
    let (o, h, a, m) = (shape.obs, shape.hidden, shape.actions, v.len());
    let p: Vec<Vec<f64>> = p
        .iter()
        .map(|x| x.iter().map(|&y| y as f64).collect())
        .collect();
    let act = |z: f64| match shape.activation {
        Activation::Elu => {
            if z > 0.0 {
                z
            } else {
                z.exp() - 1.0
            }
        }
        Activation::Relu => z.max(0.0),
        Activation::Tanh => z.tanh(),
    };
    let dact = |z: f64| match shape.activation {
        Activation::Elu => {
            if z > 0.0 {
                1.0
            } else {
                z.exp()
            }
        }
        Activation::Relu => {
            if z >= 0.0 {
                1.0
            } else {
                0.0
            }
        }
        Activation::Tanh => 1.0 - z.tanh().powi(2),
    };
    let mut g: Vec<Vec<f64>> = p.iter().map(|x| vec![0.0; x.len()]).collect();
    let (mut lv, mut lp) = (0.0, 0.0);
    for i in 0..m {
        let x: Vec<f64> = obs[i * o..(i + 1) * o].iter().map(|&y| y as f64).collect();
        let z1: Vec<f64> = (0..h)
            .map(|j| p[1][j] + (0..o).map(|k| p[0][j * o + k] * x[k]).sum::<f64>())
            .collect();
        let a1: Vec<f64> = z1.iter().map(|&z| act(z)).collect();
        let z2: Vec<f64> = (0..h)
            .map(|j| p[3][j] + (0..h).map(|k| p[2][j * h + k] * a1[k]).sum::<f64>())
            .collect();
        let a2: Vec<f64> = z2.iter().map(|&z| act(z)).collect();
        let l: Vec<f64> = (0..a)
            .map(|j| p[5][j] + (0..h).map(|k| p[4][j * h + k] * a2[k]).sum::<f64>())
            .collect();
        let val = p[7][0] + (0..h).map(|k| p[6][k] * a2[k]).sum::<f64>();
        let t: Vec<f64> = pi[i * a..(i + 1) * a].iter().map(|&y| y as f64).collect();
        let lse = l.iter().map(|y| y.exp()).sum::<f64>().ln();
        lv += (val - v[i] as f64).powi(2) / m as f64;
        lp -= (0..a).map(|j| t[j] * (l[j] - lse)).sum::<f64>() / m as f64;
        let dv = 2.0 * (val - v[i] as f64) / m as f64;
        let ts: f64 = t.iter().sum();
        let dl: Vec<f64> = (0..a)
            .map(|j| ((l[j] - lse).exp() * ts - t[j]) / m as f64)
            .collect();
        let mut dz2 = vec![0.0; h];
        for k in 0..h {
            for j in 0..a {
                g[4][j * h + k] += dl[j] * a2[k];
                dz2[k] += dl[j] * p[4][j * h + k];
            }
            g[6][k] += dv * a2[k];
            dz2[k] = (dz2[k] + dv * p[6][k]) * dact(z2[k]);
        }
        (0..a).for_each(|j| g[5][j] += dl[j]);
        g[7][0] += dv;
        let mut dz1 = vec![0.0; h];
        for j in 0..h {
            g[3][j] += dz2[j];
            for k in 0..h {
                g[2][j * h + k] += dz2[j] * a1[k];
                dz1[k] += dz2[j] * p[2][j * h + k];
            }
        }
        for k in 0..h {
            dz1[k] *= dact(z1[k]);
            g[1][k] += dz1[k];
            for q in 0..o {
                g[0][k * o + q] += dz1[k] * x[q];
            }
        }
    }
    (lv, lp, g)
}

/// [`rel_err`] against an f64 reference.
fn rel_err64(got: &[f32], want: &[f64]) -> f64 {
    let scale = want.iter().fold(0.0f64, |m, &x| m.max(x.abs()));
    let diff = got
        .iter()
        .zip(want)
        .fold(0.0f64, |m, (&a, &b)| m.max((a as f64 - b).abs()));
    if scale == 0.0 { diff } else { diff / scale }
}

const ACTIVATIONS: [Activation; 3] = [Activation::Elu, Activation::Relu, Activation::Tanh];

#[test]
fn fused_loss_and_gradients_match_candle_and_the_exact_gradient() {
    let (mut worst, mut worst_candle) = (0.0f64, 0.0f64);
    for act in ACTIVATIONS {
        for (obs, actions) in [(4, 2), (2, 9), (6, 3)] {
            for hidden in [1, 2, 17, 128, 300] {
                for m in [1, 3, 16, 64] {
                    let shape = MlpShape {
                        obs,
                        hidden,
                        actions,
                        activation: act,
                    };
                    let net = Mlp::new(shape, hidden as u64 * 31 + m as u64).unwrap();
                    let (x, pi, v) = minibatch(shape, m, 5 + m as u64);
                    let (cv, cp, cg) = candle_grads(&net, &x, &pi, &v);
                    let mut fused = FusedTrainer::new(&net, 1).unwrap();
                    let loss = fused.loss_and_grads(&x, &pi, &v).unwrap();
                    let case = format!("{act:?} O={obs} A={actions} h={hidden} M={m}");
                    let (ev, ep, eg) = exact_grads(shape, &net.flat_params().unwrap(), &x, &pi, &v);
                    assert!(
                        rel_err(&[loss.value], &[cv]) < 1e-5,
                        "{case}: value loss {} vs {cv}",
                        loss.value
                    );
                    assert!(
                        rel_err(&[loss.policy], &[cp]) < 1e-5,
                        "{case}: policy loss {} vs {cp}",
                        loss.policy
                    );
                    assert!(
                        rel_err64(&[loss.value], &[ev]) < 1e-5,
                        "{case}: value loss {} vs {ev}",
                        loss.value
                    );
                    assert!(
                        rel_err64(&[loss.policy], &[ep]) < 1e-5,
                        "{case}: policy loss {} vs {ep}",
                        loss.policy
                    );
                    for (i, ((g, c), e)) in fused.grads().iter().zip(&cg).zip(&eg).enumerate() {
                        let name = grove::eval::mlp::PARAM_NAMES[i];
                        let (fused_err, candle_err) = (rel_err64(g, e), rel_err64(c, e));
                        worst = worst.max(fused_err);
                        worst_candle = worst_candle.max(candle_err);
                        // Both against the exact gradient; fused against candle within 1e-5 plus
                        // candle's own error (which exceeds 1e-5 where p - pi_hat cancels).
                        assert!(
                            fused_err < 1e-5,
                            "{case}: gradient of {name} off the exact one by {fused_err:e}"
                        );
                        let between = rel_err(g, c);
                        assert!(
                            between < 1e-5 + candle_err,
                            "{case}: gradient of {name}: fused and candle differ by {between:e} (candle off the exact one by {candle_err:e})"
                        );
                    }
                }
            }
        }
    }
    eprintln!("largest relative gradient error: fused {worst:e}, candle {worst_candle:e}");
}

#[test]
fn fused_adam_steps_track_candle_over_200_steps() {
    for act in ACTIVATIONS {
        for (hidden, m, eps) in [
            (1, 1, 1e-4),
            (37, 16, 1e-6),
            (256, 16, 1e-4),
            (300, 64, 1e-5),
        ] {
            let shape = MlpShape {
                obs: 4,
                hidden,
                actions: 3,
                activation: act,
            };
            let reference = Mlp::new(shape, 11).unwrap();
            let net = Mlp::new(shape, 11).unwrap();
            let mut adam_c = Adam::new(reference.vars(), 1e-3, eps).unwrap();
            let mut adam_f = Adam::new(net.vars(), 1e-3, eps).unwrap();
            let mut fused = FusedTrainer::new(&net, 1).unwrap();
            for step in 0..200u64 {
                let (x, pi, v) = minibatch(shape, m, 1000 + step);
                let (loss, parts) = reference.loss(&x, &pi, &v).unwrap();
                adam_c.step(&reference, &loss).unwrap();
                let got = fused.step(&mut adam_f, &x, &pi, &v).unwrap();
                let case = format!("{act:?} h={hidden} M={m} step {step}");
                assert!(
                    rel_err(&[got.value], &[parts.value]) < 1e-5,
                    "{case}: value loss"
                );
                assert!(
                    rel_err(&[got.policy], &[parts.policy]) < 1e-5,
                    "{case}: policy loss"
                );
                if step == 0 || step == 199 {
                    let want = reference.flat_params().unwrap();
                    for (i, (p, w)) in fused.params().iter().zip(&want).enumerate() {
                        let e = rel_err(p, w);
                        assert!(
                            e < 1e-5,
                            "{case}: {} off by {e:e} (relative)",
                            grove::eval::mlp::PARAM_NAMES[i]
                        );
                    }
                }
            }
            // The trained parameters reach the network (and its fused forward) on push.
            fused.push(&net).unwrap();
            assert_eq!(net.flat_params().unwrap(), fused.params());
            assert_eq!(adam_f.t, 200);
        }
    }
}

#[test]
fn fused_step_refuses_non_finite_input_and_changes_nothing() {
    let shape = MlpShape {
        obs: 4,
        hidden: 8,
        actions: 2,
        activation: Activation::Elu,
    };
    let net = Mlp::new(shape, 3).unwrap();
    let mut adam = Adam::new(net.vars(), 1e-3, 1e-4).unwrap();
    let mut fused = FusedTrainer::new(&net, 1).unwrap();
    let (mut x, pi, v) = minibatch(shape, 4, 9);
    x[5] = f32::NAN;
    let before = fused.params().to_vec();
    let err = fused.step(&mut adam, &x, &pi, &v).unwrap_err();
    assert!(matches!(err, grove::Error::NonFinite(_)), "{err}");
    assert_eq!(fused.params(), &before[..]);
    assert_eq!(adam.t, 0);
    // Wrong shapes are errors, not panics.
    assert!(fused.step(&mut adam, &x[..3], &pi, &v).is_err());
    assert!(fused.step(&mut adam, &[], &[], &[]).is_err());
}

/// The search a training preset runs on CartPole from a fresh network: root policies and Q of the
/// first 8 decisions (tree reuse on), as one vector.
fn preset_search(preset: &str) -> Vec<f32> {
    let env_name = if preset == "reward-norm" {
        "cartpole-norm"
    } else {
        "cartpole"
    };
    let cfg = TrainConfig::preset(env_name, preset).unwrap();
    let env = grove::train::make_env(&cfg).unwrap();
    let net = grove::train::make_net(&cfg, env.as_ref()).unwrap();
    let mut p =
        grove::Planner::with_keys(env.clone(), Box::new(net), cfg.search.clone(), vec![7], 1)
            .unwrap();
    let mut roots = vec![0.0; env.state_size()];
    env.reset(3, &mut roots).unwrap();
    p.set_roots(&roots).unwrap();
    let mut trace = vec![];
    for _ in 0..8 {
        p.search().unwrap();
        let r = p.results().clone();
        trace.extend_from_slice(&r.policy);
        trace.extend_from_slice(&r.q);
        p.advance(&r.action).unwrap();
    }
    trace
}

#[test]
fn chapter3_presets_each_change_the_search() {
    // Each modification applied to the original algorithm on its own (Figs. 3-2 to 3-7), the
    // chapter-4 algorithm and grove's own combination: no two may search alike.
    let presets = [
        "original",
        "no-bias",
        "parent-init",
        "reward-norm",
        "adaptive-norm",
        "chapter4",
        "grove",
    ];
    let traces: Vec<Vec<f32>> = presets.iter().map(|p| preset_search(p)).collect();
    for i in 0..presets.len() {
        for j in i + 1..presets.len() {
            assert_ne!(
                traces[i], traces[j],
                "presets {} and {} search identically",
                presets[i], presets[j]
            );
        }
    }
    // What the presets are made of.
    let c = |p: &str, env: &str| TrainConfig::preset(env, p).unwrap().search;
    let (orig, pi, an, ch4) = (
        c("original", "cartpole"),
        c("parent-init", "cartpole"),
        c("adaptive-norm", "cartpole"),
        c("chapter4", "cartpole"),
    );
    assert!(
        orig.exploration_bias && pi.exploration_bias && an.exploration_bias && ch4.exploration_bias
    );
    assert_eq!(an.c, grove::search::CSchedule::constant(0.5));
    assert!(!an.bias_correction && !ch4.bias_correction);
    assert_eq!(c("thesis", "cartpole"), ch4);
    // MountainCar's chapter-4 runs did not normalize (Table A-1); its adaptive-norm variant does.
    assert_eq!(
        c("chapter4", "mountaincar").q_norm,
        grove::search::QNorm::None
    );
    assert_eq!(
        c("adaptive-norm", "mountaincar").q_norm,
        grove::search::QNorm::Moments
    );
    // reward-norm names the normalized reward; on the raw one it says so.
    let e = TrainConfig::preset("cartpole", "reward-norm")
        .unwrap_err()
        .to_string();
    assert!(e.contains("cartpole-norm"), "{e}");
}

#[test]
fn a_non_finite_loss_stops_the_run_and_keeps_the_records_and_checkpoint() {
    let out = tmp("nan-loss");
    let mut cfg = quick("cartpole", Budget::Simulations(15_000));
    cfg.net.hidden = 16;
    cfg.checkpoint_every = 1;
    let mut t = Trainer::new(cfg, &out).unwrap();
    let dir = t.run_dir().to_path_buf();
    t.run(|_| {}).unwrap();
    let checkpoint = std::fs::read(dir.join("checkpoint.safetensors")).unwrap();
    let rows = csv_without_wall(&dir.join("episodes.csv"));
    // Resume with a learning rate that blows the weights up: the first step makes them about
    // 1e30, the next forward overflows.
    let text = std::fs::read_to_string(dir.join("config.toml")).unwrap();
    let text = text
        .replace("budget = \"15000sims\"", "budget = \"60000sims\"")
        .replace("lr = 0.001", "lr = 1e30");
    assert!(
        text.contains("1e30"),
        "config.toml has no `lr = 0.001`:\n{text}"
    );
    std::fs::write(dir.join("config.toml"), text).unwrap();
    let mut t = Trainer::resume(&dir).unwrap();
    let err = t.run(|_| {}).unwrap_err();
    let msg = err.to_string();
    assert!(matches!(err, grove::Error::NonFinite(_)), "{msg}");
    assert!(
        msg.contains("episode") && msg.contains("minibatch"),
        "{msg}"
    );
    // The records so far stay; the checkpoint is the last good one.
    let after = csv_without_wall(&dir.join("episodes.csv"));
    assert!(after.len() >= rows.len() && after[..rows.len()] == rows[..]);
    assert_eq!(
        std::fs::read(dir.join("checkpoint.safetensors")).unwrap(),
        checkpoint
    );
}

#[test]
fn checkpoints_move_between_the_candle_and_fused_trainers() {
    for (first, second) in [("candle", "fused"), ("fused", "candle")] {
        let out = tmp(&format!("cross-{first}"));
        let mut cfg = quick("cartpole", Budget::Simulations(12_000));
        cfg.net.hidden = 24;
        cfg.net.trainer = first.parse().unwrap();
        let mut t = Trainer::new(cfg, &out).unwrap();
        let dir = t.run_dir().to_path_buf();
        let s1 = t.run(|_| {}).unwrap();
        let saved = Mlp::new(t.net().shape(), 0).unwrap();
        saved.load(&dir.join("checkpoint.safetensors")).unwrap();
        let text = std::fs::read_to_string(dir.join("config.toml")).unwrap();
        let text = text
            .replace("budget = \"12000sims\"", "budget = \"30000sims\"")
            .replace(
                &format!("trainer = \"{first}\""),
                &format!("trainer = \"{second}\""),
            );
        assert!(text.contains(&format!("trainer = \"{second}\"")));
        std::fs::write(dir.join("config.toml"), text).unwrap();
        let mut t = Trainer::resume(&dir).unwrap();
        // The resumed network is the checkpoint's, whichever trainer wrote it.
        assert_eq!(t.net().flat_params().unwrap(), saved.flat_params().unwrap());
        let s2 = t.run(|_| {}).unwrap();
        assert!(s2.episodes > s1.episodes && s2.simulations >= 30_000);
        let (_, rows) = grove::report::read_csv(&dir.join("episodes.csv")).unwrap();
        assert_eq!(rows.len() as u64, s2.episodes);
        assert!(
            rows.iter()
                .skip(s1.episodes as usize)
                .any(|r| r[7].parse::<f64>().is_ok_and(f64::is_finite))
        );
    }
}
