//! GPU backend tests on whatever adapter wgpu finds (Mesa llvmpipe in CI). Without an adapter they
//! fail when the variable CI is set and otherwise print that they were skipped.

use grove::backend::ExecutorInfo;
use grove::backend::gpu::layout::ForestLayout;
use grove::backend::gpu::{
    AdapterChoice, GpuContext, GpuExecutor, INSTALL_HINT, MlpKernel, envs, list_adapters,
};
use grove::eval::{Activation, Evaluator, Mlp, MlpShape, UniformEvaluator};
use grove::search::{Results, SearchConfig, Simulations};
use grove::{Backend, BatchEnv, Planner, env};
use std::sync::{Arc, OnceLock};

mod common;

/// The same search on both executors: `[CPU planner (1 thread), GPU planner on ctx]`, each with
/// its own evaluator from `evaluator` and the same tree keys.
fn on_both(
    ctx: &Arc<GpuContext>,
    env: &Arc<dyn BatchEnv>,
    evaluator: impl Fn() -> Box<dyn Evaluator>,
    cfg: &SearchConfig,
    keys: &[u64],
) -> [Planner; 2] {
    [Backend::Cpu, Backend::Device(ctx.clone())].map(|backend| {
        Planner::on(
            backend,
            env.clone(),
            evaluator(),
            cfg.clone(),
            keys.to_vec(),
            1,
        )
        .unwrap()
    })
}

/// How the MLP searches of the CPU (`c`) and the GPU (`g`) agree over their B trees with A
/// actions: the trees whose root visits are identical, and the largest root value difference.
fn mlp_agreement(c: &Results, g: &Results, a: usize) -> (usize, f32) {
    let same = (0..c.trees)
        .filter(|&t| c.visits[t * a..(t + 1) * a] == g.visits[t * a..(t + 1) * a])
        .count();
    let worst = (0..c.trees)
        .map(|t| (c.root_value[t] - g.root_value[t]).abs())
        .fold(0.0f32, f32::max);
    (same, worst)
}

/// The device (one per test binary), or None (test skipped) where no adapter exists and CI is unset.
fn context() -> Option<Arc<GpuContext>> {
    static CTX: OnceLock<std::result::Result<Arc<GpuContext>, String>> = OnceLock::new();
    match CTX.get_or_init(|| {
        GpuContext::new(AdapterChoice::Auto)
            .map(Arc::new)
            .map_err(|e| e.to_string())
    }) {
        Ok(ctx) => Some(ctx.clone()),
        Err(e) => {
            if std::env::var_os("CI").is_some() {
                panic!("CI is set but no GPU adapter is usable: {e}");
            }
            eprintln!("skipped: no GPU adapter ({e}); {INSTALL_HINT}");
            None
        }
    }
}

/// `ctx` once per forest layout: the CPU's rows, and trees in blocks of 32 (the hardware
/// default), so every parity test below holds for both.
fn layouts(ctx: &Arc<GpuContext>) -> [Arc<GpuContext>; 2] {
    [ForestLayout::Rows, ForestLayout::Blocked]
        .map(|l| Arc::new(ctx.with_choices(l, ctx.mlp_kernel)))
}

/// Every MLP kernel this device runs (`lanes` needs immediates; said once where it is skipped).
fn kernels(ctx: &GpuContext) -> Vec<MlpKernel> {
    if !ctx.immediates {
        static SAID: OnceLock<()> = OnceLock::new();
        SAID.get_or_init(|| {
            eprintln!(
                "{}: no immediates, so the lanes MLP kernel is not tested",
                ctx.adapter.name
            )
        });
    }
    MlpKernel::ALL
        .into_iter()
        .filter(|&k| k != MlpKernel::Lanes || ctx.immediates)
        .collect()
}

/// Environments the GPU backend runs, with a box of plausible states to draw from per dimension.
fn gpu_envs() -> Vec<(&'static str, Vec<(f32, f32)>)> {
    vec![
        (
            "cartpole",
            vec![(-2.4, 2.4), (-3.0, 3.0), (-0.25, 0.25), (-3.5, 3.5)],
        ),
        ("mountaincar", vec![(-1.2, 0.6), (-0.07, 0.07)]),
        ("mountaincar-norm", vec![(-1.2, 0.6), (-0.07, 0.07)]),
        (
            "cartpole-norm",
            vec![(-2.4, 2.4), (-3.0, 3.0), (-0.25, 0.25), (-3.5, 3.5)],
        ),
        ("acrobot", ACROBOT_BOX.to_vec()),
        ("acrobot-norm", ACROBOT_BOX.to_vec()),
        ("racecar", vec![(-7.0, 7.0), (-7.0, 7.0)]),
        ("racecar-norm", vec![(-7.0, 7.0), (-7.0, 7.0)]),
    ]
}

/// Acrobot: angles in [-pi, pi], velocities within their clips (4 pi, 9 pi).
const ACROBOT_BOX: [(f32, f32); 4] = [
    (-std::f32::consts::PI, std::f32::consts::PI),
    (-std::f32::consts::PI, std::f32::consts::PI),
    (-4.0 * std::f32::consts::PI, 4.0 * std::f32::consts::PI),
    (-9.0 * std::f32::consts::PI, 9.0 * std::f32::consts::PI),
];

/// Step parity tolerance: 1e-5, except acrobot and racecar.
///
/// Acrobot: 2e-4 of max(1, |x|), and no more than the dynamics' own sensitivity to rounding
/// (`one_ulp_sensitivity`, asserted below). One RK4 step of 0.2 s at up to 9 pi rad/s is so
/// ill-conditioned that moving one input component by one ulp moves the next velocities by up to
/// about 1e-3 rad/s on these states, so 1e-5 is reachable only bit for bit. The CPU kernel is
/// unfused like llvmpipe (whose WGSL `fma` is a multiply and an add, see
/// `device_arithmetic_is_ieee_where_parity_needs_it`), which brought the largest difference from
/// about 1e-3 to 1.05e-4 rad/s; the rest is the device's sin/cos, 1 ulp off the Rust polynomial on a
/// quarter of the inputs.
/// The largest change of a next state's velocities (components 2, 3: the angles wrap) when one
/// component of the input state moves by one ulp, on the CPU: how much rounding alone can move a step.
fn one_ulp_sensitivity(env: &dyn BatchEnv, states: &[f32], actions: &[u32]) -> f32 {
    let (b, s) = (actions.len(), env.state_size());
    let step = |x: &[f32]| {
        let mut next = vec![0.0; b * s];
        let (mut r, mut d) = (vec![0.0; b], vec![false; b]);
        env.step(x, actions, &mut next, &mut r, &mut d).unwrap();
        next
    };
    let base = step(states);
    let mut worst = 0.0f32;
    for k in 0..s {
        let mut moved = states.to_vec();
        for i in 0..b {
            moved[i * s + k] = f32::from_bits(moved[i * s + k].to_bits() + 1);
        }
        let out = step(&moved);
        for i in 0..b {
            for j in 2..s {
                worst = worst.max((out[i * s + j] - base[i * s + j]).abs());
            }
        }
    }
    worst
}

fn tolerance(name: &str, x: f32) -> f32 {
    if name.starts_with("acrobot") {
        return 2e-4 * x.abs().max(1.0);
    }
    if name.starts_with("racecar") {
        // 50 substeps of fused (Rust, FMA hardware) against unfused (llvmpipe) multiply-adds on
        // coordinates up to ~10 m: a few ulps of 1e-6 each.
        2e-6 * x.abs().max(1.0) + 1e-5
    } else {
        1e-5
    }
}

/// |x - y|, for the wrapped angles of acrobot (state components 0 and 1) modulo 2 pi: a state within
/// rounding of +-pi may wrap to the other side.
fn state_difference(name: &str, k: usize, x: f32, y: f32) -> f32 {
    let d = (x - y).abs();
    if name.starts_with("acrobot") && k < 2 {
        d.min((d - 2.0 * std::f32::consts::PI).abs())
    } else {
        d
    }
}

fn uniform(seed: u64, i: u64, k: u64, lo: f32, hi: f32) -> f32 {
    grove::rng::uniform_in(seed, i, k, lo, hi)
}

#[test]
fn adapters_are_listed_with_their_limits() {
    let Some(ctx) = context() else { return };
    let (all, pick) = list_adapters(AdapterChoice::Auto);
    assert!(!all.is_empty());
    let pick = pick.expect("auto picks an adapter when one exists");
    for a in &all {
        eprintln!("{a}");
        assert!(a.max_storage_buffer_binding_size > 0);
        assert!(a.max_storage_buffers_per_shader_stage > 0);
        assert!(a.max_compute_invocations_per_workgroup > 0);
    }
    assert_eq!(all[pick].name, ctx.adapter.name);
    let (_, soft) = list_adapters(AdapterChoice::Software);
    if let Some(i) = soft {
        assert!(all[i].software);
    }
    assert!(AdapterChoice::parse("software").is_ok());
    assert!(AdapterChoice::parse("quantum").is_err());
}

