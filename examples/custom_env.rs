//! An environment of your own on both executors: `Slider`, a point mass in the plane pushed by a
//! unit force (none, +x, -x, +y, -y) towards a goal disc around the origin, written once in Rust
//! ([`BatchEnv`], with `glam` for the vector math) and once in WGSL
//! (`shaders/examples/slider.wgsl`, handed over by [`BatchEnv::wgsl`]). It plans 256 roots on
//! the CPU and, where wgpu finds an adapter, on the GPU, and says whether the two agree.
//!
//! `cargo run --release --example custom_env`; `tests/custom_env.rs` runs the same comparison.

use glam::Vec2;
use grove::backend::gpu::AdapterChoice;
use grove::env::WgslEnv;
use grove::eval::UniformEvaluator;
use grove::search::{SearchConfig, Simulations};
use grove::{Backend, BatchEnv, Planner, RewardVariant};
use std::sync::Arc;

/// Seconds per decision.
const DT: f32 = 0.1;
/// Squared radii of the goal disc and of the arena.
const GOAL2: f32 = 0.01;
const ARENA2: f32 = 9.0;

/// State `[x, y, vx, vy]` (S = O = 4), actions 0..5. Stateless, as every [`BatchEnv`] is.
pub struct Slider;

impl Slider {
    /// The force of action `a` (`[x, y]`, unit length or zero).
    fn force(a: u32) -> Vec2 {
        match a {
            1 => Vec2::X,
            2 => Vec2::NEG_X,
            3 => Vec2::Y,
            4 => Vec2::NEG_Y,
            _ => Vec2::ZERO,
        }
    }
}

impl BatchEnv for Slider {
    fn name(&self) -> &str {
        "slider"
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
    fn reward_variant(&self) -> RewardVariant {
        RewardVariant::Raw
    }

    fn wgsl(&self) -> Option<WgslEnv> {
        Some(WgslEnv::from_static(
            include_str!("../shaders/examples/slider.wgsl"),
            "slider",
        ))
    }

    /// At rest, uniformly in the square [-2, 2]^2 (stream b for state b).
    fn reset_unchecked(&self, seed: u64, states: &mut [f32]) {
        for (b, s) in states.chunks_exact_mut(4).enumerate() {
            let u = |k| grove::rng::uniform_in(seed, b as u64, k, -2.0, 2.0);
            s.copy_from_slice(&[u(0), u(1), 0.0, 0.0]);
        }
    }

    fn step_unchecked(
        &self,
        states: &[f32],
        actions: &[u32],
        next: &mut [f32],
        rewards: &mut [f32],
        terminated: &mut [bool],
    ) {
        for (b, (s, n)) in states
            .chunks_exact(4)
            .zip(next.chunks_exact_mut(4))
            .enumerate()
        {
            // v' = v + f dt, p' = p + v' dt, as the WGSL twin computes them.
            let v = Vec2::new(s[2], s[3]) + Self::force(actions[b]) * DT;
            let p = Vec2::new(s[0], s[1]) + v * DT;
            let d2 = p.length_squared();
            n.copy_from_slice(&[p.x, p.y, v.x, v.y]);
            // As the WGSL writes it (a range test would also end episodes on NaN).
            #[allow(clippy::manual_range_contains)]
            let outside = d2 < GOAL2 || d2 > ARENA2;
            terminated[b] = outside;
            rewards[b] = if d2 < GOAL2 { 1.0 } else { -0.01 };
        }
    }
}

/// What [`compare`] found: root visit counts `[B, A]` per decision, CPU and GPU.
pub struct Comparison {
    pub executor: String,
    pub cpu_visits: Vec<Vec<u32>>,
    pub gpu_visits: Vec<Vec<u32>>,
}

/// `decisions` searches of `trees` Slider roots on the CPU and on the GPU (adapter `adapter`),
/// each followed by the CPU's actions on both, with tree reuse; `Ok(None)` if no adapter is there.
pub fn compare(
    trees: usize,
    decisions: usize,
    adapter: AdapterChoice,
) -> grove::Result<Option<Comparison>> {
    let env: Arc<dyn BatchEnv> = Arc::new(Slider);
    let config = SearchConfig {
        simulations: Simulations::Fixed { n: 32 },
        ..SearchConfig::preset("thesis")?
    };
    let keys: Vec<u64> = (0..trees as u64).collect();
    let planner = |backend| {
        let eval = Box::new(UniformEvaluator);
        Planner::on(backend, env.clone(), eval, config.clone(), keys.clone(), 0)
    };
    let mut cpu = planner(Backend::Cpu)?;
    let mut gpu = match planner(Backend::Gpu { adapter }) {
        Ok(p) => p,
        Err(e) if e.to_string().contains("adapter") => return Ok(None),
        Err(e) => return Err(e),
    };
    let mut roots = vec![0.0; trees * env.state_size()];
    env.reset(7, &mut roots)?;
    cpu.set_roots(&roots)?;
    gpu.set_roots(&roots)?;
    let (mut cpu_visits, mut gpu_visits) = (Vec::new(), Vec::new());
    for _ in 0..decisions {
        let c = cpu.search()?.clone();
        gpu_visits.push(gpu.search()?.visits.clone());
        cpu_visits.push(c.visits.clone());
        let done = cpu.advance(&c.action)?.terminated.to_vec();
        gpu.advance(&c.action)?;
        // Ended episodes start again from fresh roots on both.
        let mut fresh = vec![0.0; env.state_size()];
        for (t, _) in done.iter().enumerate().filter(|(_, d)| **d) {
            env.reset(1000 + t as u64, &mut fresh)?;
            cpu.reset_tree(t, &fresh)?;
            gpu.reset_tree(t, &fresh)?;
        }
    }
    Ok(Some(Comparison {
        executor: gpu.backend_note().to_string(),
        cpu_visits,
        gpu_visits,
    }))
}

fn main() -> grove::Result<()> {
    let (trees, decisions) = (256, 10);
    match compare(trees, decisions, AdapterChoice::Auto)? {
        None => println!("no GPU adapter here: the CPU executor alone plans the slider"),
        Some(c) => {
            let same = c
                .cpu_visits
                .iter()
                .zip(&c.gpu_visits)
                .filter(|(x, y)| x == y)
                .count();
            println!(
                "{trees} slider trees, {decisions} decisions on the CPU and the {}: root visit counts identical in {same} of {decisions} decisions",
                c.executor
            );
        }
    }
    Ok(())
}
