// envs/tictactoe.wgsl: tic-tac-toe, the WGSL twin of `grove::env::tictactoe`. State [X cells'
// bits, O cells' bits, mover (+1 X, -1 O)], S = 3, O = 9, A = 9 (the cell to mark). Reward +1 to
// the mover who completes a line; an illegal move loses (-1) and ends the game.

// The eight lines as 9-bit masks (`tictactoe::LINES`).
const TTT_LINES = array<u32, 8>(7u, 56u, 448u, 73u, 146u, 292u, 273u, 84u);

fn ttt_has_line(m: u32) -> bool {
    for (var i = 0u; i < 8u; i++) {
        if (m & TTT_LINES[i]) == TTT_LINES[i] {
            return true;
        }
    }
    return false;
}

fn ttt_finished(x: u32, o: u32) -> bool {
    return ttt_has_line(x) || ttt_has_line(o) || (x | o) == 511u;
}

fn ttt_step(s: State, a: u32, norm: bool) -> Step {
    let x = u32(s[0]) & 511u;
    let o = u32(s[1]) & 511u;
    let mover = s[2];
    var out: Step;
    out.next = s;
    let bit = 1u << min(a, 31u);
    if a >= 9u || ((x | o) & bit) != 0u || ttt_finished(x, o) {
        out.next[0] = f32(x);
        out.next[1] = f32(o);
        out.reward = -1.0;
        out.done = true;
        return out;
    }
    var nx = x;
    var no = o;
    var won = false;
    if mover > 0.0 {
        nx = x | bit;
        won = ttt_has_line(nx);
    } else {
        no = o | bit;
        won = ttt_has_line(no);
    }
    out.next[0] = f32(nx);
    out.next[1] = f32(no);
    out.next[2] = -mover;
    if won {
        out.reward = 1.0;
        out.done = true;
    } else {
        out.reward = 0.0;
        out.done = ttt_finished(nx, no);
    }
    return out;
}

// The cells from the view of the player to move: +1 own, -1 the opponent's.
fn ttt_observe(s: State) -> State {
    let x = u32(s[0]) & 511u;
    let o = u32(s[1]) & 511u;
    var own = x;
    var theirs = o;
    if s[2] < 0.0 {
        own = o;
        theirs = x;
    }
    var out: State;
    for (var k = 0u; k < 9u; k++) {
        out[k] = f32((own >> k) & 1u) - f32((theirs >> k) & 1u);
    }
    return out;
}

fn ttt_legal(s: State, a: u32) -> bool {
    let x = u32(s[0]) & 511u;
    let o = u32(s[1]) & 511u;
    return !ttt_finished(x, o) && ((x | o) & (1u << a)) == 0u;
}