#[test]
fn env_shaders_match_rust_envs_on_10000_random_states() {
    let Some(ctx) = context() else { return };
    let b = 10_000;
    for (name, ranges) in gpu_envs() {
        let env = env::make(name).unwrap();
        let s = env.state_size();
        assert_eq!(s, ranges.len(), "{name}");
        let states: Vec<f32> = (0..b * s)
            .map(|i| {
                let (lo, hi) = ranges[i % s];
                uniform(7, (i / s) as u64, (i % s) as u64, lo, hi)
            })
            .collect();
        let a = env.num_actions() as u32;
        let actions: Vec<u32> = (0..b as u64)
            .map(|i| grove::rng::below(8, i, 0, a))
            .collect();
        let mut next = vec![0.0; b * s];
        let mut rewards = vec![0.0; b];
        let mut done = vec![false; b];
        env.step(&states, &actions, &mut next, &mut rewards, &mut done)
            .unwrap();
        let (gnext, grewards, gdone, gobs) =
            envs::step_and_observe_on_device(&ctx, env.as_ref(), &states, &actions).unwrap();
        // The states go in as a forest array: the other layout gives the same bits.
        for other in layouts(&ctx) {
            let again =
                envs::step_and_observe_on_device(&other, env.as_ref(), &states, &actions).unwrap();
            let layout = other.forest_layout;
            assert!(
                again
                    .0
                    .iter()
                    .zip(&gnext)
                    .all(|(x, y)| x.to_bits() == y.to_bits()),
                "{name} {layout:?}"
            );
            assert_eq!(
                (&again.1, &again.2),
                (&grewards, &gdone),
                "{name} {layout:?}"
            );
            assert!(
                again
                    .3
                    .iter()
                    .zip(&gobs)
                    .all(|(x, y)| x.to_bits() == y.to_bits()),
                "{name} {layout:?}"
            );
        }
        let (mut worst, mut worst_rel) = (0.0f32, 0.0f32);
        for i in 0..b * s {
            let d = state_difference(name, i % s, next[i], gnext[i]);
            worst = worst.max(d);
            worst_rel = worst_rel.max(d / next[i].abs().max(1.0));
            assert!(
                d <= tolerance(name, next[i]),
                "{name}: state {} value {}: Rust {} GPU {} (from {:?}, action {})",
                i / s,
                i % s,
                next[i],
                gnext[i],
                &states[i / s * s..i / s * s + s],
                actions[i / s]
            );
        }
        if name.starts_with("racecar") {
            // The reward is minus the distance of the next state, so it carries the state's rounding.
            for (r, g) in rewards.iter().zip(&grewards) {
                assert!(
                    (r - g).abs() <= tolerance(name, *r),
                    "{name}: reward Rust {r} GPU {g}"
                );
            }
        } else {
            assert_eq!(rewards, grewards, "{name}: rewards");
        }
        assert_eq!(done, gdone, "{name}: terminated");
        // The observation of the device's next state (what the evaluate pass reads) against the
        // Rust observation of the same state.
        let o = env.obs_size();
        let mut obs = vec![0.0; b * o];
        env.observe(&gnext, &mut obs).unwrap();
        assert_eq!(obs.len(), gobs.len(), "{name}: observations");
        let worst_obs = obs
            .iter()
            .zip(&gobs)
            .map(|(x, y)| (x - y).abs())
            .fold(0.0f32, f32::max);
        assert!(
            worst_obs <= 1e-6,
            "{name}: max |observation difference| {worst_obs:e}"
        );
        if name.starts_with("acrobot") {
            let sensitivity = one_ulp_sensitivity(env.as_ref(), &states, &actions);
            eprintln!(
                "{name}: a 1-ulp change of the input moves the next state by up to {sensitivity:e}"
            );
            assert!(
                worst <= sensitivity,
                "{name}: the GPU differs by {worst:e}, more than rounding alone explains ({sensitivity:e})"
            );
        }
        let n_done = done.iter().filter(|&&d| d).count();
        eprintln!(
            "{name}: max |next state difference| {worst:e} (relative to max(1, |x|): {worst_rel:e}), {n_done} of {b} terminated"
        );
    }
}

/// Root visit counts of one CPU and one GPU search from the same roots, then `decisions - 1` more
/// after taking the CPU's action on both (tree reuse on the device).
/// What CPU = GPU means on this adapter. On a software adapter (llvmpipe: no fused multiply-add,
/// correctly rounded division and square root, the CPU's arithmetic) every tree's visit counts
/// are the CPU's and root values agree within 1e-5. A hardware adapter may fuse or round
/// differently, which flips near-ties: at least 99% of trees identical, root values within 1e-4
/// relative. The rule applied is printed.
struct Parity {
    /// Fraction of trees whose root visits may differ.
    differ: f64,
    /// Relative tolerance of root values in identical trees.
    root_value: f32,
}

impl Parity {
    fn of(ctx: &GpuContext) -> Parity {
        let software = ctx.adapter.device_type == "Cpu";
        let rule = if software {
            Parity {
                differ: 0.0,
                root_value: 1e-5,
            }
        } else {
            Parity {
                differ: 0.01,
                root_value: 1e-4,
            }
        };
        static SAID: OnceLock<()> = OnceLock::new();
        SAID.get_or_init(|| {
            eprintln!(
                "parity on {} ({}): {}",
                ctx.adapter.name,
                ctx.adapter.device_type,
                if software {
                    "exact visit counts (software adapter)"
                } else {
                    "at least 99% of trees identical, root values within 1e-4 (hardware adapter)"
                }
            )
        });
        rule
    }

    /// Asserts that `differ` of `b` trees differing is within the rule.
    fn check_trees(&self, differ: usize, b: usize, what: impl Fn() -> String) {
        assert!(
            differ as f64 <= self.differ * b as f64,
            "{}: {differ} of {b} trees differ (allowed: {:.0}%)",
            what(),
            100.0 * self.differ
        );
    }
}

fn compare_uniform(name: &str, preset: &str, b: usize, n: u32, decisions: usize) {
    compare_uniform_with(name, preset, b, n, decisions, |_| {});
}

/// [`compare_uniform`] with the preset's config changed by `tweak` first; returns the kept nodes
/// tree reuse dropped (`Transition::trimmed`, the same on both) over all decisions, and the
/// forest's capacity at the end (the same on both; it grows with `capacity = 0`).
fn compare_uniform_with(
    name: &str,
    preset: &str,
    b: usize,
    n: u32,
    decisions: usize,
    tweak: impl Fn(&mut SearchConfig),
) -> (u64, usize) {
    let Some(ctx) = context() else {
        return (0, 0);
    };
    let [rows, blocked] = layouts(&ctx).map(|ctx| {
        eprintln!(
            "{name} {preset} B = {b}: forest layout {:?}",
            ctx.forest_layout
        );
        compare_uniform_on(&ctx, name, preset, b, n, decisions, &tweak)
    });
    assert_eq!(
        rows, blocked,
        "{name} {preset}: trimmed nodes and capacity by layout"
    );
    rows
}

/// [`compare_uniform_with`] on one context.
fn compare_uniform_on(
    ctx: &Arc<GpuContext>,
    name: &str,
    preset: &str,
    b: usize,
    n: u32,
    decisions: usize,
    tweak: &impl Fn(&mut SearchConfig),
) -> (u64, usize) {
    let mut trimmed = 0u64;
    let env: Arc<dyn BatchEnv> = Arc::from(env::make(name).unwrap());
    let mut cfg = SearchConfig {
        simulations: Simulations::Fixed { n },
        ..SearchConfig::preset(preset).unwrap()
    };
    tweak(&mut cfg);
    let mut roots = vec![0.0; b * env.state_size()];
    env.reset(3, &mut roots).unwrap();
    let keys: Vec<u64> = (0..b as u64).collect();
    let [mut cpu, mut gpu] = on_both(ctx, &env, || Box::new(UniformEvaluator), &cfg, &keys);
    assert!(matches!(gpu.executor(), ExecutorInfo::Gpu { .. }));
    cpu.set_roots(&roots).unwrap();
    gpu.set_roots(&roots).unwrap();
    let a = env.num_actions();
    for d in 0..decisions {
        let c = cpu.search().unwrap().clone();
        let g = gpu.search().unwrap().clone();
        let mut differ = vec![false; b];
        for t in 0..b {
            let (cv, gv) = (&c.visits[t * a..(t + 1) * a], &g.visits[t * a..(t + 1) * a]);
            if cv != gv {
                if differ.iter().filter(|&&x| x).count() < 5 {
                    eprintln!("{name} {preset} decision {d} tree {t}: CPU {cv:?} GPU {gv:?}");
                }
                differ[t] = true;
            }
        }
        let rule = Parity::of(ctx);
        rule.check_trees(differ.iter().filter(|&&x| x).count(), b, || {
            format!("{name} {preset} decision {d}")
        });
        for t in (0..b).filter(|&t| !differ[t]) {
            assert_eq!(c.action[t], g.action[t]);
            assert_eq!(c.tree_nodes[t], g.tree_nodes[t], "{name} {preset} tree {t}");
            let close = |x: f32, y: f32, tol: f32| (x - y).abs() <= tol * x.abs().max(1.0);
            assert!(
                close(c.root_value[t], g.root_value[t], rule.root_value),
                "{name} {preset} tree {t}: root value"
            );
            assert!(
                close(c.return_mean[t], g.return_mean[t], 1e-4),
                "{name} {preset} tree {t}: return"
            );
            // Gumbel's sigma rescales Q by the node's min-max width times 50 + max n, so the
            // dynamics' last-ulp differences (racecar's continuous rewards, see `tolerance`) grow
            // by that factor in sigma and in the improved policy; visit counts stay exact.
            let gumbel = cfg.formula == grove::search::Formula::Gumbel;
            for k in 0..a {
                let (x, y) = (c.q_norm[t * a + k], g.q_norm[t * a + k]);
                let tol = if gumbel { 1e-2 } else { 1e-4 };
                assert!(
                    (x - y).abs() <= tol * x.abs().max(1.0),
                    "{name} {preset} tree {t}: {x} {y}"
                );
                let (x, y) = (c.policy[t * a + k], g.policy[t * a + k]);
                if gumbel {
                    assert!((x - y).abs() <= 1e-2 * x.max(1e-3), "{name}: {x} {y}");
                } else {
                    assert_eq!(x, y);
                }
            }
        }
        let actions = c.action.clone();
        let ct = cpu.advance(&actions).unwrap();
        let (cpu_next, cpu_trimmed) = (ct.next_states.to_vec(), ct.trimmed.to_vec());
        let tr = gpu.advance(&actions).unwrap();
        for (x, y) in cpu_next.iter().zip(&tr.next_states) {
            assert!((x - y).abs() <= 1e-5);
        }
        assert_eq!(
            cpu_trimmed, tr.trimmed,
            "{name} {preset} decision {d}: trimmed"
        );
        trimmed += cpu_trimmed.iter().map(|&k| k as u64).sum::<u64>();
        assert_eq!(
            cpu.shape(),
            gpu.shape(),
            "{name} {preset} decision {d}: shape"
        );
    }
    (trimmed, cpu.shape().capacity)
}

