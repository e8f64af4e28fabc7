// envs/racecar.wgsl: the kinematic racecar stand-in, the WGSL twin of `grove::env::racecar`,
// operation for operation. State [x, y] (the goal in the car's frame), S = O = 2; A = 9,
// action = throttle_index * 3 + steer_index, throttle (-1, 0, +1), steer (left, none, right).
// One decision is 50 physics steps of 0.01 s, each the exact rigid-body transform of an arc of a
// kinematic bicycle: translate by minus the car's displacement, rotate by minus the heading change.
// Never terminates. Reward: raw -|goal| (m) after the decision; normalized the same / 140.
// The per-step transform constants are the Rust `Substep` values (computed in f64, rounded to f32).

const RC_COS_K: f32 = 0.9999547;
const RC_SIN_K: f32 = 0.009517895;
const RC_R_SIN_K: f32 = 0.009999849;
const RC_R_VERSIN_K: f32 = 4.7589834e-5;
const RC_STRAIGHT: f32 = 0.01;
const RC_ONE_THIRD: f32 = 0.33333334;     // 1 / 3 in f32
const RC_NEG_INV_NORM: f32 = -0.007142857; // -1 / 140 in f32
const RC_SUBSTEPS: u32 = 50u;

fn racecar_step(s: State, a: u32, norm: bool) -> Step {
    var gx = s[0];
    var gy = s[1];
    let af = f32(a);
    let ti = floor((af + 0.5) * RC_ONE_THIRD);
    let u = ti - 1.0;
    let g = 1.0 - (af - 3.0 * ti);
    let turn = u * g;
    let c = select(1.0, RC_COS_K, turn != 0.0);
    let sn = turn * RC_SIN_K;
    let dx = u * select(RC_STRAIGHT, RC_R_SIN_K, g != 0.0);
    let dy = u * u * g * RC_R_VERSIN_K;
    // p' = R(-dpsi) (p - d) = R(-dpsi) p - e, with e = R(-dpsi) d, as the Rust kernel writes it
    // (its multiply-adds are fused on FMA hardware; llvmpipe does not fuse `fma`).
    let ex = fma(c, dx, sn * dy);
    let ey = fma(c, dy, -sn * dx);
    for (var i = 0u; i < RC_SUBSTEPS; i++) {
        let x = gx;
        let y = gy;
        gx = fma(c, x, fma(sn, y, -ex));
        gy = fma(c, y, fma(-sn, x, -ey));
    }
    var out: Step;
    out.next[0] = gx;
    out.next[1] = gy;
    let scale = select(-1.0, RC_NEG_INV_NORM, norm);
    out.reward = scale * sqrt(gx * gx + gy * gy);
    out.done = false;
    return out;
}

fn racecar_observe(s: State) -> State {
    return s;
}
