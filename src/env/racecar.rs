//! Racecar: drive to a goal. A kinematic stand-in for the thesis's PyBullet MIT racecar.
//!
//! The thesis used `pybullet_envs`' `RacecarGymEnv` (the MIT RACECAR URDF driven by PyBullet's
//! rigid-body solver). PyBullet cannot run here (no Python physics engine, and none on the GPU), so
//! grove ships a stand-in with the same interface: the same 9 discrete actions, the same state (the
//! goal's position in the car's frame), a reward from the distance to the goal, and decisions of 50
//! physics steps of 0.01 s (PyBullet's `actionRepeat = 50`, `timeStep = 0.01`). Its numbers are not
//! PyBullet's (no tyre slip, suspension, motor dynamics or collisions), so returns are comparable
//! between grove runs, not with the thesis's racecar figures.
//!
//! **State** `[x (m), y (m)]`, S = O = 2: the goal in the car's frame, x forward and y to the left
//! (PyBullet's `ballPosInCar`). The car's own pose is not part of the state: everything the dynamics
//! need is relative.
//!
//! **Actions** (A = 9): `action = throttle_index * 3 + steer_index`, with throttle
//! (back, none, forward) = (-1, 0, +1) x [`MAX_SPEED`] and steering (left, none, right) =
//! (+[`MAX_STEER`], 0, -[`MAX_STEER`]), as PyBullet's discrete table `fwd x steerings` (grove fixes
//! the sign convention: steer index 0 turns left, counter-clockwise seen from above).
//!
//! **Model**: a kinematic bicycle with its reference point at the rear axle. The speed is set
//! directly by the throttle (PyBullet drives the wheels with a velocity target) and the yaw rate is
//! `v * tan(delta) / WHEELBASE`. Over one physics step of `DT` with v and delta held, the car moves
//! along the exact arc: heading change `dpsi = v tan(delta) DT / L`, displacement in the old frame
//! `(R sin dpsi, R (1 - cos dpsi))` with `R = L / tan(delta)` (a straight line `(v DT, 0)` when
//! delta = 0). The goal's coordinates then change by the exact rigid-body transform of that step:
//! translate by minus the displacement, rotate by `-dpsi`. A decision applies that step 50 times.
//!
//! **Constants** (MIT racecar / pybullet racecar): [`WHEELBASE`] 0.325 m; [`MAX_SPEED`] 1.0 m/s
//! (PyBullet's wheel target velocity, `speedMultiplier` 20 rad/s, times a wheel radius of about
//! 0.05 m); [`MAX_STEER`] 0.3 rad (the action's 0.6 times `steeringMultiplier` 0.5).
//!
//! **Episode**: 20 decisions ([`DEFAULT_LIMIT`]); the task never terminates otherwise. Reset puts the
//! goal at distance U(5, 7) m and bearing U(-pi, pi) from the car, like `RacecarGymEnv`'s ball
//! placement (`dist = 5 + 2 * random()`, a uniform angle).
//!
//! **Rewards**: raw: minus the Euclidean distance (m) from the car's reference point to the goal after
//! the decision (PyBullet: minus the closest-point distance between car and ball). Norm (grove's own,
//! the thesis gives none for this task): the raw reward divided by [`NORM_SCALE`] = 20 x 7 m (the
//! episode length times the largest initial distance), so an episode's return lies roughly in
//! [-1, 0].

use super::math::{fma, sin_cos};
use super::{BLOCK, BatchEnv, BlockKernel, EnvOptions, RewardVariant, step_blocks};
use crate::rng;

/// One line on the task and its source (`grove envs`).
pub const DESCRIPTION: &str = "Racecar to a goal: kinematic bicycle stand-in for the thesis's PyBullet \
     MIT racecar (9 actions, 20 decisions of 50 x 0.01 s)";
/// What the raw and normalized rewards are (`grove envs`).
pub const REWARDS: &str = "raw: minus the distance to the goal after each decision (m); \
     norm (grove's own): raw / (20 x 7 m), an episode's return roughly in [-1, 0]";