#[test]
fn reuse_past_the_kept_capacity_drops_the_same_nodes_as_the_cpu() {
    // capacity 40 at n = 32: at most 8 kept nodes, so most reroots drop some.
    let (trimmed, _) = compare_uniform_with("cartpole", "thesis", 64, 32, 4, |c| c.capacity = 40);
    if context().is_some() {
        assert!(trimmed > 0, "no reroot dropped a node");
    }
}

/// The uniform search at batch sizes on both sides of the workgroup size (64) and past 65536
/// trees, with A = 2, 3 and 9.
#[test]
fn uniform_search_matches_cpu_at_edge_batch_sizes() {
    for (name, b, n) in [
        ("cartpole", 1, 16),
        ("acrobot", 63, 16),
        ("racecar", 65, 16),
        ("cartpole", 300, 16),
        ("acrobot", 4097, 8),
        ("racecar", 65537, 4),
    ] {
        compare_uniform(name, "thesis", b, n, 2);
    }
}

#[test]
fn a_growing_forest_grows_on_both_and_keeps_every_node() {
    // capacity = 0 starts at 2 (n + 1) = 34 with reuse and grows when kept subtrees need more
    // (a small c concentrates the search, so the kept subtrees are large).
    let (trimmed, capacity) = compare_uniform_with("cartpole", "thesis", 64, 16, 6, |c| {
        c.c = grove::search::CSchedule::constant(0.05);
    });
    if context().is_some() {
        assert_eq!(trimmed, 0);
        assert!(capacity > 34, "the forest never grew ({capacity})");
    }
}

/// [`compare_uniform`] on `family` under three tree policies, and on its `-norm` rewards.
fn compare_uniform_presets(family: &str) {
    for preset in ["thesis", "original", "uct"] {
        compare_uniform(family, preset, 64, 32, 3);
    }
    compare_uniform(&format!("{family}-norm"), "thesis", 64, 32, 3);
}

/// Dirichlet root noise: drawn on the host for both executors, mixed and restored on the device.
#[test]
fn root_noise_search_matches_cpu() {
    for preset in ["thesis", "original"] {
        compare_uniform_with("cartpole", preset, 64, 32, 3, |cfg| {
            cfg.root_noise = Some(grove::search::RootNoise {
                alpha: 0.3,
                fraction: 0.25,
            });
            cfg.seed = 5;
        });
    }
}

/// An evaluator without a shader (a random rollout, which reads states and draws from the leaf
/// keys) runs on the host for the GPU search: the same keys and states give the same values, so
/// the visit counts are the CPU's, decision after decision with tree reuse.
#[test]
fn host_evaluated_rollouts_match_cpu() {
    let Some(ctx) = context() else { return };
    let env: Arc<dyn BatchEnv> = Arc::from(env::make("cartpole").unwrap());
    let cfg = SearchConfig {
        simulations: Simulations::Fixed { n: 16 },
        ..SearchConfig::preset("uct").unwrap()
    };
    let b = 32;
    let mut roots = vec![0.0; b * 4];
    env.reset(8, &mut roots).unwrap();
    let keys: Vec<u64> = (0..b as u64).collect();
    let rollout = || -> Box<dyn Evaluator> {
        Box::new(grove::eval::RolloutEvaluator::new(env.clone(), 20, 1.0, 3))
    };
    for ctx in layouts(&ctx) {
        let [mut cpu, mut gpu] = on_both(&ctx, &env, rollout, &cfg, &keys);
        assert!(matches!(gpu.executor(), ExecutorInfo::Gpu { .. }));
        cpu.set_roots(&roots).unwrap();
        gpu.set_roots(&roots).unwrap();
        for d in 0..3 {
            let c = cpu.search().unwrap().clone();
            let g = gpu.search().unwrap().clone();
            let layout = ctx.forest_layout;
            assert_eq!(c.visits, g.visits, "{layout:?} decision {d}");
            assert_eq!(c.root_value, g.root_value, "{layout:?} decision {d}");
            cpu.advance(&c.action).unwrap();
            gpu.advance(&c.action).unwrap();
        }
    }
    // Auto does not pick the GPU for it (a round trip per simulation).
    let auto = Planner::on(
        Backend::Auto {
            adapter: AdapterChoice::Auto,
        },
        env.clone(),
        rollout(),
        cfg,
        keys,
        1,
    )
    .unwrap();
    assert!(
        auto.backend_note().contains("no GPU shader"),
        "{}",
        auto.backend_note()
    );
}

/// TieBreak::Random: the device draws the CPU's numbers (`shaders/rng.wgsl`, the same counter).
/// With uniform priors every unvisited edge ties, so nearly every selection draws.
#[test]
fn random_tie_breaks_match_cpu() {
    for (name, preset) in [
        ("cartpole", "thesis"),
        ("cartpole", "uct"),
        ("acrobot", "original"),
    ] {
        compare_uniform_with(name, preset, 64, 32, 3, |cfg| {
            cfg.tie_break = grove::search::TieBreak::Random;
            cfg.seed = 11;
        });
    }
}

#[test]
fn uniform_search_matches_cpu_cartpole() {
    compare_uniform_presets("cartpole");
}

#[test]
fn uniform_search_matches_cpu_mountaincar() {
    compare_uniform_presets("mountaincar");
}

#[test]
fn uniform_search_matches_cpu_acrobot() {
    compare_uniform_presets("acrobot");
}

#[test]
fn uniform_search_matches_cpu_racecar() {
    compare_uniform_presets("racecar");
}

#[test]
fn mlp_pass_matches_candle() {
    let Some(ctx) = context() else { return };
    let env: Arc<dyn BatchEnv> = Arc::from(env::make("cartpole").unwrap());
    for (hidden, activation) in [
        (64, Activation::Elu),
        (33, Activation::Tanh),
        (128, Activation::Elu),
        (256, Activation::Relu),
        (300, Activation::Elu),
    ] {
        let shape = MlpShape {
            obs: 4,
            hidden,
            actions: 2,
            activation,
        };
        let mlp = Mlp::new(shape, 11).unwrap();
        let l = 300;
        let obs: Vec<f32> = (0..l * 4)
            .map(|i| uniform(5, i as u64, 0, -3.0, 3.0))
            .collect();
        let mut priors = vec![0.0; l * 2];
        let mut values = vec![0.0; l];
        mlp.predict(&obs, &mut priors, &mut values).unwrap();
        let cfg = SearchConfig::preset("thesis").unwrap();
        let mut gpu = GpuExecutor::new(ctx.clone(), env.clone(), &mlp, cfg, l).unwrap();
        let (gp, gv) = gpu.evaluate_on_device(&obs).unwrap();
        let mut worst = 0.0f32;
        for (x, y) in priors.iter().zip(&gp).chain(values.iter().zip(&gv)) {
            worst = worst.max((x - y).abs());
        }
        eprintln!("hidden {hidden} {activation:?}: max |difference| {worst:e}");
        assert!(worst <= 1e-4, "hidden {hidden}: max difference {worst}");
    }
}

/// Every MLP kernel (the tiled passes, the one-thread-per-tree GEMM, the per-tree kernels) against
/// candle's forward at batch sizes on both sides of the workgroup (64) and tile (64 x 64) edges,
/// hidden widths that fill no tile, and A = 2, 3 and 9, with NaN in every output and scratch buffer
/// beforehand (a value a kernel fails to write stays NaN).
#[test]
fn mlp_kernels_match_candle_at_edge_sizes() {
    let Some(ctx) = context() else { return };
    let cases = [
        ("cartpole", 1, 33, Activation::Elu),
        ("cartpole", 63, 100, Activation::Tanh),
        ("acrobot", 65, 256, Activation::Elu),
        // 255 = 128 + 64 + ... + 1: every step of mlp_lanes.wgsl's sum; 320, its widest layer.
        ("cartpole", 65, 255, Activation::Relu),
        ("acrobot", 300, 320, Activation::Tanh),
        ("racecar", 300, 300, Activation::Relu),
        ("racecar", 300, 33, Activation::Elu),
        ("acrobot", 4097, 33, Activation::Elu),
        ("cartpole", 65537, 100, Activation::Elu),
    ];
    for (name, b, hidden, activation) in cases {
        let env: Arc<dyn BatchEnv> = Arc::from(env::make(name).unwrap());
        let (o, a) = (env.obs_size(), env.num_actions());
        let shape = MlpShape {
            obs: o,
            hidden,
            actions: a,
            activation,
        };
        let mlp = Mlp::new(shape, b as u64).unwrap();
        let obs: Vec<f32> = (0..b * o)
            .map(|i| uniform(9, i as u64, 0, -3.0, 3.0))
            .collect();
        let (mut priors, mut values) = (vec![0.0; b * a], vec![0.0; b]);
        mlp.predict(&obs, &mut priors, &mut values).unwrap();
        for kernel in kernels(&ctx) {
            let cfg = SearchConfig::preset("thesis").unwrap();
            let ctx = Arc::new(ctx.with_choices(ctx.forest_layout, kernel));
            let mut gpu = GpuExecutor::new(ctx, env.clone(), &mlp, cfg, b).unwrap();
            gpu.poison_evaluation();
            let (gp, gv) = gpu.evaluate_on_device(&obs).unwrap();
            let mut worst = 0.0f32;
            for (x, y) in priors.iter().zip(&gp).chain(values.iter().zip(&gv)) {
                assert!(y.is_finite(), "{name} B {b} h {hidden} {kernel:?}: {y}");
                worst = worst.max((x - y).abs());
            }
            eprintln!("{name} B {b} h {hidden} {kernel:?}: max |difference| {worst:e}");
            assert!(worst <= 1e-4, "{name} B {b} h {hidden} {kernel:?}: {worst}");
        }
    }
}

