//! Behaviour of the batched environments through the public API: the racecar stand-in, the
//! normalized rewards, resets, the registry, input checking, and batch-versus-single equality.

use grove::env::{BatchEnv, EnvOptions, RewardVariant, lookup, make, make_with, names, registry};
use grove::{Error, rng};

/// One checked step of one state.
fn step1(env: &dyn BatchEnv, s: &[f32], a: u32) -> (Vec<f32>, f32, bool) {
    let mut n = vec![0.0; env.state_size()];
    let (mut r, mut t) = ([0.0], [false]);
    env.step(s, &[a], &mut n, &mut r, &mut t).unwrap();
    (n, r[0], t[0])
}

fn dist(s: &[f32]) -> f32 {
    (s[0] * s[0] + s[1] * s[1]).sqrt()
}

// ---------------------------------------------------------------- racecar

/// Racecar action index for (throttle, steer): throttle 0 back, 1 none, 2 forward; steer 0 left,
/// 1 none, 2 right.
fn car(throttle: u32, steer: u32) -> u32 {
    throttle * 3 + steer
}

#[test]
fn racecar_shape_and_limit() {
    let env = make("racecar").unwrap();
    assert_eq!(
        (env.state_size(), env.obs_size(), env.num_actions()),
        (2, 2, 9)
    );
    assert_eq!(env.episode_limit(), 20);
    let env = make_with(
        "racecar",
        EnvOptions {
            episode_limit: Some(7),
        },
    )
    .unwrap();
    assert_eq!(env.episode_limit(), 7);
}

#[test]
fn racecar_driving_forward_reaches_a_goal_straight_ahead() {
    let env = make("racecar").unwrap();
    let mut s = vec![5.0, 0.0];
    let mut closest = f32::INFINITY;
    for decision in 0..env.episode_limit() {
        let (n, r, t) = step1(env.as_ref(), &s, car(2, 1));
        assert!(!t, "racecar never terminates (decision {decision})");
        // The reward is minus the distance to the goal after the decision.
        assert_eq!(r, -dist(&n));
        closest = closest.min(dist(&n));
        s = n;
    }
    assert!(closest < 0.3, "closest approach {closest} m");
}

#[test]
fn racecar_one_decision_is_half_a_metre_at_full_speed() {
    let env = make("racecar").unwrap();
    let (n, r, _) = step1(env.as_ref(), &[5.0, 0.0], car(2, 1));
    assert!((n[0] - 4.5).abs() < 1e-4 && n[1].abs() < 1e-6, "{n:?}");
    assert!((r + 4.5).abs() < 1e-4);
}

#[test]
fn racecar_turning_left_brings_a_goal_on_the_left_ahead() {
    let env = make("racecar").unwrap();
    let goal = [3.0f32, 3.0];
    let bearing = |s: &[f32]| s[1].atan2(s[0]);
    let (left, _, _) = step1(env.as_ref(), &goal, car(2, 0));
    let (straight, _, _) = step1(env.as_ref(), &goal, car(2, 1));
    let (right, _, _) = step1(env.as_ref(), &goal, car(2, 2));
    assert!(bearing(&left).abs() < bearing(&goal).abs(), "{left:?}");
    assert!(bearing(&left).abs() < bearing(&straight).abs());
    assert!(
        bearing(&right) > bearing(&straight),
        "turning right moves it further left"
    );
    // Left and right are mirror images.
    let (mirror, _, _) = step1(env.as_ref(), &[3.0, -3.0], car(2, 2));
    assert!((mirror[0] - left[0]).abs() < 1e-5 && (mirror[1] + left[1]).abs() < 1e-5);
}

#[test]
fn racecar_reward_is_minus_distance_for_every_action() {
    let env = make("racecar").unwrap();
    let norm = make("racecar-norm").unwrap();
    let s = [2.0f32, -4.0];
    for a in 0..9 {
        let (n, r, t) = step1(env.as_ref(), &s, a);
        assert_eq!(r, -dist(&n), "action {a}");
        assert!(!t);
        let (n2, rn, _) = step1(norm.as_ref(), &s, a);
        assert_eq!(n, n2);
        assert!((rn - r / 140.0).abs() < 1e-7, "action {a}: {rn} vs {r}");
    }
}

// ---------------------------------------------------------------- normalized rewards