/// Distance between the front and rear axles (m), MIT racecar.
pub const WHEELBASE: f32 = 0.325;
/// Speed at full throttle (m/s): wheel target velocity 20 rad/s x wheel radius ~0.05 m.
pub const MAX_SPEED: f32 = 1.0;
/// Steering angle at full lock (rad): 0.6 x PyBullet's `steeringMultiplier` 0.5.
pub const MAX_STEER: f32 = 0.3;
/// Physics step (s), PyBullet's `timeStep`.
pub const DT: f32 = 0.01;
/// Physics steps per decision, PyBullet's `actionRepeat`.
pub const SUBSTEPS: usize = 50;
/// Default episode limit (decisions).
pub const DEFAULT_LIMIT: usize = 20;
/// Reset: the smallest goal distance (m); distance ~ U(GOAL_MIN_DIST, GOAL_MAX_DIST), bearing ~
/// U(-pi, pi).
pub const GOAL_MIN_DIST: f32 = 5.0;
/// Reset: the largest goal distance (m).
pub const GOAL_MAX_DIST: f32 = 7.0;
/// The norm variant divides the raw reward by this (m): 20 decisions x 7 m.
pub const NORM_SCALE: f32 = DEFAULT_LIMIT as f32 * GOAL_MAX_DIST;

/// The rigid-body transform of one physics step at full lock, full throttle (from f64).
#[derive(Clone, Copy, Debug)]
struct Substep {
    /// cos and sin of the heading change `K = MAX_SPEED tan(MAX_STEER) DT / WHEELBASE` (rad).
    cos_k: f32,
    sin_k: f32,
    /// `R sin K` and `R (1 - cos K)` (m), with the turning radius `R = WHEELBASE / tan(MAX_STEER)`.
    r_sin_k: f32,
    r_versin_k: f32,
    /// The straight-line step `MAX_SPEED * DT` (m).
    straight: f32,
}

impl Substep {
    fn new() -> Self {
        let (l, v, delta, dt) = (
            WHEELBASE as f64,
            MAX_SPEED as f64,
            MAX_STEER as f64,
            DT as f64,
        );
        let k = v * delta.tan() * dt / l;
        let r = l / delta.tan();
        Substep {
            cos_k: k.cos() as f32,
            sin_k: k.sin() as f32,
            r_sin_k: (r * k.sin()) as f32,
            // 1 - cos K = 2 sin^2(K/2), without cancellation.
            r_versin_k: (r * 2.0 * (k / 2.0).sin().powi(2)) as f32,
            straight: (v * dt) as f32,
        }
    }
}

/// Batched racecar stand-in.
#[derive(Clone, Debug)]
pub struct Racecar {
    name: String,
    reward: RewardVariant,
    limit: usize,
    sub: Substep,
}

impl Racecar {
    /// The racecar with the `reward` variant (name `racecar` or `racecar-norm`) and `options`'
    /// episode limit.
    pub fn new(reward: RewardVariant, options: EnvOptions) -> Self {
        Racecar {
            name: format!("racecar{}", reward.suffix()),
            reward,
            limit: options.episode_limit.unwrap_or(DEFAULT_LIMIT),
            sub: Substep::new(),
        }
    }
}

impl BatchEnv for Racecar {
    fn name(&self) -> &str {
        &self.name
    }
    fn state_size(&self) -> usize {
        2
    }
    fn obs_size(&self) -> usize {
        2
    }
    fn num_actions(&self) -> usize {
        9
    }
    fn episode_limit(&self) -> usize {
        self.limit
    }
    fn reward_variant(&self) -> RewardVariant {
        self.reward
    }

    fn wgsl(&self) -> Option<super::WgslEnv> {
        Some(super::WgslEnv::from_static(
            include_str!("../../shaders/envs/racecar.wgsl"),
            "racecar",
        ))
    }