#[test]
fn too_many_nodes_error_names_the_largest_forest() {
    let Some(ctx) = context() else { return };
    let env: Arc<dyn BatchEnv> = Arc::from(env::make("cartpole").unwrap());
    // 2^17 trees of 4096 nodes (inside a software adapter's loop limit, see
    // `forests_at_the_software_loop_limit_...`): 8 GiB of states.
    let cfg = SearchConfig {
        capacity: 4096,
        ..SearchConfig::preset("thesis").unwrap()
    };
    let err = Planner::on(
        Backend::Device(ctx),
        env,
        Box::new(UniformEvaluator),
        cfg,
        (0..1 << 17).collect(),
        0,
    )
    .err()
    .expect("too large")
    .to_string();
    assert!(err.contains("B x N may be at most"), "{err}");
}

/// The GPU executor does not run a search that knows the steps left: it says so and names the
/// CPU executor.
#[test]
fn a_search_that_knows_the_steps_left_is_refused_on_the_device() {
    let Some(ctx) = context() else { return };
    let env: Arc<dyn BatchEnv> = Arc::from(env::make("cartpole").unwrap());
    let cfg = SearchConfig {
        knows_steps_left: true,
        ..SearchConfig::preset("thesis").unwrap()
    };
    let err = Planner::on(
        Backend::Device(ctx),
        env,
        Box::new(UniformEvaluator),
        cfg,
        vec![0, 1],
        0,
    )
    .err()
    .expect("refused")
    .to_string();
    assert!(
        err.contains("knows_steps_left") && err.contains("CPU executor"),
        "{err}"
    );
}

#[test]
fn shader_errors_name_the_shader() {
    let Some(ctx) = context() else { return };
    let err = match ctx.shader("shaders/broken.wgsl", "fn main( {") {
        Ok(_) => panic!("a broken shader compiled"),
        Err(e) => e.to_string(),
    };
    assert!(err.contains("shaders/broken.wgsl"), "{err}");
}

/// A compute pipeline of `entry` in the probe shader `src`, with the layout its bindings imply.
fn probe_pipeline(ctx: &GpuContext, name: &str, src: &str, entry: &str) -> wgpu::ComputePipeline {
    let module = ctx.shader(name, src).unwrap();
    ctx.device
        .create_compute_pipeline(&wgpu::ComputePipelineDescriptor {
            label: None,
            layout: None,
            module: &module,
            entry_point: Some(entry),
            compilation_options: Default::default(),
            cache: None,
        })
}

/// What exact parity with the CPU relies on: correctly rounded division and sqrt, and no fusing of
/// `a * b + c` by the shader compiler (the fma counts are informational).
#[test]
fn device_arithmetic_is_ieee_where_parity_needs_it() {
    let Some(ctx) = context() else { return };
    eprintln!("adapter: {}", ctx.adapter);
    let src = r#"
@group(0) @binding(0) var<storage, read> a: array<f32>;
@group(0) @binding(1) var<storage, read> b: array<f32>;
@group(0) @binding(2) var<storage, read> c: array<f32>;
@group(0) @binding(3) var<storage, read_write> o: array<f32>;
@compute @workgroup_size(64)
fn main(@builtin(global_invocation_id) id: vec3<u32>) {
    let i = id.x;
    let n = arrayLength(&a);
    if i >= n { return; }
    o[i] = a[i] / b[i];
    o[n + i] = a[i] * b[i] + c[i];
    o[2u * n + i] = fma(a[i], b[i], c[i]);
    o[3u * n + i] = sqrt(b[i]);
    o[4u * n + i] = log(b[i]);
    o[5u * n + i] = (a[i] - c[i]) * b[i] + c[i];
}
"#;
    let n = 1 << 16;
    let mut x = 12345u64;
    let mut rnd = || {
        x = grove::rng::mix64(x.wrapping_add(1));
        (x >> 40) as f32 / (1u64 << 24) as f32
    };
    let a: Vec<f32> = (0..n).map(|_| rnd() * 100.0 - 50.0).collect();
    let b: Vec<f32> = (0..n).map(|_| rnd() * 64.0 + 0.5).collect();
    let c: Vec<f32> = (0..n).map(|_| rnd() * 10.0 - 5.0).collect();
    let pipe = probe_pipeline(&ctx, "probe", src, "main");
    let bufs = [
        ctx.storage("a", &a),
        ctx.storage("b", &b),
        ctx.storage("c", &c),
        ctx.storage("o", &vec![0f32; 6 * n]),
    ];
    let layout = pipe.get_bind_group_layout(0);
    let entries: Vec<wgpu::BindGroupEntry> = bufs
        .iter()
        .enumerate()
        .map(|(i, b)| wgpu::BindGroupEntry {
            binding: i as u32,
            resource: b.as_entire_binding(),
        })
        .collect();
    let bg = ctx.device.create_bind_group(&wgpu::BindGroupDescriptor {
        label: None,
        layout: &layout,
        entries: &entries,
    });
    let mut enc = ctx.device.create_command_encoder(&Default::default());
    {
        let mut pass = enc.begin_compute_pass(&Default::default());
        pass.set_pipeline(&pipe);
        pass.set_bind_group(0, &bg, &[]);
        pass.dispatch_workgroups((n as u32).div_ceil(64), 1, 1);
    }
    let out = ctx.submit_and_read(enc, &[&bufs[3]]).unwrap();
    let o: &[f32] = bytemuck::cast_slice(&out[0]);
    let count = |k: usize, f: &dyn Fn(usize) -> f32| {
        (0..n)
            .filter(|&i| o[k * n + i].to_bits() != f(i).to_bits())
            .count()
    };
    let div = count(0, &|i| a[i] / b[i]);
    let unfused = count(1, &|i| a[i] * b[i] + c[i]);
    let sqrt = count(3, &|i| b[i].sqrt());
    let mixed = count(5, &|i| (a[i] - c[i]) * b[i] + c[i]);
    eprintln!(
        "mismatches of {n}: div {div}, a*b+c {unfused}, sqrt {sqrt}, (a-c)*b+c {mixed}; fma vs fused {}, fma vs unfused {}, log vs libm {}",
        count(2, &|i| a[i].mul_add(b[i], c[i])),
        count(2, &|i| a[i] * b[i] + c[i]),
        count(4, &|i| b[i].ln())
    );
    assert_eq!((div, unfused, sqrt, mixed), (0, 0, 0, 0));
}

#[test]
fn adaptive_search_matches_cpu() {
    let Some(ctx) = context() else { return };
    let env: Arc<dyn BatchEnv> = Arc::from(env::make("cartpole-norm").unwrap());
    for baseline in [
        grove::search::Baseline::AllHistory,
        grove::search::Baseline::Exponential { rate: 0.3 },
        grove::search::Baseline::Window { k: 3 },
    ] {
        let cfg = SearchConfig {
            simulations: Simulations::Adaptive {
                n_base: 12,
                n_min: 6,
                n_max: 24,
                baseline,
            },
            ..SearchConfig::preset("thesis").unwrap()
        };
        let b = 64;
        // Fresh roots all over the state box every decision: some trees meet failures, so the
        // variances differ between trees and decisions.
        let ranges = &gpu_envs()[0].1;
        let roots = |d: u64| -> Vec<f32> {
            (0..b * 4)
                .map(|i| {
                    let (lo, hi) = ranges[i % 4];
                    uniform(9 + d, (i / 4) as u64, (i % 4) as u64, lo, hi)
                })
                .collect()
        };
        let keys: Vec<u64> = (0..b as u64).collect();
        let mut extended = 0;
        for ctx in layouts(&ctx) {
            let layout = ctx.forest_layout;
            let [mut cpu, mut gpu] =
                on_both(&ctx, &env, || Box::new(UniformEvaluator), &cfg, &keys);
            for d in 0..4 {
                let c = cpu.plan(&roots(d)).unwrap().clone();
                let g = gpu.plan(&roots(d)).unwrap().clone();
                assert_eq!(c.visits, g.visits, "{baseline:?} {layout:?} decision {d}");
                assert_eq!(c.n_adt, g.n_adt, "{baseline:?} {layout:?} decision {d}");
                assert_eq!(c.simulations, g.simulations);
                for t in 0..b {
                    let close = |x: f32, y: f32| (x - y).abs() <= 1e-5 * x.max(1.0);
                    assert!(close(c.variance[t], g.variance[t]));
                    assert!(close(c.baseline[t], g.baseline[t]));
                }
                extended += c.n_adt.iter().filter(|&&x| x > 0).count();
            }
        }
        eprintln!("{baseline:?}: {extended} tree-decisions got n_adt > 0");
        assert!(extended > 0, "the test should exercise n_adt");
    }
}

#[test]
fn mlp_search_matches_cpu_at_b256() {
    let Some(ctx) = context() else { return };
    let env: Arc<dyn BatchEnv> = Arc::from(env::make("cartpole").unwrap());
    let shape = MlpShape {
        obs: 4,
        hidden: 64,
        actions: 2,
        activation: Activation::Elu,
    };
    let mlp = Mlp::new(shape, 21).unwrap();
    let b = 256;
    let cfg = SearchConfig {
        simulations: Simulations::Fixed { n: 32 },
        ..SearchConfig::preset("thesis").unwrap()
    };
    let mut roots = vec![0.0; b * 4];
    env.reset(4, &mut roots).unwrap();
    let keys: Vec<u64> = (0..b as u64).collect();
    // Every MLP kernel, each wave's passes fused (simulate.wgsl wave_step, wave_step_heads) and,
    // profiled, one dispatch per phase; both forest layouts.
    let cases = [
        (ForestLayout::Rows, MlpKernel::Tiled, false),
        (ForestLayout::Blocked, MlpKernel::Tiled, false),
        (ForestLayout::Rows, MlpKernel::Tiled, true),
        (ForestLayout::Blocked, MlpKernel::Rows, false),
        (ForestLayout::Rows, MlpKernel::Lanes, false),
        (ForestLayout::Blocked, MlpKernel::Lanes, true),
        (ForestLayout::Rows, MlpKernel::PerTree, false),
        (ForestLayout::Blocked, MlpKernel::PerTree, true),
    ];
    for (layout, kernel, profiled) in cases {
        if !kernels(&ctx).contains(&kernel) {
            continue;
        }
        let ctx = Arc::new(ctx.with_choices(layout, kernel));
        let [mut cpu, mut gpu] = on_both(&ctx, &env, || Box::new(mlp.clone()), &cfg, &keys);
        gpu.set_profiling(profiled);
        let c = cpu.plan(&roots).unwrap().clone();
        let g = gpu.plan(&roots).unwrap().clone();
        let (same, worst) = mlp_agreement(&c, &g, 2);
        eprintln!(
            "MLP search ({layout:?}, {kernel:?}, profiled {profiled}): {same} of {b} trees with identical root visits, max |root value difference| {worst:e}"
        );
        assert!(same * 100 >= 99 * b, "{same} of {b}");
        assert!(worst <= 1e-3, "{worst}");
    }
}