#[test]
fn cartpole_norm_rewards() {
    let raw = make("cartpole").unwrap();
    let norm = make("cartpole-norm").unwrap();
    let alive = [0.0f32, 0.0, 0.01, 0.0];
    let falling = [0.0f32, 0.0, 0.2094, 1.0];
    assert_eq!(step1(norm.as_ref(), &alive, 1).1, 0.005);
    let (_, r, t) = step1(norm.as_ref(), &falling, 1);
    assert!(t);
    assert_eq!(r, -1.0);
    assert_eq!(step1(raw.as_ref(), &alive, 1).1, 1.0);
    assert_eq!(step1(raw.as_ref(), &falling, 1).1, 1.0);
    // Off the track: x = 2.399 + 0.02 * 1.0 > 2.4.
    let (n, r, t) = step1(norm.as_ref(), &[2.399, 1.0, 0.0, 0.0], 0);
    assert!((n[0] - 2.419).abs() < 1e-6, "{n:?}");
    assert_eq!((r, t), (-1.0, true));
}

#[test]
fn mountaincar_norm_rewards() {
    let raw = make("mountaincar").unwrap();
    let norm = make("mountaincar-norm").unwrap();
    let at_flag = [0.49f32, 0.03];
    let start = [-0.5f32, 0.0];
    let (_, r, t) = step1(norm.as_ref(), &at_flag, 2);
    assert!(t);
    assert_eq!(r, 1.0);
    assert_eq!(
        step1(norm.as_ref(), &start, 1),
        (step1(raw.as_ref(), &start, 1).0, -0.005, false)
    );
    assert_eq!(step1(raw.as_ref(), &at_flag, 2).1, -1.0);
    assert_eq!(step1(raw.as_ref(), &start, 1).1, -1.0);
}

#[test]
fn acrobot_norm_rewards() {
    let raw = make("acrobot").unwrap();
    let norm = make("acrobot-norm").unwrap();
    let up = [std::f32::consts::PI - 0.05, 0.0, 0.0, 0.0];
    let down = [0.0f32; 4];
    let (_, r, t) = step1(norm.as_ref(), &up, 1);
    assert!(t);
    assert_eq!(r, 1.0);
    assert_eq!(step1(norm.as_ref(), &down, 1).1, -0.005);
    assert_eq!(step1(raw.as_ref(), &up, 1).1, 0.0);
    assert_eq!(step1(raw.as_ref(), &down, 1).1, -1.0);
}

#[test]
fn reward_variant_and_names() {
    for name in names() {
        let env = make(&name).unwrap();
        assert_eq!(env.name(), name);
        let want = if name.ends_with("-norm") {
            RewardVariant::Norm
        } else {
            RewardVariant::Raw
        };
        assert_eq!(env.reward_variant(), want);
    }
}

// ---------------------------------------------------------------- resets

#[test]
fn resets_are_deterministic_and_in_range() {
    // (name, per-component ranges)
    let cases: [(&str, &[(f32, f32)]); 3] = [
        ("cartpole", &[(-0.05, 0.05); 4]),
        ("mountaincar", &[(-0.6, -0.4), (0.0, 0.0)]),
        ("acrobot", &[(-0.1, 0.1); 4]),
    ];
    let b = 1000;
    for (name, ranges) in cases {
        let env = make(name).unwrap();
        let s = env.state_size();
        let mut a = vec![0.0; b * s];
        let mut a2 = vec![0.0; b * s];
        let mut other = vec![0.0; b * s];
        env.reset(42, &mut a).unwrap();
        env.reset(42, &mut a2).unwrap();
        env.reset(43, &mut other).unwrap();
        assert_eq!(a, a2, "{name}: same seed, same states");
        assert_ne!(a, other, "{name}: another seed, other states");
        for row in a.chunks(s) {
            for (k, (&v, &(lo, hi))) in row.iter().zip(ranges).enumerate() {
                assert!(
                    v >= lo && v <= hi,
                    "{name}: component {k} = {v} outside [{lo}, {hi}]"
                );
            }
        }
        // State b uses stream b: a batch's prefix equals a smaller batch.
        let mut few = vec![0.0; 3 * s];
        env.reset(42, &mut few).unwrap();
        assert_eq!(few[..], a[..3 * s]);
    }
    // Racecar: distance U(5, 7), bearing all around.
    let env = make("racecar").unwrap();
    let mut g = vec![0.0; 2 * b];
    env.reset(7, &mut g).unwrap();
    let mut quadrants = [0; 4];
    for p in g.chunks(2) {
        let d = dist(p);
        assert!((5.0 - 1e-5..=7.0 + 1e-5).contains(&d), "distance {d}");
        quadrants[(p[0] < 0.0) as usize * 2 + (p[1] < 0.0) as usize] += 1;
    }
    assert!(quadrants.iter().all(|&q| q > 150), "bearings {quadrants:?}");
}

