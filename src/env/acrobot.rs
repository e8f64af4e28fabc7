//! Acrobot-v1 (Gymnasium 1.3.0), batched. Constants and equations: `reference/CONSTANTS.md`.
//!
//! Two links hang from a fixed pivot; the only actuator is a torque at the joint between them. State
//! `[theta1 (rad), theta2 (rad), dtheta1 (rad/s), dtheta2 (rad/s)]` (S = 4): theta1 is the first
//! link's angle from straight down, theta2 the second link's angle relative to the first.
//! Observation `[cos theta1, sin theta1, cos theta2, sin theta2, dtheta1, dtheta2]` (O = 6). Actions
//! 0, 1, 2 apply a torque of -1, 0, +1 N m. The goal is the free end's height above the pivot,
//! `-cos(theta1) - cos(theta1 + theta2) > 1` link length.
//!
//! One decision is one classic 4-stage Runge-Kutta step of 0.2 s over Sutton and Barto's ("book")
//! equations of motion, with the torque held constant (Gymnasium appends it to the state as a fifth
//! component with derivative 0). Then both angles are wrapped into [-pi, pi] with Gymnasium's
//! while-loops and the velocities clipped to +-4 pi and +-9 pi rad/s.
//!
//! Every multiply-add here is unfused ([`mad`], [`sin_cos_unfused`](super::math::sin_cos_unfused)),
//! as llvmpipe computes the WGSL twin (`shaders/envs/acrobot.wgsl`): the largest one-step
//! difference on 10,000 random states fell from about 1e-3 rad/s (fused here) to 1e-4
//! (`tests/gpu.rs`).
//!
//! Gymnasium integrates in f64; grove in f32, which keeps one step within 2e-5 of Gymnasium on the
//! reference trajectories (`tests/gym_parity.rs`; angles compared modulo 2 pi, because a state
//! within rounding of +-pi may wrap to the other side).

use std::f32::consts::PI;

use super::math::{clip, mad, sin_cos_unfused as sin_cos, wrap_angle, wrap_angle_step};
use super::{BatchEnv, EnvOptions, RewardVariant, step_lanes};
use crate::rng;

/// One line on the task and its source (`grove envs`).
pub const DESCRIPTION: &str = "Gymnasium Acrobot-v1: swing a two-link pendulum's tip above a line (book dynamics, RK4 of 0.2 s)";
/// What the raw and normalized rewards are (`grove envs`).
pub const REWARDS: &str = "raw: -1 per step, 0 on reaching the goal (Gymnasium); \
     norm (grove's analogue of A.2): -0.005 per step, +1 on reaching the goal";

/// Link lengths (m).
const LINK_LENGTH_1: f32 = 1.0;
/// Link masses (kg).
const LINK_MASS_1: f32 = 1.0;
const LINK_MASS_2: f32 = 1.0;
/// Distance from each link's joint to its centre of mass (m).
const LINK_COM_POS_1: f32 = 0.5;
const LINK_COM_POS_2: f32 = 0.5;
/// Moment of inertia of each link about its centre of mass (kg m^2).
const LINK_MOI: f32 = 1.0;
/// Gravity (m/s^2), a local constant of Gymnasium's `_dsdt`.
const GRAVITY: f32 = 9.8;
/// Velocity limit of dtheta1 (rad/s), applied after the step.
pub const MAX_VEL_1: f32 = 4.0 * PI;
/// Velocity limit of dtheta2 (rad/s), applied after the step.
pub const MAX_VEL_2: f32 = 9.0 * PI;
/// Torque of actions 0, 1, 2 (N m): `AVAIL_TORQUE[a] = a - 1`.
const TORQUE_STEP: f32 = 1.0;
/// Time per decision (s), integrated by one RK4 step.
const DT: f32 = 0.2;
/// Goal: the tip's height above the pivot must exceed this (m).
pub const GOAL_HEIGHT: f32 = 1.0;
/// Reset: every state component ~ U(-0.1, 0.1).
const RESET_RANGE: f32 = 0.1;
/// Default episode limit: 200 decisions, as in the thesis (Gymnasium's v1 uses 500).
pub const DEFAULT_LIMIT: usize = 200;