/// The MLP search on a growing forest (capacity 0: it starts at 2 (n + 1) and grows when kept
/// subtrees need more): the device rebuilds its buffers and keeps its compiled pipelines (on a
/// software adapter the lanes kernel's), and every decision still matches the CPU.
#[test]
fn an_mlp_search_on_a_growing_forest_matches_cpu() {
    let Some(ctx) = context() else { return };
    let env: Arc<dyn BatchEnv> = Arc::from(env::make("cartpole").unwrap());
    let shape = MlpShape {
        obs: 4,
        hidden: 64,
        actions: 2,
        activation: Activation::Elu,
    };
    let mlp = Mlp::new(shape, 3).unwrap();
    let cfg = SearchConfig {
        simulations: Simulations::Fixed { n: 16 },
        // A small c concentrates the search, so the kept subtrees are large.
        c: grove::search::CSchedule::constant(0.05),
        ..SearchConfig::preset("thesis").unwrap()
    };
    let b = 64;
    let mut roots = vec![0.0; b * 4];
    env.reset(6, &mut roots).unwrap();
    let keys: Vec<u64> = (0..b as u64).collect();
    let [mut cpu, mut gpu] = on_both(&ctx, &env, || Box::new(mlp.clone()), &cfg, &keys);
    eprintln!("growing MLP forest: {:?}", gpu.executor());
    cpu.set_roots(&roots).unwrap();
    gpu.set_roots(&roots).unwrap();
    let start = gpu.shape().capacity;
    for d in 0..6 {
        let c = cpu.search().unwrap().clone();
        let g = gpu.search().unwrap().clone();
        let (same, worst) = mlp_agreement(&c, &g, 2);
        assert!(
            same * 100 >= 99 * b,
            "decision {d}: {same} of {b} trees agree"
        );
        assert!(worst <= 1e-3, "decision {d}: root values differ by {worst}");
        cpu.advance(&c.action).unwrap();
        gpu.advance(&c.action).unwrap();
        assert_eq!(cpu.shape(), gpu.shape(), "decision {d}: shape");
    }
    let end = gpu.shape().capacity;
    assert!(end > start, "the forest never grew ({start} nodes)");
}

/// The MLP search (its passes and the fused wave step, `simulate.wgsl` wave_step_heads) at batch
/// sizes on both sides of the workgroup (64), tile (64) and block (32) edges, with A = 2, 3 and
/// 9, on both forest layouts, two decisions with tree reuse.
#[test]
fn mlp_search_matches_cpu_at_edge_batch_sizes() {
    let Some(ctx) = context() else { return };
    for (name, b, hidden) in [
        ("cartpole", 1, 33),
        ("acrobot", 63, 100),
        ("racecar", 65, 33),
        ("cartpole", 300, 100),
        ("acrobot", 4097, 33),
    ] {
        let env: Arc<dyn BatchEnv> = Arc::from(env::make(name).unwrap());
        let (a, s) = (env.num_actions(), env.state_size());
        let shape = MlpShape {
            obs: env.obs_size(),
            hidden,
            actions: a,
            activation: Activation::Elu,
        };
        let mlp = Mlp::new(shape, b as u64).unwrap();
        let cfg = SearchConfig {
            simulations: Simulations::Fixed { n: 8 },
            ..SearchConfig::preset("thesis").unwrap()
        };
        let mut roots = vec![0.0; b * s];
        env.reset(5, &mut roots).unwrap();
        let keys: Vec<u64> = (0..b as u64).collect();
        for ctx in layouts(&ctx) {
            let layout = ctx.forest_layout;
            let [mut cpu, mut gpu] = on_both(&ctx, &env, || Box::new(mlp.clone()), &cfg, &keys);
            cpu.set_roots(&roots).unwrap();
            gpu.set_roots(&roots).unwrap();
            for d in 0..2 {
                let c = cpu.search().unwrap().clone();
                let g = gpu.search().unwrap().clone();
                let what = format!("{name} B {b} h {hidden} {layout:?} decision {d}");
                let (same, worst) = mlp_agreement(&c, &g, a);
                assert!(same * 100 >= 99 * b, "{what}: {same} of {b} trees agree");
                assert!(worst <= 1e-3, "{what}: root values differ by {worst}");
                assert!(g.root_value.iter().all(|v| v.is_finite()), "{what}");
                cpu.advance(&c.action).unwrap();
                gpu.advance(&c.action).unwrap();
            }
        }
    }
}

/// The Gumbel search on both executors: the host draws the noise for both, the device computes
/// completed Q, sigma and the improved policy's weights with `shaders/gumbel.wgsl`'s exp and ln
/// (Cephes in plain IEEE arithmetic, like `search::gumbel`), so the visit counts are the CPU's
/// exactly, decision after decision with tree reuse, on 2, 3 and 9 actions.
#[test]
fn gumbel_search_matches_cpu() {
    for name in ["cartpole", "acrobot", "racecar", "mountaincar"] {
        compare_uniform_with(name, "gumbel", 64, 32, 3, |cfg| cfg.seed = 7);
    }
    // Without noise every tie goes to the lowest action on both; few simulations (n < m) too.
    compare_uniform_with("racecar", "gumbel", 63, 5, 2, |cfg| {
        cfg.gumbel.noise_scale = 0.0;
    });
    compare_uniform_with("acrobot", "gumbel", 65, 2, 3, |cfg| {
        cfg.gumbel.max_considered = 2;
        cfg.seed = 3;
    });
}

/// Gumbel with adaptive n_MCTS (4-1): the second Sequential Halving phase begins on the device
/// (`backup.wgsl` end_of_phase) where the CPU begins it (`search::end_of_phase`).
#[test]
fn gumbel_adaptive_search_matches_cpu() {
    compare_uniform_with("cartpole-norm", "gumbel", 64, 12, 4, |cfg| {
        cfg.simulations = Simulations::Adaptive {
            n_base: 12,
            n_min: 6,
            n_max: 24,
            baseline: grove::search::Baseline::Exponential { rate: 0.5 },
        };
        cfg.seed = 2;
    });
}

/// `shaders/gumbel.wgsl`'s exp and ln give `search::gumbel::exp` and `ln` bit for bit on this
/// adapter (the software adapter does not fuse; a hardware one may differ by an ulp, reported).
#[test]
fn gumbel_exp_and_ln_match_the_host_bit_for_bit() {
    let Some(ctx) = context() else { return };
    use grove::backend::gpu::layout::{binding_of, wgsl_prelude};
    use grove::backend::gpu::pipelines::{COMMON_WGSL, GUMBEL_WGSL};
    let src = format!(
        "{}\n{COMMON_WGSL}\n{GUMBEL_WGSL}\n{}",
        wgsl_prelude(ctx.forest_layout),
        r#"
@compute @workgroup_size(64)
fn probe(@builtin(global_invocation_id) id: vec3<u32>) {
    let n = arrayLength(&weights) / 2u;
    let i = id.x;
    if i >= n { return; }
    out[i] = gumbel_exp(weights[i]);
    out[n + i] = gumbel_ln(weights[n + i]);
}
"#
    );
    let n = 1 << 15;
    let mut input = vec![0f32; 2 * n];
    for i in 0..n {
        let u = i as f32 / n as f32;
        input[i] = -90.0 + 100.0 * u; // exp: both clamps and the range used (sigma - max <= 0)
        input[n + i] = f32::MIN_POSITIVE * (1.0 + 1e4 * u).powi(9) * 1e2; // ln: 1e-36 to 1
    }
    input[n] = 0.0;
    let pipe = probe_pipeline(&ctx, "gumbel probe", &src, "probe");
    let (inp, out) = (
        ctx.storage("in", &input),
        ctx.storage("out", &vec![0f32; 2 * n]),
    );
    // `weights` (the input, read-only) and `out` are the probe's only bindings, each in its group.
    let mut enc = ctx.device.create_command_encoder(&Default::default());
    {
        let mut pass = enc.begin_compute_pass(&Default::default());
        pass.set_pipeline(&pipe);
        for (name, buf) in [("weights", &inp), ("out", &out)] {
            let (group, binding) = binding_of(name).unwrap();
            let bg = ctx.device.create_bind_group(&wgpu::BindGroupDescriptor {
                label: None,
                layout: &pipe.get_bind_group_layout(group),
                entries: &[wgpu::BindGroupEntry {
                    binding,
                    resource: buf.as_entire_binding(),
                }],
            });
            pass.set_bind_group(group, &bg, &[]);
        }
        pass.dispatch_workgroups((n as u32).div_ceil(64), 1, 1);
    }
    let data = ctx.submit_and_read(enc, &[&out]).unwrap();
    let o: &[f32] = bytemuck::cast_slice(&data[0]);
    use grove::search::gumbel::{exp, ln};
    let exp_off = (0..n)
        .filter(|&i| o[i].to_bits() != exp(input[i]).to_bits())
        .count();
    let ln_off = (0..n)
        .filter(|&i| o[n + i].to_bits() != ln(input[n + i]).to_bits())
        .count();
    for i in (0..n)
        .filter(|&i| o[i].to_bits() != exp(input[i]).to_bits())
        .take(5)
    {
        eprintln!(
            "exp({:e}): device {:e}, host {:e}",
            input[i],
            o[i],
            exp(input[i])
        );
    }
    eprintln!(
        "gumbel exp: {exp_off} of {n} differ; ln: {ln_off} of {n} differ ({})",
        ctx.adapter.name
    );
    if ctx.adapter.software {
        assert_eq!((exp_off, ln_off), (0, 0));
    } else {
        assert!(exp_off + ln_off <= 2 * n / 100, "more than 1% differ");
    }
}

