//! The learned model: MuZero's three networks search through the model interface, train on
//! unrolls (the loss falls), save and load, and refuse bad input.

use grove::Planner;
use grove::model::{Model, MuZeroModel, MuZeroShape, MuZeroTrainer, RootOut, StepOut, Unroll};
use grove::search::{SearchConfig, Simulations};

fn shape() -> MuZeroShape {
    MuZeroShape {
        obs: 3,
        embedding: 8,
        hidden: 32,
        actions: 3,
        discount: 0.97,
    }
}

#[test]
fn a_learned_model_searches_through_the_model_interface() {
    let model = MuZeroModel::new(shape(), 1).unwrap();
    let obs: Vec<f32> = (0..12 * 3).map(|k| (k as f32 * 0.37).sin()).collect();
    let roots = model.represent(&obs).unwrap();
    assert_eq!(roots.len(), 12 * 8);
    let cfg = SearchConfig {
        simulations: Simulations::Fixed { n: 24 },
        root_noise: None,
        ..SearchConfig::preset("muzero").unwrap()
    };
    let mut p = Planner::for_model(Box::new(model), cfg, (0..12).collect(), 2).unwrap();
    let r = p.plan(&roots).unwrap().clone();
    for t in 0..12 {
        let visits: u32 = r.visits[t * 3..(t + 1) * 3].iter().sum();
        assert_eq!(visits, 24, "every simulation passes a root edge");
        assert!(r.root_value[t].is_finite());
    }
    // The same model searched again gives the same search (a deterministic model and config).
    let again = p.plan(&roots).unwrap();
    assert_eq!(again.visits, r.visits);
    // A batch of one root searches as it does among others.
    let model = MuZeroModel::new(shape(), 1).unwrap();
    let cfg = p.config().clone();
    let mut one = Planner::for_model(Box::new(model), cfg, vec![5], 1).unwrap();
    let alone = one.plan(&roots[5 * 8..6 * 8]).unwrap();
    assert_eq!(&alone.visits[..], &r.visits[15..18]);
}

/// The recurrent call is the dynamics then the prediction, and the root call the prediction.
#[test]
fn the_model_calls_are_its_networks() {
    let mut m = MuZeroModel::new(shape(), 2).unwrap();
    let s = m.represent(&[0.1, -0.2, 0.3, 0.5, 0.0, -1.0]).unwrap();
    let (mut next, mut r, mut d) = (vec![0.0; 16], vec![0.0; 2], vec![0.0; 2]);
    let (mut p, mut v, mut l) = (vec![0.0; 6], vec![0.0; 2], vec![false; 6]);
    let out = StepOut {
        next: &mut next,
        rewards: &mut r,
        discounts: &mut d,
        priors: &mut p,
        values: &mut v,
        legal: &mut l,
    };
    m.recurrent(&s, &[2, 0], &[0, 1], out).unwrap();
    assert_eq!(d, vec![0.97, 0.97]);
    assert!(l.iter().all(|&x| x));
    assert!(next.iter().all(|x| x.abs() <= 1.0), "tanh embeddings");
    // The root call on the next states gives the priors and values the recurrent call did.
    let (mut p2, mut v2, mut l2) = (vec![0.0; 6], vec![0.0; 2], vec![false; 6]);
    let root = RootOut {
        priors: &mut p2,
        values: &mut v2,
        legal: &mut l2,
    };
    m.root(&next, &[0, 1], root).unwrap();
    assert_eq!(p, p2);
    assert_eq!(v, v2);
}