// Combinations of the constants in Gymnasium's expressions (m1 = m2, I1 = I2 = LINK_MOI).
const M2: f32 = LINK_MASS_2;
const L1: f32 = LINK_LENGTH_1;
const LC1: f32 = LINK_COM_POS_1;
const LC2: f32 = LINK_COM_POS_2;
/// d1 = D1_0 + D1_COS cos(theta2) (kg m^2).
const D1_0: f32 = LINK_MASS_1 * LC1 * LC1 + M2 * (L1 * L1 + LC2 * LC2) + LINK_MOI + LINK_MOI;
const D1_COS: f32 = M2 * 2.0 * L1 * LC2;
/// d2 = D2_0 + D2_COS cos(theta2) (kg m^2); D2_0 is also the `m2 lc2^2 + I2` of ddtheta2's denominator.
const D2_0: f32 = M2 * LC2 * LC2 + LINK_MOI;
const D2_COS: f32 = M2 * L1 * LC2;
/// m2 l1 lc2 (kg m^2), the Coriolis and centripetal coefficient.
const H: f32 = M2 * L1 * LC2;
/// phi2 = PHI2_K sin(theta1 + theta2), the same as Gymnasium's cos(theta1 + theta2 - pi/2) (N m).
const PHI2_K: f32 = M2 * LC2 * GRAVITY;
/// Gravity term of phi1: PHI1_K sin(theta1) = (m1 lc1 + m2 l1) g cos(theta1 - pi/2) (N m).
const PHI1_K: f32 = (LINK_MASS_1 * LC1 + M2 * L1) * GRAVITY;

/// Batched Acrobot.
#[derive(Clone, Debug)]
pub struct Acrobot {
    name: String,
    reward: RewardVariant,
    limit: usize,
}

impl Acrobot {
    /// Acrobot with the `reward` variant (name `acrobot` or `acrobot-norm`) and `options`' episode
    /// limit.
    pub fn new(reward: RewardVariant, options: EnvOptions) -> Self {
        Acrobot {
            name: format!("acrobot{}", reward.suffix()),
            reward,
            limit: options.episode_limit.unwrap_or(DEFAULT_LIMIT),
        }
    }

    /// (per step, at the goal)
    fn reward_pair(&self) -> (f32, f32) {
        match self.reward {
            RewardVariant::Raw => (-1.0, 0.0),
            RewardVariant::Norm => (-0.005, 1.0),
        }
    }
}

/// Angular accelerations `(ddtheta1, ddtheta2)` (rad/s^2): Gymnasium's `_dsdt`, book version.
///
/// Gymnasium's `cos(theta1 - pi/2)` and `cos(theta1 + theta2 - pi/2)` are `sin(theta1)` and
/// `sin(theta1 + theta2)`; the latter comes from the angle-addition formula, which saves a third
/// `sin_cos` per evaluation (its error is a few f32 ulps, far below the 2e-5 parity tolerance).
#[inline(always)]
fn accelerations(theta1: f32, theta2: f32, dtheta1: f32, dtheta2: f32, torque: f32) -> (f32, f32) {
    let (sin1, cos1) = sin_cos(theta1);
    let (sin2, cos2) = sin_cos(theta2);
    let sin12 = mad(sin1, cos2, cos1 * sin2);
    let d1 = mad(D1_COS, cos2, D1_0);
    let d2 = mad(D2_COS, cos2, D2_0);
    let inv_d1 = 1.0 / d1;
    let phi2 = PHI2_K * sin12;
    // -m2 l1 lc2 dtheta2^2 sin(theta2) - 2 m2 l1 lc2 dtheta2 dtheta1 sin(theta2) + gravity + phi2
    let phi1 = mad(
        -H * sin2,
        dtheta2 * mad(2.0, dtheta1, dtheta2),
        mad(PHI1_K, sin1, phi2),
    );
    let numerator = mad(d2 * inv_d1, phi1, torque) - mad(H * dtheta1 * dtheta1, sin2, phi2);
    let ddtheta2 = numerator / mad(-d2 * d2, inv_d1, D2_0);
    let ddtheta1 = -mad(d2, ddtheta2, phi1) * inv_d1;
    (ddtheta1, ddtheta2)
}