/// Per-tree budgets on the GPU executor: the passes run for the largest budget and each tree stops
/// at its own, as on the CPU.
#[test]
fn per_tree_budgets_match_cpu() {
    let Some(ctx) = context() else { return };
    let env: Arc<dyn BatchEnv> = Arc::from(env::make("acrobot").unwrap());
    for preset in ["thesis", "gumbel"] {
        let cfg = SearchConfig {
            simulations: Simulations::Fixed { n: 8 },
            ..SearchConfig::preset(preset).unwrap()
        };
        let b = 65;
        let mut roots = vec![0.0; b * env.state_size()];
        env.reset(2, &mut roots).unwrap();
        let keys: Vec<u64> = (0..b as u64).collect();
        let budgets: Vec<u32> = (0..b as u32).map(|t| t % 5 * 7).collect();
        for ctx in layouts(&ctx) {
            let layout = ctx.forest_layout;
            let [mut cpu, mut gpu] =
                on_both(&ctx, &env, || Box::new(UniformEvaluator), &cfg, &keys);
            cpu.set_budgets(&budgets).unwrap();
            gpu.set_budgets(&budgets).unwrap();
            for d in 0..2 {
                let c = cpu.plan(&roots).unwrap().clone();
                let g = gpu.plan(&roots).unwrap().clone();
                assert_eq!(
                    c.simulations, g.simulations,
                    "{preset} {layout:?} decision {d}"
                );
                assert_eq!(c.visits, g.visits, "{preset} {layout:?} decision {d}");
                assert_eq!(c.simulations[1], 7);
                assert_eq!(c.simulations[0], 8);
            }
        }
    }
}

/// The cause of the per-tree MLP kernel's wrong values at h = 256 on llvmpipe (and of that kernel
/// looped over a whole search): llvmpipe ends every loop of an invocation once it has run
/// `limits::SOFTWARE_LOOP_LIMIT` = 65535 loop iterations in all, silently. Here h outputs of
/// h-long dot products (h + h (h + 1) iterations): on a software adapter the first
/// (65535 - h) / (h + 1) outputs are right, the one after is cut short and the rest are never
/// written (NaN stays); on hardware all are right. Should a Mesa change the limit, this says so
/// and `limits` must follow.
#[test]
fn software_loop_limit_is_what_llvmpipe_does() {
    let Some(ctx) = context() else { return };
    let src = r#"
@group(0) @binding(0) var<storage, read> w: array<f32>;
@group(0) @binding(1) var<storage, read_write> o: array<f32>;
@compute @workgroup_size(1)
fn main() {
    let h = u32(w[0]);
    var z: array<f32, 512>;
    for (var j = 0u; j < h; j++) {
        z[j] = w[1u + j];
    }
    for (var j = 0u; j < h; j++) {
        var acc = 0.0;
        for (var i = 0u; i < h; i++) {
            acc += w[1u + h + j * h + i] * z[i];
        }
        o[j] = acc;
    }
}
"#;
    let pipe = probe_pipeline(&ctx, "loop limit probe", src, "main");
    for h in [200usize, 300] {
        let mut input = vec![h as f32];
        input.extend((0..h + h * h).map(|i| ((i * 7919) % 1000) as f32 / 1000.0 - 0.5));
        let (wb, ob) = (
            ctx.storage("w", &input),
            ctx.storage("o", &vec![f32::NAN; h]),
        );
        let bg = ctx.device.create_bind_group(&wgpu::BindGroupDescriptor {
            label: None,
            layout: &pipe.get_bind_group_layout(0),
            entries: &[
                wgpu::BindGroupEntry {
                    binding: 0,
                    resource: wb.as_entire_binding(),
                },
                wgpu::BindGroupEntry {
                    binding: 1,
                    resource: ob.as_entire_binding(),
                },
            ],
        });
        let mut enc = ctx.device.create_command_encoder(&Default::default());
        {
            let mut pass = enc.begin_compute_pass(&Default::default());
            pass.set_pipeline(&pipe);
            pass.set_bind_group(0, &bg, &[]);
            pass.dispatch_workgroups(1, 1, 1);
        }
        let data = ctx.submit_and_read(enc, &[&ob]).unwrap();
        let got: &[f32] = bytemuck::cast_slice(&data[0]);
        let right = (0..h)
            .take_while(|&j| {
                let want: f32 = (0..h)
                    .map(|i| input[1 + h + j * h + i] * input[1 + i])
                    .sum();
                (got[j] - want).abs() <= 1e-3
            })
            .count();
        let unwritten = got.iter().filter(|x| x.is_nan()).count();
        let limit = grove::backend::gpu::limits::SOFTWARE_LOOP_LIMIT as usize;
        let fits = h + h * (h + 1) <= limit;
        eprintln!("h {h}: {right} outputs right, {unwritten} never written");
        if fits || !ctx.adapter.software {
            assert_eq!((right, unwritten), (h, 0), "h {h}");
        } else {
            let complete = (limit - h) / (h + 1);
            assert_eq!(
                (right, unwritten),
                (complete, h - complete - 1),
                "h {h}: the software adapter's loop limit is no longer {limit}"
            );
        }
    }
}

/// On a software adapter the executor keeps every kernel inside the loop limit: a capacity past
/// `limits::max_capacity` is refused with an error naming the limit, and forests of exactly that
/// capacity, full after reuse (advance's loops right at the bound), match the CPU.
#[test]
fn forests_at_the_software_loop_limit_match_the_cpu_and_larger_ones_are_refused() {
    let Some(ctx) = context() else { return };
    if !ctx.adapter.software {
        return;
    }
    use grove::backend::gpu::limits::{LoopShape, max_capacity};
    let env: Arc<dyn BatchEnv> = Arc::from(env::make("mountaincar").unwrap());
    let base = SearchConfig::preset("thesis").unwrap();
    let most = max_capacity(&LoopShape {
        a: env.num_actions() as u64,
        s: env.state_size() as u64,
        o: env.obs_size() as u64,
        k: 0,
        max_depth: base.max_depth as u64,
        heads: 0,
    });
    let cfg = SearchConfig {
        capacity: most as u32 + 1,
        ..base.clone()
    };
    let err = GpuExecutor::new(ctx.clone(), env.clone(), &UniformEvaluator, cfg, 4)
        .err()
        .expect("a capacity past the limit is refused")
        .to_string();
    assert!(
        err.contains("65535") && err.contains(&most.to_string()),
        "{err}"
    );
    // n = most - 1 in trees of `most` nodes (7252 for MountainCar): every search fills its trees (MountainCar does not
    // terminate early), and every advance walks all of them. (With the limit lifted, the same
    // test at 12000 nodes per tree diverged from the CPU after the first advance: reroot's
    // loops, about 7 iterations per node here, had been cut off.)
    eprintln!(
        "mountaincar on {}: at most {most} nodes per tree",
        ctx.adapter.name
    );
    let n = most as u32 - 1;
    let (trimmed, capacity) = compare_uniform_with("mountaincar", "thesis", 4, n, 3, |c| {
        c.capacity = most as u32;
    });
    eprintln!("{trimmed} kept nodes trimmed");
    assert_eq!(capacity, most);
    assert!(trimmed > 0, "the kept subtrees never filled the trees");
}

/// Masks and two-player discounts on the device: tic-tac-toe (its WGSL twin) searched by every
/// formula on both executors from positions of random play, over three decisions with tree reuse
/// (kept subtrees keep their ILLEGAL edges), with the same rule as every other parity test.
#[test]
fn two_player_masked_search_matches_cpu() {
    use grove::env::tictactoe::{self, TicTacToe};
    let Some(ctx) = context() else {
        return;
    };
    let env: Arc<dyn BatchEnv> = Arc::new(TicTacToe);
    let b = 96;
    // Positions after 0 to 5 random legal moves (a seeded walk), none finished.
    let mut roots = Vec::new();
    for t in 0..b as u64 {
        let mut s = tictactoe::state(0, 0, 1.0);
        for ply in 0..(t % 6) {
            let mut legal = [false; 9];
            env.legal_actions(&s, &mut legal).unwrap();
            let moves: Vec<u32> = (0..9).filter(|&k| legal[k as usize]).collect();
            let a = moves[(grove::rng::mix64(t * 31 + ply) % moves.len() as u64) as usize];
            let (next, _, done) = tictactoe::step_one(&s, a);
            if done {
                break;
            }
            s = next;
        }
        roots.extend(s);
    }
    let rule = Parity::of(&ctx);
    for preset in ["original", "grove", "uct", "gumbel", "muzero"] {
        let cfg = SearchConfig {
            simulations: Simulations::Fixed { n: 40 },
            ..SearchConfig::preset(preset).unwrap()
        };
        let keys: Vec<u64> = (0..b as u64).collect();
        let [mut cpu, mut gpu] = on_both(&ctx, &env, || Box::new(UniformEvaluator), &cfg, &keys);
        cpu.set_roots(&roots).unwrap();
        gpu.set_roots(&roots).unwrap();
        for d in 0..3 {
            let c = cpu.search().unwrap().clone();
            let g = gpu.search().unwrap().clone();
            let differ = (0..b)
                .filter(|&t| c.visits[t * 9..(t + 1) * 9] != g.visits[t * 9..(t + 1) * 9])
                .count();
            rule.check_trees(differ, b, || format!("tic-tac-toe {preset} decision {d}"));
            let f = gpu.forest().unwrap();
            assert!(
                f.child().contains(&grove::forest::ILLEGAL),
                "{preset}: the device marks illegal edges"
            );
            let actions = c.action.clone();
            let (tc, tg) = (
                cpu.advance(&actions).unwrap().clone(),
                gpu.advance(&actions).unwrap().clone(),
            );
            assert_eq!(tc.rewards, tg.rewards);
            assert_eq!(tc.terminated, tg.terminated);
            assert_eq!(tc.next_states, tg.next_states);
            for t in (0..b).filter(|&t| tc.terminated[t]) {
                let start = tictactoe::state(0, 0, 1.0);
                cpu.reset_tree(t, &start).unwrap();
                gpu.reset_tree(t, &start).unwrap();
            }
        }
    }
}