    fn reset_unchecked(&self, seed: u64, states: &mut [f32]) {
        for (b, s) in states.chunks_exact_mut(2).enumerate() {
            let dist = rng::uniform_in(seed, b as u64, 0, GOAL_MIN_DIST, GOAL_MAX_DIST);
            let bearing = rng::uniform_in(
                seed,
                b as u64,
                1,
                -std::f32::consts::PI,
                std::f32::consts::PI,
            );
            // The goal in the car's frame: `dist` along the unit vector at `bearing`.
            let (sin, cos) = sin_cos(bearing);
            let goal = glam::Vec2::new(cos, sin) * dist;
            s.copy_from_slice(&goal.to_array());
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
        let scale = match self.reward {
            RewardVariant::Raw => -1.0,
            RewardVariant::Norm => -1.0 / NORM_SCALE,
        };
        let sub = self.sub;
        // Blocks of 64 lanes keep 16 independent FMA chains in flight through the 50 dependent
        // substeps; the remainder goes in blocks of 16. Lanes never interact, so a state's result is
        // the same in either.
        let b = actions.len().min(rewards.len()).min(terminated.len());
        let b = b.min(states.len() / 2).min(next.len() / 2);
        let wide = b / WIDE * WIDE;
        let (s0, s1) = states.split_at(2 * wide);
        let (n0, n1) = next.split_at_mut(2 * wide);
        let (a0, a1) = actions.split_at(wide);
        let (r0, r1) = rewards.split_at_mut(wide);
        let (t0, t1) = terminated.split_at_mut(wide);
        step_blocks::<2, WIDE, _>(s0, a0, n0, r0, t0, |blk| drive(&sub, scale, blk));
        step_blocks::<2, BLOCK, _>(s1, a1, n1, r1, t1, |blk| drive(&sub, scale, blk));
    }
}

/// Lanes per block in the main part of a racecar batch.
const WIDE: usize = 64;

/// One decision for a block of L states: struct of arrays, the per-lane transform of one physics
/// step from the action, then `SUBSTEPS` applications of it.
#[inline(always)]
fn drive<const L: usize>(sub: &Substep, scale: f32, (s, a, n, r, t): BlockKernel<'_, 2, L>) {
    let (mut gx, mut gy) = ([0.0f32; L], [0.0f32; L]);
    let (mut c, mut sn, mut ex, mut ey) = ([0.0f32; L], [0.0; L], [0.0; L], [0.0; L]);
    for i in 0..L {
        [gx[i], gy[i]] = s[i];
        // Throttle u in {-1, 0, 1} (back, none, forward) and steering g in {1, 0, -1} (left, none,
        // right), decoded in float arithmetic so that the loop vectorizes.
        let af = a[i] as f32;
        let ti = ((af + 0.5) * (1.0 / 3.0)).floor();
        let u = ti - 1.0;
        let g = 1.0 - (af - 3.0 * ti);
        let turn = u * g; // sign of the heading change, 0 when not turning
        let cos = if turn != 0.0 { sub.cos_k } else { 1.0 };
        let sin = turn * sub.sin_k;
        // The car's displacement in its old frame: an arc, or a straight line without steering.
        let dx = u * if g != 0.0 { sub.r_sin_k } else { sub.straight };
        let dy = u * u * g * sub.r_versin_k;
        // p' = R(-dpsi) (p - d) = R(-dpsi) p - e, with e = R(-dpsi) d.
        c[i] = cos;
        sn[i] = sin;
        ex[i] = fma(cos, dx, sin * dy);
        ey[i] = fma(cos, dy, -sin * dx);
    }
    for _ in 0..SUBSTEPS {
        for i in 0..L {
            let (x, y) = (gx[i], gy[i]);
            gx[i] = fma(c[i], x, fma(sn[i], y, -ex[i]));
            gy[i] = fma(c[i], y, fma(-sn[i], x, -ey[i]));
        }
    }
    for i in 0..L {
        n[i] = [gx[i], gy[i]];
        r[i] = scale * (gx[i] * gx[i] + gy[i] * gy[i]).sqrt();
        t[i] = false;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn substep_constants() {
        let s = Substep::new();
        // Turning radius about 1.05 m; heading change per full-lock step about 9.5 mrad.
        let k = s.sin_k.atan2(s.cos_k);
        assert!((k - 0.009_516).abs() < 1e-5, "{k}");
        assert!((s.r_sin_k / s.sin_k - 1.0507).abs() < 1e-3);
        assert_eq!(s.straight, 0.01);
    }

    #[test]
    fn no_throttle_no_motion() {
        let env = Racecar::new(RewardVariant::Raw, EnvOptions::default());
        for a in 3..6 {
            let (mut n, mut r, mut t) = ([0.0; 2], [0.0], [true]);
            env.step(&[3.0, 4.0], &[a], &mut n, &mut r, &mut t).unwrap();
            assert_eq!(n, [3.0, 4.0], "action {a}");
            assert_eq!((r[0], t[0]), (-5.0, false));
        }
    }

    #[test]
    fn reversing_straight_backs_away() {
        let env = Racecar::new(RewardVariant::Raw, EnvOptions::default());
        let (mut n, mut r, mut t) = ([0.0; 2], [0.0], [false]);
        env.step(&[5.0, 0.0], &[1], &mut n, &mut r, &mut t).unwrap();
        assert!((n[0] - 5.5).abs() < 1e-4 && n[1] == 0.0, "{n:?}");
    }
}