/// The state after one RK4 step of `DT` under `torque`, before wrapping and clipping.
#[inline(always)]
fn rk4(s: [f32; 4], torque: f32) -> [f32; 4] {
    let [t1, t2, w1, w2] = s;
    let h = 0.5 * DT;
    let (a1, b1) = accelerations(t1, t2, w1, w2, torque);
    let k1 = [w1, w2, a1, b1];
    let y = [
        mad(h, k1[0], t1),
        mad(h, k1[1], t2),
        mad(h, k1[2], w1),
        mad(h, k1[3], w2),
    ];
    let (a2, b2) = accelerations(y[0], y[1], y[2], y[3], torque);
    let k2 = [y[2], y[3], a2, b2];
    let y = [
        mad(h, k2[0], t1),
        mad(h, k2[1], t2),
        mad(h, k2[2], w1),
        mad(h, k2[3], w2),
    ];
    let (a3, b3) = accelerations(y[0], y[1], y[2], y[3], torque);
    let k3 = [y[2], y[3], a3, b3];
    let y = [
        mad(DT, k3[0], t1),
        mad(DT, k3[1], t2),
        mad(DT, k3[2], w1),
        mad(DT, k3[3], w2),
    ];
    let (a4, b4) = accelerations(y[0], y[1], y[2], y[3], torque);
    let k4 = [y[2], y[3], a4, b4];
    let mut out = [0.0; 4];
    for k in 0..4 {
        // y0 + dt/6 (k1 + 2 k2 + 2 k3 + k4)
        let sum = mad(2.0, k2[k] + k3[k], k1[k] + k4[k]);
        out[k] = mad(DT / 6.0, sum, s[k]);
    }
    out
}

/// The goal test on a (wrapped) next state.
#[inline(always)]
fn at_goal(theta1: f32, theta2: f32) -> bool {
    -sin_cos(theta1).1 - sin_cos(theta2 + theta1).1 > GOAL_HEIGHT
}

impl BatchEnv for Acrobot {
    fn name(&self) -> &str {
        &self.name
    }
    fn state_size(&self) -> usize {
        4
    }
    fn obs_size(&self) -> usize {
        6
    }
    fn num_actions(&self) -> usize {
        3
    }
    fn episode_limit(&self) -> usize {
        self.limit
    }
    fn reward_variant(&self) -> RewardVariant {
        self.reward
    }

    fn wgsl(&self) -> Option<super::WgslEnv> {
        Some(super::WgslEnv::from_static(
            include_str!("../../shaders/envs/acrobot.wgsl"),
            "acrobot",
        ))
    }

