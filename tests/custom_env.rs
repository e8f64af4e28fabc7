//! The custom-environment example (`examples/custom_env.rs`): its Rust and WGSL steps agree, and
//! the two executors plan it to the same visit counts. Without an adapter the GPU half fails
//! where the variable CI is set and is skipped otherwise (as in `tests/gpu.rs`).

#[path = "../examples/custom_env.rs"]
#[allow(dead_code)]
mod custom_env;

use custom_env::Slider;
use grove::BatchEnv;
use grove::backend::gpu::{AdapterChoice, GpuContext, INSTALL_HINT, envs};

fn adapter_or_skip() -> bool {
    match GpuContext::new(AdapterChoice::Auto) {
        Ok(_) => true,
        Err(e) if std::env::var_os("CI").is_some() => panic!("CI is set but no adapter: {e}"),
        Err(e) => {
            eprintln!("skipped: no GPU adapter ({e}); {INSTALL_HINT}");
            false
        }
    }
}

#[test]
fn slider_steps_the_same_in_rust_and_wgsl() {
    if !adapter_or_skip() {
        return;
    }
    let ctx = GpuContext::new(AdapterChoice::Auto).unwrap();
    let env = Slider;
    let b = 512;
    let mut states = vec![0.0; b * 4];
    env.reset(3, &mut states).unwrap();
    // Moving states too: velocities in [-1, 1].
    for (i, s) in states.chunks_exact_mut(4).enumerate() {
        s[2] = grove::rng::uniform_in(5, i as u64, 0, -1.0, 1.0);
        s[3] = grove::rng::uniform_in(5, i as u64, 1, -1.0, 1.0);
    }
    let actions: Vec<u32> = (0..b as u32).map(|i| i % 5).collect();
    let (mut next, mut rewards, mut done) = (vec![0.0; b * 4], vec![0.0; b], vec![false; b]);
    env.step(&states, &actions, &mut next, &mut rewards, &mut done)
        .unwrap();
    let (gn, gr, gd) = envs::step_on_device(&ctx, &env, &states, &actions).unwrap();
    assert_eq!(next, gn, "next states");
    assert_eq!(rewards, gr, "rewards");
    assert_eq!(done, gd, "terminations");
    assert!(
        done.iter().any(|&d| d),
        "some states should leave the arena or reach the goal"
    );
}

#[test]
fn slider_plans_the_same_on_both_executors() {
    if !adapter_or_skip() {
        return;
    }
    let c = custom_env::compare(64, 6, AdapterChoice::Auto)
        .unwrap()
        .expect("an adapter was found above");
    assert!(c.executor.starts_with("GPU backend"), "{}", c.executor);
    for (d, (cv, gv)) in c.cpu_visits.iter().zip(&c.gpu_visits).enumerate() {
        assert_eq!(cv, gv, "decision {d}: root visit counts differ");
    }
}

#[test]
fn an_environment_without_wgsl_is_refused_by_the_gpu_and_searched_on_the_cpu_by_auto() {
    use grove::eval::UniformEvaluator;
    use grove::search::SearchConfig;
    use grove::{Backend, Planner};
    use std::sync::Arc;

    /// Slider without its WGSL twin (and named like a built-in, which must not matter).
    struct RustOnly;
    impl BatchEnv for RustOnly {
        fn name(&self) -> &str {
            "cartpole"
        }
        fn state_size(&self) -> usize {
            4
        }
        fn obs_size(&self) -> usize {
            4
        }
        fn num_actions(&self) -> usize {
            5
        }
        fn episode_limit(&self) -> usize {
            200
        }
        fn reward_variant(&self) -> grove::RewardVariant {
            grove::RewardVariant::Raw
        }
        fn reset_unchecked(&self, seed: u64, states: &mut [f32]) {
            Slider.reset_unchecked(seed, states)
        }
        fn step_unchecked(
            &self,
            s: &[f32],
            a: &[u32],
            n: &mut [f32],
            r: &mut [f32],
            t: &mut [bool],
        ) {
            Slider.step_unchecked(s, a, n, r, t)
        }
    }
    let env: Arc<dyn BatchEnv> = Arc::new(RustOnly);
    let cfg = SearchConfig::preset("thesis").unwrap();
    let make = |backend| {
        Planner::on(
            backend,
            env.clone(),
            Box::new(UniformEvaluator),
            cfg.clone(),
            (0..4).collect(),
            1,
        )
    };
    let adapter = adapter_or_skip();
    if adapter {
        let err = make(Backend::Gpu {
            adapter: AdapterChoice::Auto,
        })
        .err()
        .expect("the GPU executor cannot run an environment without WGSL")
        .to_string();
        assert!(err.contains("no WGSL step"), "{err}");
    }
    let p = make(Backend::Auto {
        adapter: AdapterChoice::Software,
    })
    .unwrap();
    assert!(
        p.backend_note().starts_with("CPU backend"),
        "{}",
        p.backend_note()
    );
    if adapter {
        assert!(
            p.backend_note().contains("no WGSL step"),
            "{}",
            p.backend_note()
        );
    }
}