// ---------------------------------------------------------------- registry

#[test]
fn registry_names_make_and_gym_ids_are_accepted() {
    let all = names();
    let variants: usize = registry().iter().map(|s| s.names().len()).sum();
    assert_eq!(all.len(), variants);
    for base in ["cartpole", "mountaincar", "acrobot", "racecar"] {
        assert!(all.contains(&base.to_string()));
        assert!(all.contains(&format!("{base}-norm")));
    }
    // A game has one variant (its rewards are its outcome) and ends by its rules.
    assert!(all.contains(&"tictactoe".to_string()));
    let e = make("tictactoe-norm")
        .err()
        .expect("no -norm game")
        .to_string();
    assert!(
        e.contains("no -norm") && e.contains("use `tictactoe`"),
        "{e}"
    );
    let limited = make_with(
        "tictactoe",
        EnvOptions {
            episode_limit: Some(5),
        },
    );
    let e = limited
        .err()
        .expect("no episode limit for a game")
        .to_string();
    assert!(e.contains("leave episode_limit unset"), "{e}");
    for name in &all {
        let env = make(name).unwrap_or_else(|e| panic!("{name}: {e}"));
        assert_eq!(env.name(), name);
    }
    for (id, want) in [
        ("CartPole-v1", "cartpole"),
        ("MountainCar-v0", "mountaincar"),
        ("Acrobot-v1", "acrobot"),
        ("CartPole-v1-norm", "cartpole-norm"),
        ("mountain_car", "mountaincar"),
    ] {
        assert_eq!(make(id).unwrap().name(), want, "{id}");
    }
    assert!(lookup("Acrobot-v1").is_ok());
    for spec in registry() {
        assert!(!spec.description.is_empty() && !spec.rewards.is_empty());
        assert!(!spec.description.contains("placeholder"), "{}", spec.name);
    }
}

#[test]
fn unknown_env_lists_the_valid_names() {
    let err = make("pendulum").err().expect("pendulum is not registered");
    match &err {
        Error::UnknownEnv { name, valid } => {
            assert_eq!(name, "pendulum");
            for n in names() {
                assert!(valid.contains(&n), "{valid}");
            }
        }
        other => panic!("wrong error {other:?}"),
    }
    let msg = err.to_string();
    assert!(
        msg.contains("pendulum") && msg.contains("acrobot-norm"),
        "{msg}"
    );
    assert!(matches!(
        make_with(
            "cartpole",
            EnvOptions {
                episode_limit: Some(0)
            }
        ),
        Err(Error::Config(_))
    ));
}

#[test]
fn episode_limits_default_and_configurable() {
    for (name, default) in [
        ("cartpole", 200),
        ("mountaincar", 200),
        ("acrobot", 200),
        ("racecar", 20),
    ] {
        assert_eq!(make(name).unwrap().episode_limit(), default, "{name}");
        let env = make_with(
            name,
            EnvOptions {
                episode_limit: Some(33),
            },
        )
        .unwrap();
        assert_eq!(env.episode_limit(), 33, "{name}");
    }
}

// ---------------------------------------------------------------- bad input