    fn reset_unchecked(&self, seed: u64, states: &mut [f32]) {
        for (b, s) in states.chunks_exact_mut(4).enumerate() {
            for (k, v) in s.iter_mut().enumerate() {
                *v = rng::uniform_in(seed, b as u64, k as u64, -RESET_RANGE, RESET_RANGE);
            }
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
        let (r_step, r_goal) = self.reward_pair();
        // Blocks of 32: the long RK4 kernel gains about 20% from more independent lanes in flight.
        step_lanes::<4, 32, _>(
            states,
            actions,
            next,
            rewards,
            terminated,
            #[inline(always)]
            move |s, a| {
                let torque = (a as f32 - 1.0) * TORQUE_STEP;
                let [t1, t2, w1, w2] = rk4(s, torque);
                // One unrolled iteration of each wrap loop here (vectorizable); the rare angle that
                // needs more is finished below, with the same subtractions in the same order.
                let t1 = wrap_angle_step(t1);
                let t2 = wrap_angle_step(t2);
                let n = [
                    t1,
                    t2,
                    clip(w1, -MAX_VEL_1, MAX_VEL_1),
                    clip(w2, -MAX_VEL_2, MAX_VEL_2),
                ];
                let done = at_goal(t1, t2);
                (n, if done { r_goal } else { r_step }, done)
            },
        );
        let (rows, _) = next.as_chunks_mut::<4>();
        for ((n, r), t) in rows
            .iter_mut()
            .zip(rewards.iter_mut())
            .zip(terminated.iter_mut())
        {
            if n[0].abs() > PI || n[1].abs() > PI {
                n[0] = wrap_angle(n[0]);
                n[1] = wrap_angle(n[1]);
                *t = at_goal(n[0], n[1]);
                *r = if *t { r_goal } else { r_step };
            }
        }
    }

    fn observe_unchecked(&self, states: &[f32], obs: &mut [f32]) {
        let (rows, _) = states.as_chunks::<4>();
        let (out, _) = obs.as_chunks_mut::<6>();
        for (s, o) in rows.iter().zip(out.iter_mut()) {
            let (sin1, cos1) = sin_cos(s[0]);
            let (sin2, cos2) = sin_cos(s[1]);
            *o = [cos1, sin1, cos2, sin2, s[2], s[3]];
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::env::step_one as step1;

    #[test]
    fn hanging_at_rest_stays_at_rest() {
        let env = Acrobot::new(RewardVariant::Raw, EnvOptions::default());
        let (n, r, t) = step1(&env, [0.0; 4], 1);
        assert_eq!(n, [0.0; 4]);
        assert_eq!((r, t), (-1.0, false));
    }

    #[test]
    fn upright_is_the_goal_and_angles_stay_wrapped() {
        let env = Acrobot::new(RewardVariant::Norm, EnvOptions::default());
        // Both links pointing up (theta1 = pi, theta2 = 0): height 2 > 1.
        let (n, r, t) = step1(&env, [PI - 0.01, 0.0, 0.0, 0.0], 1);
        assert!(t, "{n:?}");
        assert_eq!(r, 1.0);
        assert!(n[0].abs() <= PI && n[1].abs() <= PI);
        // Fast spinning: the velocity clip binds and theta2 wraps.
        let (n, _, _) = step1(&env, [0.0, 3.0, 0.0, 9.0 * PI], 2);
        assert!(n[1].abs() <= PI && n[3].abs() <= MAX_VEL_2, "{n:?}");
        // Faster than the clip (not reachable from a clipped state): theta2 needs two wraps, which
        // the scalar pass after the vector kernel finishes; batch and single agree.
        let s = [0.0, 3.0, 0.0, 30.0, 0.1, 0.0, 0.0, 0.0];
        let raw = rk4([0.0, 3.0, 0.0, 30.0], 0.0);
        assert!(raw[1] > 3.0 * PI, "{raw:?}");
        let (mut n, mut r, mut t) = ([0.0; 8], [0.0; 2], [false; 2]);
        env.step(&s, &[1, 1], &mut n, &mut r, &mut t).unwrap();
        assert_eq!(n[1], wrap_angle(raw[1]));
        assert!(n[1].abs() <= PI);
        assert_eq!(step1(&env, [0.0, 3.0, 0.0, 30.0], 1).0[..], n[..4]);
    }

    #[test]
    fn observation_is_cos_sin_and_velocities() {
        let env = Acrobot::new(RewardVariant::Raw, EnvOptions::default());
        let mut obs = [0.0; 6];
        env.observe(&[0.5, -1.0, 2.0, -3.0], &mut obs).unwrap();
        let want = [
            0.5f32.cos(),
            0.5f32.sin(),
            1.0f32.cos(),
            -(1.0f32.sin()),
            2.0,
            -3.0,
        ];
        for (o, w) in obs.iter().zip(want) {
            assert!((o - w).abs() < 1e-6, "{obs:?}");
        }
    }
}
