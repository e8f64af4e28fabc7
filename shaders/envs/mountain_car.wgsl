// envs/mountain_car.wgsl: MountainCar-v0 (Gymnasium), the WGSL twin of `grove::env::mountain_car`.
// State [position, velocity], S = O = 2, A = 3 (push left, none, right).
//   velocity += (a - 1) force - cos(3 position) gravity, clipped to +-0.07;
//   position += velocity, clipped to [-1.2, 0.6]; at the left wall a negative velocity becomes 0.
// Terminated when position >= 0.5 and velocity >= 0. Reward: raw -1 per step; normalized (A.2)
// -0.005 per step, +1 at the goal.

const MC_MIN_POSITION: f32 = -1.2;
const MC_MAX_POSITION: f32 = 0.6;
const MC_MAX_SPEED: f32 = 0.07;
const MC_GOAL_POSITION: f32 = 0.5;
const MC_FORCE: f32 = 0.001;
const MC_NEG_GRAVITY: f32 = -0.0025;

fn mountain_car_step(s: State, a: u32, norm: bool) -> Step {
    let push = f32(a) - 1.0;
    var velocity = s[1] + fma(push, MC_FORCE, sin_cos(3.0 * s[0]).y * MC_NEG_GRAVITY);
    velocity = clip(velocity, -MC_MAX_SPEED, MC_MAX_SPEED);
    let position = clip(s[0] + velocity, MC_MIN_POSITION, MC_MAX_POSITION);
    if position == MC_MIN_POSITION && velocity < 0.0 {
        velocity = 0.0;
    }
    var out: Step;
    out.next[0] = position;
    out.next[1] = velocity;
    out.done = position >= MC_GOAL_POSITION && velocity >= 0.0;
    if norm {
        out.reward = select(-0.005, 1.0, out.done);
    } else {
        out.reward = -1.0;
    }
    return out;
}

fn mountain_car_observe(s: State) -> State {
    return s;
}