/// A toy problem the unroll can learn: reward = the action's sign times the first observation,
/// value targets 0.5, policy targets one-hot on action 1. The loss falls by far.
#[test]
fn the_unroll_loss_falls_with_training() {
    let model = MuZeroModel::new(shape(), 3).unwrap();
    let (m, k, a) = (64, 3, 3);
    let mut batch = Unroll {
        steps: k,
        ..Default::default()
    };
    for i in 0..m {
        let x = ((i as f32) * 0.71).sin();
        batch.obs.extend([x, 0.5 * x, 1.0]);
        for step in 0..k {
            let act = ((i + step) % a) as u32;
            batch.actions.push(act);
            batch.rewards.push((act as f32 - 1.0) * x);
        }
        batch.values.extend(std::iter::repeat_n(0.5, k + 1));
        for _ in 0..=k {
            batch.policies.extend([0.0, 1.0, 0.0]);
        }
    }
    let mut trainer = MuZeroTrainer::new(&model, 3e-3).unwrap();
    let first = trainer.step(&model, &batch).unwrap();
    let mut last = first;
    for _ in 0..300 {
        last = trainer.step(&model, &batch).unwrap();
    }
    let total = |l: grove::model::muzero::MuZeroLoss| l.value + l.reward + l.policy;
    assert!(
        total(last) < 0.2 * total(first),
        "loss {:?} -> {:?}",
        first,
        last
    );
    // Saved and loaded into a fresh model, it predicts the same.
    let dir = std::env::temp_dir().join(format!("grove-muzero-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("muzero.safetensors");
    model.save(&path).unwrap();
    let other = MuZeroModel::new(shape(), 99).unwrap();
    other.load(&path).unwrap();
    let obs = [0.3, 0.15, 1.0];
    assert_eq!(
        model.represent(&obs).unwrap(),
        other.represent(&obs).unwrap()
    );
    let wrong = MuZeroModel::new(
        MuZeroShape {
            hidden: 16,
            ..shape()
        },
        0,
    )
    .unwrap();
    let e = wrong.load(&path).unwrap_err().to_string();
    assert!(e.contains("another shape"), "{e}");
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn bad_input_is_refused() {
    assert!(
        MuZeroModel::new(
            MuZeroShape {
                embedding: 0,
                ..shape()
            },
            0
        )
        .is_err()
    );
    assert!(
        MuZeroModel::new(
            MuZeroShape {
                discount: 2.0,
                ..shape()
            },
            0
        )
        .is_err()
    );
    let model = MuZeroModel::new(shape(), 0).unwrap();
    let e = model.represent(&[1.0, 2.0]).unwrap_err().to_string();
    assert!(e.contains("O = 3"), "{e}");
    let bad = Unroll {
        steps: 2,
        obs: vec![0.0; 3],
        actions: vec![0],
        rewards: vec![0.0, 0.0],
        values: vec![0.0; 3],
        policies: vec![0.0; 9],
    };
    let e = model.loss(&bad).unwrap_err().to_string();
    assert!(e.contains("unroll actions"), "{e}");
    let cfg = SearchConfig::preset("muzero").unwrap();
    let mut p = Planner::for_model(Box::new(model), cfg, vec![0, 1], 1).unwrap();
    let e = p.plan(&[0.0; 5]).unwrap_err().to_string();
    assert!(e.contains("root states"), "{e}");
    let e = p.advance(&[0, 0]).unwrap_err().to_string();
    assert!(e.contains("no environment"), "{e}");
}

/// The search's fused forward of g and f against candle's differentiable forward (the oracle the
/// training loss uses): the same function within float summation order.
#[test]
fn the_fused_forward_matches_candle() {
    use candle_core::{Device, Tensor};
    let mut m = MuZeroModel::new(shape(), 4).unwrap();
    let l = 40;
    let obs: Vec<f32> = (0..l * 3).map(|k| (k as f32 * 0.13).cos()).collect();
    let s = m.represent(&obs).unwrap();
    let actions: Vec<u32> = (0..l as u32).map(|i| i % 3).collect();
    let (mut next, mut r, mut d) = (vec![0.0; l * 8], vec![0.0; l], vec![0.0; l]);
    let (mut p, mut v, mut lg) = (vec![0.0; l * 3], vec![0.0; l], vec![false; l * 3]);
    let out = StepOut {
        next: &mut next,
        rewards: &mut r,
        discounts: &mut d,
        priors: &mut p,
        values: &mut v,
        legal: &mut lg,
    };
    m.recurrent(&s, &actions, &vec![0; l], out).unwrap();
    let dev = Device::Cpu;
    let st = Tensor::from_slice(&s, (l, 8), &dev).unwrap();
    let mut onehot = vec![0.0f32; l * 3];
    for (i, &a) in actions.iter().enumerate() {
        onehot[i * 3 + a as usize] = 1.0;
    }
    let oh = Tensor::from_vec(onehot, (l, 3), &dev).unwrap();
    let (n2, r2) = m.dynamics_tensor(&st, &oh).unwrap();
    let (logits, v2) = m.predict_tensor(&n2).unwrap();
    let p2 = candle_nn::ops::softmax_last_dim(&logits).unwrap();
    let close = |a: &[f32], b: Vec<f32>, what: &str| {
        for (x, y) in a.iter().zip(&b) {
            assert!((x - y).abs() < 1e-5, "{what}: fused {x}, candle {y}");
        }
    };
    close(
        &next,
        n2.flatten_all().unwrap().to_vec1().unwrap(),
        "next embedding",
    );
    close(&r, r2.to_vec1().unwrap(), "reward");
    close(&p, p2.flatten_all().unwrap().to_vec1().unwrap(), "priors");
    close(&v, v2.to_vec1().unwrap(), "value");
}
