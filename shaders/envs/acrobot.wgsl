// envs/acrobot.wgsl: Acrobot-v1 (Gymnasium, book dynamics), the WGSL twin of `grove::env::acrobot`,
// operation for operation. State [theta1, theta2, dtheta1, dtheta2], S = 4; observation
// [cos theta1, sin theta1, cos theta2, sin theta2, dtheta1, dtheta2], O = 6; A = 3 (torque -1, 0, +1).
// One decision is one classic RK4 step of 0.2 s with the torque held; then both angles are wrapped
// into [-pi, pi] (one unrolled iteration of each Gymnasium loop, then the full loops where an angle
// still lies outside, as the Rust code does) and the velocities clipped to +-4 pi and +-9 pi.
// Terminated when -cos(theta1) - cos(theta2 + theta1) > 1. Reward: raw -1 per step, 0 at the goal;
// normalized -0.005 per step, +1 at the goal. Constants are the Rust f32 constants as Rust folds them.
// (The Rust wrap first reduces |x| > 4096 pi by a multiple of 2 pi; clipped velocities never get there.)

const AB_D1_0: f32 = 3.5;
const AB_D1_COS: f32 = 1.0;
const AB_D2_0: f32 = 1.25;
const AB_D2_COS: f32 = 0.5;
const AB_H: f32 = 0.5;
const AB_PHI2_K: f32 = 4.9;
const AB_PHI1_K: f32 = 14.700001;
const AB_MAX_VEL_1: f32 = 12.566371;   // 4 pi
const AB_MAX_VEL_2: f32 = 28.274334;   // 9 pi
const AB_DT: f32 = 0.2;
const AB_HALF_DT: f32 = 0.1;
const AB_DT_6: f32 = 0.033333335;      // DT / 6
const AB_TAU: f32 = 6.2831855;         // 2 pi
const AB_GOAL_HEIGHT: f32 = 1.0;

// (ddtheta1, ddtheta2)
fn acrobot_accelerations(theta1: f32, theta2: f32, dtheta1: f32, dtheta2: f32, torque: f32) -> vec2<f32> {
    let sc1 = sin_cos(theta1);
    let sc2 = sin_cos(theta2);
    let sin1 = sc1.x;
    let cos1 = sc1.y;
    let sin2 = sc2.x;
    let cos2 = sc2.y;
    let sin12 = fma(sin1, cos2, cos1 * sin2);
    let d1 = fma(AB_D1_COS, cos2, AB_D1_0);
    let d2 = fma(AB_D2_COS, cos2, AB_D2_0);
    let inv_d1 = 1.0 / d1;
    let phi2 = AB_PHI2_K * sin12;
    let phi1 = fma(-AB_H * sin2, dtheta2 * fma(2.0, dtheta1, dtheta2), fma(AB_PHI1_K, sin1, phi2));
    let numerator = fma(d2 * inv_d1, phi1, torque) - fma(AB_H * dtheta1 * dtheta1, sin2, phi2);
    let ddtheta2 = numerator / fma(-d2 * d2, inv_d1, AB_D2_0);
    let ddtheta1 = -fma(d2, ddtheta2, phi1) * inv_d1;
    return vec2<f32>(ddtheta1, ddtheta2);
}

fn acrobot_rk4(s: vec4<f32>, torque: f32) -> vec4<f32> {
    let ab1 = acrobot_accelerations(s.x, s.y, s.z, s.w, torque);
    let k1 = vec4<f32>(s.z, s.w, ab1.x, ab1.y);
    var y = vec4<f32>(
        fma(AB_HALF_DT, k1.x, s.x),
        fma(AB_HALF_DT, k1.y, s.y),
        fma(AB_HALF_DT, k1.z, s.z),
        fma(AB_HALF_DT, k1.w, s.w),
    );
    let ab2 = acrobot_accelerations(y.x, y.y, y.z, y.w, torque);
    let k2 = vec4<f32>(y.z, y.w, ab2.x, ab2.y);
    y = vec4<f32>(
        fma(AB_HALF_DT, k2.x, s.x),
        fma(AB_HALF_DT, k2.y, s.y),
        fma(AB_HALF_DT, k2.z, s.z),
        fma(AB_HALF_DT, k2.w, s.w),
    );
    let ab3 = acrobot_accelerations(y.x, y.y, y.z, y.w, torque);
    let k3 = vec4<f32>(y.z, y.w, ab3.x, ab3.y);
    y = vec4<f32>(
        fma(AB_DT, k3.x, s.x),
        fma(AB_DT, k3.y, s.y),
        fma(AB_DT, k3.z, s.z),
        fma(AB_DT, k3.w, s.w),
    );
    let ab4 = acrobot_accelerations(y.x, y.y, y.z, y.w, torque);
    let k4 = vec4<f32>(y.z, y.w, ab4.x, ab4.y);
    var out: vec4<f32>;
    for (var k = 0; k < 4; k++) {
        // y0 + dt/6 (k1 + 2 k2 + 2 k3 + k4)
        let sum = fma(2.0, k2[k] + k3[k], k1[k] + k4[k]);
        out[k] = fma(AB_DT_6, sum, s[k]);
    }
    return out;
}

// One unrolled iteration of each loop of `wrap_angle` (`grove::env::math::wrap_angle_step`).
fn acrobot_wrap_step(x_in: f32) -> f32 {
    var x = x_in;
    if x > F32_PI {
        x = x - AB_TAU;
    }
    if x < -F32_PI {
        x = x + AB_TAU;
    }
    return x;
}

fn acrobot_at_goal(theta1: f32, theta2: f32) -> bool {
    return -sin_cos(theta1).y - sin_cos(theta2 + theta1).y > AB_GOAL_HEIGHT;
}

fn acrobot_step(s: State, a: u32, norm: bool) -> Step {
    let torque = (f32(a) - 1.0) * 1.0;
    let n = acrobot_rk4(vec4<f32>(s[0], s[1], s[2], s[3]), torque);
    var t1 = acrobot_wrap_step(n.x);
    var t2 = acrobot_wrap_step(n.y);
    if abs(t1) > F32_PI || abs(t2) > F32_PI {
        t1 = wrap_angle(t1);
        t2 = wrap_angle(t2);
    }
    var out: Step;
    out.next[0] = t1;
    out.next[1] = t2;
    out.next[2] = clip(n.z, -AB_MAX_VEL_1, AB_MAX_VEL_1);
    out.next[3] = clip(n.w, -AB_MAX_VEL_2, AB_MAX_VEL_2);
    out.done = acrobot_at_goal(t1, t2);
    if norm {
        out.reward = select(-0.005, 1.0, out.done);
    } else {
        out.reward = select(-1.0, 0.0, out.done);
    }
    return out;
}

fn acrobot_observe(s: State) -> State {
    let sc1 = sin_cos(s[0]);
    let sc2 = sin_cos(s[1]);
    var o: State;
    o[0] = sc1.y;
    o[1] = sc1.x;
    o[2] = sc2.y;
    o[3] = sc2.x;
    o[4] = s[2];
    o[5] = s[3];
    return o;
}
