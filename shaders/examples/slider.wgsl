// examples/slider.wgsl: the WGSL twin of `Slider` in examples/custom_env.rs, operation for
// operation (no fused multiply-adds on either side, so the two agree to the bit).
// State [x, y, vx, vy], S = O = 4, A = 5 (none, +x, -x, +y, -y: a unit force).
//   v' = v + f dt; p' = p + v' dt; d2 = |p'|^2
// Terminated inside the goal (d2 < 0.01, reward +1) or outside the arena (d2 > 9); -0.01 per
// step otherwise.

const SLIDER_DT: f32 = 0.1;
const SLIDER_GOAL2: f32 = 0.01;
const SLIDER_ARENA2: f32 = 9.0;

fn slider_step(s: State, a: u32, norm: bool) -> Step {
    var f = vec2<f32>(0.0, 0.0);
    if a == 1u {
        f.x = 1.0;
    } else if a == 2u {
        f.x = -1.0;
    } else if a == 3u {
        f.y = 1.0;
    } else if a == 4u {
        f.y = -1.0;
    }
    let vx = s[2] + f.x * SLIDER_DT;
    let vy = s[3] + f.y * SLIDER_DT;
    let px = s[0] + vx * SLIDER_DT;
    let py = s[1] + vy * SLIDER_DT;
    let d2 = px * px + py * py;
    var out: Step;
    out.next[0] = px;
    out.next[1] = py;
    out.next[2] = vx;
    out.next[3] = vy;
    out.done = d2 < SLIDER_GOAL2 || d2 > SLIDER_ARENA2;
    out.reward = select(-0.01, 1.0, d2 < SLIDER_GOAL2);
    return out;
}

fn slider_observe(s: State) -> State {
    return s;
}