/// mctx's PUCT (the `muzero` preset: visit-dependent c, Q normalized by the parent and its
/// siblings, Dirichlet root noise) on the device against the CPU.
#[test]
fn muzero_preset_matches_cpu() {
    compare_uniform("cartpole", "muzero", 64, 32, 3);
    compare_uniform("acrobot", "muzero", 64, 24, 2);
}

/// A model's planner on the CPU and on the device (`Planner::for_model_on`), the model made by
/// `model` for each.
fn model_on_both(
    ctx: &Arc<GpuContext>,
    model: impl Fn() -> Box<dyn grove::model::Model>,
    cfg: &SearchConfig,
    b: usize,
) -> [Planner; 2] {
    [Backend::Cpu, Backend::Device(ctx.clone())].map(|backend| {
        Planner::for_model_on(backend, model(), cfg.clone(), (0..b as u64).collect(), 1).unwrap()
    })
}

/// The cross-check's cases in `dir` (relative to the crate; at least `least`): each file's path,
/// its JSON and its roots' states.
fn mctx_cases(dir: &str, least: usize) -> Vec<(std::path::PathBuf, serde_json::Value, Vec<f32>)> {
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join(dir);
    let mut files: Vec<_> = std::fs::read_dir(&dir)
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.extension().is_some_and(|x| x == "json"))
        .collect();
    files.sort();
    assert!(
        files.len() >= least,
        "the mctx cases are in {}",
        dir.display()
    );
    files
        .into_iter()
        .map(|path| {
            let case: serde_json::Value =
                serde_json::from_str(&std::fs::read_to_string(&path).unwrap()).unwrap();
            let roots = case["roots"]
                .as_array()
                .unwrap()
                .iter()
                .map(|r| r.as_f64().unwrap() as f32)
                .collect();
            (path, case, roots)
        })
        .collect()
}

/// Asserts the two searches agree: root visits per tree within the parity rule, and where they
/// are identical the root values within its tolerance and the same action.
fn check_results(rule: &Parity, c: &Results, g: &Results, what: &str) {
    let a = c.actions;
    let same: Vec<usize> = (0..c.trees)
        .filter(|&t| c.visits[t * a..(t + 1) * a] == g.visits[t * a..(t + 1) * a])
        .collect();
    rule.check_trees(c.trees - same.len(), c.trees, || what.to_string());
    for &t in &same {
        assert_eq!(c.action[t], g.action[t], "{what}: tree {t}'s action");
        let (x, y) = (c.root_value[t], g.root_value[t]);
        assert!(
            (x - y).abs() <= rule.root_value * x.abs().max(1.0),
            "{what}: tree {t}'s root value {x} (CPU) against {y} (GPU)"
        );
    }
}

/// A model on the host with the trees on the device (`GpuExecutor::for_model`) against the CPU
/// executor, on the hashed MDPs of the mctx cross-check (tests/data/mctx: single-player,
/// two-player with discount -1, and masked at every node and at the roots through plan_legal),
/// with the `muzero` preset and Gumbel.
#[test]
fn table_models_search_on_the_device_as_on_the_cpu() {
    use grove::model::TableModel;
    let Some(ctx) = context() else {
        return;
    };
    let rule = Parity::of(&ctx);
    for (path, case, roots) in mctx_cases("tests/data/mctx", 6) {
        let table: TableModel = serde_json::from_value(case["table"].clone()).unwrap();
        let legal: Option<Vec<bool>> = serde_json::from_value(case["legal"].clone()).unwrap();
        let b = roots.len();
        for preset in ["muzero", "gumbel", "uct"] {
            let cfg = SearchConfig {
                simulations: Simulations::Fixed { n: 24 },
                max_depth: 25,
                tree_reuse: false,
                gamma: 1.0,
                root_noise: None,
                ..SearchConfig::preset(preset).unwrap()
            };
            let [mut cpu, mut gpu] = model_on_both(&ctx, || Box::new(table.clone()), &cfg, b);
            let (c, g) = match &legal {
                Some(l) => (
                    cpu.plan_legal(&roots, l).unwrap().clone(),
                    gpu.plan_legal(&roots, l).unwrap().clone(),
                ),
                None => (
                    cpu.plan(&roots).unwrap().clone(),
                    gpu.plan(&roots).unwrap().clone(),
                ),
            };
            let what = format!("{} {preset}", path.display());
            check_results(&rule, &c, &g, &what);
            if let Some(l) = &legal {
                let a = c.actions;
                for t in 0..b {
                    assert!(l[t * a + g.action[t] as usize], "{what}: legal action");
                }
            }
        }
    }
}

/// Chance nodes on the device against the CPU: the hashed stochastic MDPs of the mctx
/// cross-check (tests/data/mctx/stochastic) under the `muzero` preset with Stochastic MuZero's
/// outcome rule, with expectimax and with mean backups; the GPU refuses sampled outcomes.
#[test]
fn chance_nodes_search_on_the_device_as_on_the_cpu() {
    use grove::model::TableChanceModel;
    use grove::search::config::{ChanceBackup, ChanceConfig, ChanceSelect};
    let Some(ctx) = context() else {
        return;
    };
    let rule = Parity::of(&ctx);
    for (path, case, roots) in mctx_cases("tests/data/mctx/stochastic", 3) {
        let table: TableChanceModel = serde_json::from_value(case["table"].clone()).unwrap();
        let b = roots.len();
        for backup in [ChanceBackup::Expectimax, ChanceBackup::Mean] {
            let cfg = SearchConfig {
                simulations: Simulations::Fixed { n: 24 },
                max_depth: 50,
                tree_reuse: false,
                gamma: 0.97,
                root_noise: None,
                chance: ChanceConfig {
                    select: ChanceSelect::Lagging,
                    backup,
                },
                ..SearchConfig::preset("muzero").unwrap()
            };
            let [mut cpu, mut gpu] = [Backend::Cpu, Backend::Device(ctx.clone())].map(|backend| {
                Planner::for_stochastic_on(
                    backend,
                    Box::new(table.clone()),
                    cfg.clone(),
                    (0..b as u64).collect(),
                    1,
                )
                .unwrap()
            });
            let c = cpu.plan(&roots).unwrap().clone();
            let g = gpu.plan(&roots).unwrap().clone();
            let what = format!("{} {backup:?}", path.display());
            check_results(&rule, &c, &g, &what);
            for t in 0..b {
                for k in 0..c.actions {
                    let (x, y) = (c.q[t * c.actions + k], g.q[t * c.actions + k]);
                    assert!(
                        (x - y).abs() <= 1e-5 * x.abs().max(1.0),
                        "{what}: tree {t} Q({k}) {x} vs {y}"
                    );
                }
            }
        }
        let sample = SearchConfig {
            chance: ChanceConfig {
                select: ChanceSelect::Sample,
                backup: ChanceBackup::Expectimax,
            },
            ..SearchConfig::preset("muzero").unwrap()
        };
        let err = Planner::for_stochastic_on(
            Backend::Device(ctx.clone()),
            Box::new(table.clone()),
            sample,
            vec![0],
            1,
        )
        .err()
        .expect("refused")
        .to_string();
        assert!(err.contains("sampled outcomes"), "{err}");
    }
}

/// A model with legal-action masks at every node (a hashed two-player table whose states each
/// forbid some actions) on the device against the CPU, for every tree policy.
#[test]
fn a_model_masked_at_every_node_searches_on_the_device_as_on_the_cpu() {
    use grove::model::TableModel;
    let Some(ctx) = context() else {
        return;
    };
    let rule = Parity::of(&ctx);
    let (k, a) = (12usize, 4usize);
    let h = |i: usize, salt: u64| grove::rng::mix64(i as u64 * 131 + salt);
    let table = TableModel {
        actions: a,
        next: (0..k * a).map(|i| (h(i, 1) % k as u64) as u32).collect(),
        reward: (0..k * a)
            .map(|i| (h(i, 2) % 200) as f32 / 100.0 - 1.0)
            .collect(),
        discount: (0..k * a)
            .map(|i| if h(i, 3) % 7 == 0 { 0.0 } else { -1.0 })
            .collect(),
        logits: (0..k * a).map(|i| (h(i, 4) % 100) as f32 / 40.0).collect(),
        value: (0..k)
            .map(|i| (h(i, 5) % 200) as f32 / 100.0 - 1.0)
            .collect(),
        // Action (state mod A) is illegal in every state; the others are legal.
        legal: (0..k * a).map(|i| i % a != (i / a) % a).collect(),
    };
    let b = 48;
    let roots: Vec<f32> = (0..b).map(|t| (t % k) as f32).collect();
    for preset in ["muzero", "gumbel", "uct", "grove"] {
        let cfg = SearchConfig {
            simulations: Simulations::Fixed { n: 32 },
            tree_reuse: false,
            root_noise: None,
            ..SearchConfig::preset(preset).unwrap()
        };
        let [mut cpu, mut gpu] = model_on_both(&ctx, || Box::new(table.clone()), &cfg, b);
        let c = cpu.plan(&roots).unwrap().clone();
        let g = gpu.plan(&roots).unwrap().clone();
        check_results(&rule, &c, &g, &format!("masked table {preset}"));
        let f = gpu.forest().unwrap();
        let n = f.shape().capacity;
        for t in 0..b {
            assert_eq!(
                g.visits[t * a + t % k % a],
                0,
                "{preset}: tree {t} visited its root's illegal action"
            );
            // Every expanded node's illegal edge is marked and never visited.
            for node in 0..f.next_free()[t] as usize {
                let s = f.state()[t * n + node] as usize; // S = 1: the state index
                let e = (t * n + node) * a + s % a;
                if f.node_visits()[t * n + node] > 0 && f.terminal()[t * n + node] == 0 {
                    assert_eq!(
                        f.child()[e],
                        grove::forest::ILLEGAL,
                        "{preset}: tree {t} node {node}"
                    );
                    assert_eq!(f.edge_visits()[e], 0);
                }
            }
        }
    }
}

