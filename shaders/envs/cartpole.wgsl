// envs/cartpole.wgsl: CartPole-v1 (Gymnasium), the WGSL twin of `grove::env::cartpole`, operation
// for operation. State [x, x_dot, theta, theta_dot], S = O = 4, A = 2 (push left, right).
//   force = +-10; temp = (m_p l theta_dot^2 sin + force) / m
//   theta_acc = (g sin - cos temp) / (l (4/3 - m_p cos^2 / m))
//   x_acc = temp - m_p l theta_acc cos / m
// Explicit Euler with tau = 0.02 from the old state; terminated when |x| > 2.4 or
// |theta| > 12 deg. Reward: raw +1 per step; normalized (A.1) +0.005, -1 on failure.
// Constants are the Rust f32 constants (1/m and products folded as Rust folds them).

const CP_GRAVITY: f32 = 9.8;
const CP_POLEMASS_LENGTH: f32 = 0.050000001;   // m_p l
const CP_INV_TOTAL_MASS: f32 = 0.90909088;     // 1 / m
const CP_HALF_LENGTH: f32 = 0.5;
const CP_NEG_MP_INV_M: f32 = -0.090909086;     // -m_p / m
const CP_NEG_MPL_INV_M: f32 = -0.045454543;    // -m_p l / m
const CP_FOUR_THIRDS: f32 = 1.3333334;
const CP_FORCE_MAG: f32 = 10.0;
const CP_TAU: f32 = 0.02;
const CP_X_THRESHOLD: f32 = 2.4;
const CP_THETA_THRESHOLD: f32 = 0.20943952;

fn cartpole_step(s: State, a: u32, norm: bool) -> Step {
    let x = s[0];
    let x_dot = s[1];
    let theta = s[2];
    let theta_dot = s[3];
    let force = select(-CP_FORCE_MAG, CP_FORCE_MAG, a == 1u);
    let sc = sin_cos(theta);
    let sn = sc.x;
    let cs = sc.y;
    let temp = fma(CP_POLEMASS_LENGTH * theta_dot * theta_dot, sn, force) * CP_INV_TOTAL_MASS;
    let theta_acc = fma(CP_GRAVITY, sn, -cs * temp)
        / (CP_HALF_LENGTH * fma(CP_NEG_MP_INV_M, cs * cs, CP_FOUR_THIRDS));
    let x_acc = fma(CP_NEG_MPL_INV_M * theta_acc, cs, temp);
    let nx = fma(CP_TAU, x_dot, x);
    let ntheta = fma(CP_TAU, theta_dot, theta);
    var out: Step;
    out.next[0] = nx;
    out.next[1] = fma(CP_TAU, x_acc, x_dot);
    out.next[2] = ntheta;
    out.next[3] = fma(CP_TAU, theta_acc, theta_dot);
    out.done = nx < -CP_X_THRESHOLD || nx > CP_X_THRESHOLD || ntheta < -CP_THETA_THRESHOLD
        || ntheta > CP_THETA_THRESHOLD;
    if norm {
        out.reward = select(0.005, -1.0, out.done);
    } else {
        out.reward = 1.0;
    }
    return out;
}

fn cartpole_observe(s: State) -> State {
    return s;
}