#[test]
fn bad_shapes_and_actions_are_errors_not_panics() {
    for name in names() {
        let env = make(&name).unwrap();
        let (s, o, a) = (env.state_size(), env.obs_size(), env.num_actions() as u32);
        let b = 3;
        let states = vec![0.1; b * s];
        let actions = vec![0u32; b];
        let mut next = vec![0.0; b * s];
        let mut rewards = vec![0.0; b];
        let mut done = vec![false; b];
        assert!(
            env.step(&states, &actions, &mut next, &mut rewards, &mut done)
                .is_ok()
        );
        let shape = |r: grove::Result<()>| matches!(r, Err(Error::Shape { .. }));
        assert!(
            shape(env.step(&states[1..], &actions, &mut next, &mut rewards, &mut done)),
            "{name}"
        );
        assert!(shape(env.step(
            &states,
            &actions,
            &mut next[1..],
            &mut rewards,
            &mut done
        )));
        assert!(shape(env.step(
            &states,
            &actions,
            &mut next,
            &mut rewards[1..],
            &mut done
        )));
        assert!(shape(env.step(
            &states,
            &actions,
            &mut next,
            &mut rewards,
            &mut done[1..]
        )));
        assert!(shape(env.step(
            &states,
            &actions[1..],
            &mut next,
            &mut rewards,
            &mut done
        )));
        let bad = vec![0, a, 1];
        match env.step(&states, &bad, &mut next, &mut rewards, &mut done) {
            Err(Error::InvalidAction {
                index,
                action,
                num_actions,
                ..
            }) => {
                assert_eq!((index, action, num_actions), (1, a, a as usize), "{name}");
            }
            other => panic!("{name}: expected InvalidAction, got {other:?}"),
        }
        let huge = vec![u32::MAX; b];
        assert!(matches!(
            env.step(&states, &huge, &mut next, &mut rewards, &mut done),
            Err(Error::InvalidAction { index: 0, .. })
        ));
        assert!(shape(env.reset(1, &mut vec![0.0; b * s + 1])));
        assert!(env.reset(1, &mut []).is_ok());
        let mut obs = vec![0.0; b * o];
        assert!(env.observe(&states, &mut obs).is_ok());
        assert!(shape(env.observe(&states, &mut obs[1..])));
        assert!(shape(env.observe(&states[1..], &mut obs)));
        // Empty batches are fine.
        assert!(env.step(&[], &[], &mut [], &mut [], &mut []).is_ok());
        // Non-finite states do not panic either.
        let weird = [f32::NAN, f32::INFINITY, -f32::INFINITY, 1e30, -1e30, 0.0];
        let ws: Vec<f32> = (0..b * s).map(|i| weird[i % weird.len()]).collect();
        assert!(
            env.step(&ws, &actions, &mut next, &mut rewards, &mut done)
                .is_ok()
        );
        assert!(env.observe(&ws, &mut obs).is_ok());
    }
}

// ---------------------------------------------------------------- batch equals single

#[test]
fn a_batch_equals_its_states_stepped_alone() {
    for name in names() {
        let env = make(&name).unwrap();
        let (s, o, a) = (env.state_size(), env.obs_size(), env.num_actions() as u32);
        // 37: full blocks of 16 and a partial one; 150: racecar's 64-lane blocks, then 16-lane ones.
        // States from reset plus random steps.
        for b in [1usize, 5, 16, 37, 150] {
            let mut states = vec![0.0; b * s];
            env.reset(9, &mut states).unwrap();
            let mut next = vec![0.0; b * s];
            let mut rewards = vec![0.0; b];
            let mut done = vec![false; b];
            for round in 0..6u64 {
                let actions: Vec<u32> = (0..b as u64).map(|i| rng::below(5, i, round, a)).collect();
                env.step(&states, &actions, &mut next, &mut rewards, &mut done)
                    .unwrap();
                for i in 0..b {
                    let (n1, r1, t1) = step1(env.as_ref(), &states[i * s..(i + 1) * s], actions[i]);
                    let nb = &next[i * s..(i + 1) * s];
                    assert!(
                        n1.iter().zip(nb).all(|(x, y)| x.to_bits() == y.to_bits()),
                        "{name} B={b} round {round} state {i}: alone {n1:?}, in the batch {nb:?}"
                    );
                    assert_eq!((r1, t1), (rewards[i], done[i]), "{name} B={b} state {i}");
                }
                let mut obs = vec![0.0; b * o];
                env.observe(&next, &mut obs).unwrap();
                for i in 0..b {
                    let mut o1 = vec![0.0; o];
                    env.observe(&next[i * s..(i + 1) * s], &mut o1).unwrap();
                    assert_eq!(o1[..], obs[i * o..(i + 1) * o], "{name} observe state {i}");
                }
                states.copy_from_slice(&next);
            }
        }
    }
}

#[test]
fn stepping_is_deterministic() {
    for name in names() {
        let env = make(&name).unwrap();
        let s = env.state_size();
        let b = 100;
        let mut states = vec![0.0; b * s];
        env.reset(3, &mut states).unwrap();
        let actions: Vec<u32> = (0..b as u64)
            .map(|i| rng::below(1, i, 0, env.num_actions() as u32))
            .collect();
        let run = || {
            let mut next = vec![0.0; b * s];
            let mut rewards = vec![0.0; b];
            let mut done = vec![false; b];
            env.step(&states, &actions, &mut next, &mut rewards, &mut done)
                .unwrap();
            (next, rewards, done)
        };
        assert_eq!(run(), run(), "{name}");
    }
}