/// The candle MuZero model (representation, dynamics, prediction) searched with the trees on the
/// device and the model on the host, against the CPU executor, over three decisions from new
/// roots, with a root mask on the last.
#[test]
fn a_learned_model_searches_on_the_device_as_on_the_cpu() {
    use grove::model::muzero::{MuZeroModel, MuZeroShape};
    let Some(ctx) = context() else {
        return;
    };
    let rule = Parity::of(&ctx);
    // E = 16 > S_MAX: the device only copies a model's states.
    let shape = MuZeroShape {
        obs: 4,
        embedding: 16,
        hidden: 32,
        actions: 3,
        discount: 1.0,
    };
    let b = 48;
    let cfg = SearchConfig {
        simulations: Simulations::Fixed { n: 16 },
        ..SearchConfig::preset("muzero").unwrap()
    };
    let [mut cpu, mut gpu] = model_on_both(
        &ctx,
        || Box::new(MuZeroModel::new(shape, 7).unwrap()),
        &cfg,
        b,
    );
    let model = MuZeroModel::new(shape, 7).unwrap();
    for d in 0..3u64 {
        let obs: Vec<f32> = (0..b * 4)
            .map(|i| uniform(d, i as u64, 0, -1.0, 1.0))
            .collect();
        let roots = model.represent(&obs).unwrap();
        let (c, g) = if d < 2 {
            (
                cpu.plan(&roots).unwrap().clone(),
                gpu.plan(&roots).unwrap().clone(),
            )
        } else {
            let legal: Vec<bool> = (0..b * 3).map(|i| i % 3 != (i / 3) % 3).collect();
            let r = (
                cpu.plan_legal(&roots, &legal).unwrap().clone(),
                gpu.plan_legal(&roots, &legal).unwrap().clone(),
            );
            for t in 0..b {
                assert!(legal[t * 3 + r.1.action[t] as usize]);
                assert_eq!(
                    r.1.visits[t * 3 + t % 3],
                    0,
                    "no visit to the masked action"
                );
            }
            r
        };
        check_results(&rule, &c, &g, &format!("muzero model decision {d}"));
    }
    let e = gpu.advance(&vec![0; b]).unwrap_err().to_string();
    assert!(e.contains("no environment"), "{e}");
}

/// Root masks (plan_legal) over an environment's own masks on the device, against the CPU:
/// tic-tac-toe from the empty board with a different allowed subset per tree, and CartPole with
/// one action forbidden in half the trees.
#[test]
fn root_masks_match_cpu() {
    use grove::env::tictactoe::{self, TicTacToe};
    let Some(ctx) = context() else {
        return;
    };
    let rule = Parity::of(&ctx);
    let b = 64;
    let cases: [(Arc<dyn BatchEnv>, Vec<f32>); 2] = [
        (
            Arc::new(TicTacToe),
            (0..b).flat_map(|_| tictactoe::state(0, 0, 1.0)).collect(),
        ),
        (
            Arc::from(env::make("cartpole").unwrap()),
            (0..b * 4)
                .map(|i| uniform(3, i as u64, 0, -0.05, 0.05))
                .collect(),
        ),
    ];
    for (env, roots) in cases {
        let a = env.num_actions();
        let legal: Vec<bool> = (0..b * a)
            .map(|i| {
                let (t, k) = (i / a, i % a);
                k == t % a || !grove::rng::mix64((t * 131 + k) as u64).is_multiple_of(3)
            })
            .collect();
        for preset in ["grove", "gumbel", "muzero"] {
            let cfg = SearchConfig {
                simulations: Simulations::Fixed { n: 32 },
                ..SearchConfig::preset(preset).unwrap()
            };
            let keys: Vec<u64> = (0..b as u64).collect();
            let [mut cpu, mut gpu] =
                on_both(&ctx, &env, || Box::new(UniformEvaluator), &cfg, &keys);
            let c = cpu.plan_legal(&roots, &legal).unwrap().clone();
            let g = gpu.plan_legal(&roots, &legal).unwrap().clone();
            let what = format!("{} {preset} root masks", env.name());
            check_results(&rule, &c, &g, &what);
            for t in 0..b {
                for k in (0..a).filter(|&k| !legal[t * a + k]) {
                    assert_eq!(
                        g.visits[t * a + k],
                        0,
                        "{what}: tree {t} visited action {k}"
                    );
                }
            }
            // A second search of the same roots keeps the mask.
            let c = cpu.search().unwrap().clone();
            let g = gpu.search().unwrap().clone();
            check_results(&rule, &c, &g, &format!("{what}, searched again"));
        }
    }
}

/// A model that returns NaN on the device's path is a clear error, and the planner plans again
/// after it.
#[test]
fn bad_model_outputs_on_the_device_are_refused() {
    use grove::model::TableModel;
    let Some(ctx) = context() else {
        return;
    };
    let good = TableModel {
        actions: 2,
        next: vec![1, 1, 1, 1],
        reward: vec![0.0, 1.0, 0.0, 0.0],
        discount: vec![1.0, 1.0, 0.0, 0.0],
        logits: vec![0.0; 4],
        value: vec![0.0, 0.0],
        legal: vec![],
    };
    let bad = TableModel {
        value: vec![0.0, f32::NAN],
        ..good.clone()
    };
    let cfg = SearchConfig {
        simulations: Simulations::Fixed { n: 8 },
        ..SearchConfig::preset("muzero").unwrap()
    };
    let mut p = Planner::for_model_on(
        Backend::Device(ctx.clone()),
        Box::new(bad),
        cfg.clone(),
        vec![0, 1],
        1,
    )
    .unwrap();
    let e = p.plan(&[0.0, 0.0]).unwrap_err().to_string();
    assert!(e.contains("tree") && e.contains("simulation"), "{e}");
    let mut p =
        Planner::for_model_on(Backend::Device(ctx), Box::new(good), cfg, vec![0, 1], 1).unwrap();
    let r = p.plan(&[0.0, 0.0]).unwrap();
    assert_eq!(r.action[0], 1);
    let e = p.plan_legal(&[0.0, 0.0], &[false, false, true, true]);
    assert!(e.unwrap_err().to_string().contains("no legal action"));
    assert!(p.plan(&[0.0, 0.0]).is_ok(), "usable after an error");
}

/// Lost tic-tac-toe positions on the device (issue 37): Gumbel's interior choice (eq. 14, in
/// `gumbel.wgsl`) and the policy target with illegal edges whose completed value lies above every
/// legal Q, where a zero prior times an overflowing exp was NaN. The device searches as the CPU
/// does, and neither puts policy mass on an illegal action.
#[test]
fn lost_positions_search_the_same_on_both_and_keep_the_policy_legal() {
    use grove::env::tictactoe::TicTacToe;
    let Some(ctx) = context() else {
        return;
    };
    let env: Arc<dyn BatchEnv> = Arc::new(TicTacToe);
    // Every reachable position the mover has lost under perfect play (the independent solver).
    let (open, memo) = common::tictactoe::reachable();
    let roots: Vec<f32> = open
        .iter()
        .filter(|p| memo[p] == -1)
        .flat_map(|p| p.state())
        .collect();
    let b = roots.len() / 3;
    assert!(b > 100, "{b} roots");
    let rule = Parity::of(&ctx);
    let cfg = SearchConfig {
        simulations: Simulations::Fixed { n: 200 },
        ..SearchConfig::preset("gumbel").unwrap()
    };
    let keys: Vec<u64> = (0..b as u64).collect();
    let [mut cpu, mut gpu] = on_both(&ctx, &env, || Box::new(UniformEvaluator), &cfg, &keys);
    let c = cpu.plan(&roots).unwrap().clone();
    let g = gpu.plan(&roots).unwrap().clone();
    let differ = (0..b)
        .filter(|&t| c.visits[t * 9..(t + 1) * 9] != g.visits[t * 9..(t + 1) * 9])
        .count();
    rule.check_trees(differ, b, || "lost tic-tac-toe positions, gumbel".into());
    for r in [&c, &g] {
        for t in 0..b {
            let mut legal = [false; 9];
            env.legal_actions(&roots[t * 3..(t + 1) * 3], &mut legal)
                .unwrap();
            let row = &r.policy[t * 9..(t + 1) * 9];
            for (k, (&pi, &ok)) in row.iter().zip(&legal).enumerate() {
                assert!(pi.is_finite(), "tree {t}: {row:?}");
                if !ok {
                    assert_eq!(pi, 0.0, "tree {t} action {k}");
                }
            }
        }
    }
    // Eq. 14 in lost nodes below the root: from positions the mover wins, the winning move's
    // child (lost for its mover, with every legal reply visited and losing) takes hundreds of
    // visits. Every node's visits agree between the executors.
    let roots: Vec<f32> = open
        .iter()
        .filter(|p| memo[p] == 1 && p.moves().iter().all(|&k| !p.play(k).over()))
        .flat_map(|p| p.state())
        .collect();
    let b = roots.len() / 3;
    assert!(b > 50, "{b} winning roots");
    let cfg = SearchConfig {
        simulations: Simulations::Fixed { n: 800 },
        ..cfg
    };
    let keys: Vec<u64> = (0..b as u64).collect();
    let [mut cpu, mut gpu] = on_both(&ctx, &env, || Box::new(UniformEvaluator), &cfg, &keys);
    cpu.plan(&roots).unwrap();
    gpu.plan(&roots).unwrap();
    let (fc, fg) = (cpu.forest().unwrap(), gpu.forest().unwrap());
    let n = fc.shape().capacity;
    assert_eq!(n, fg.shape().capacity);
    let differ = (0..b)
        .filter(|&t| fc.node_visits()[t * n..(t + 1) * n] != fg.node_visits()[t * n..(t + 1) * n])
        .count();
    rule.check_trees(differ, b, || {
        "winning tic-tac-toe positions, gumbel, every node".into()
    });
}
