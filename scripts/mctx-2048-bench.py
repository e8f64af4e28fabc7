#!/usr/bin/env python3
"""grove's chance-node search on 2048 against mctx's stochastic_muzero_policy, in alternated rounds
of one run (docs/performance.md, "Chance nodes: 2048 against mctx").

Both search B = 1024 mid-game boards with n = 32 simulations, the game itself as the model (the
slide as the afterstate, the spawn distribution as the chance outcomes), PUCT as mctx's
(`muzero` preset, no root noise), with either uniform priors and value 0 or the same MLP on both sides (grove's
`eval::Mlp`: 16 -> h -> h with ELU, policy 4 and value heads, biases; random weights on each side,
not the same values). mctx's search is jitted whole; grove's runs as `grove bench --env 2048`, one call per
round, its median over `--repeats` searches. The boards are the same distribution, not the same
boards: both play 40 random legal moves from random starts (`game2048::midgame_boards`).

    python scripts/mctx-2048-bench.py [--grove target/release/grove] [--rounds 5] [--hidden 64]

Needs jax and mctx (pip install mctx). Prints one JSON line per round and a summary.
"""

import argparse
import json
import os
import statistics
import subprocess
import tempfile
import time

import jax
import jax.numpy as jnp
import mctx
import numpy as np

# Left-slide of every 4-cell line (exponents < 16 packed 4 bits each, cell 0 in the low bits):
# the resulting line and the merge reward.
def line_tables():
    res = np.zeros((65536, 4), np.int32)
    rew = np.zeros(65536, np.float32)
    for code in range(65536):
        cells = [(code >> (4 * k)) & 15 for k in range(4)]
        tiles = [c for c in cells if c]
        out, r, i = [], 0.0, 0
        while i < len(tiles):
            if i + 1 < len(tiles) and tiles[i] == tiles[i + 1]:
                out.append(tiles[i] + 1)
                r += 2.0 ** (tiles[i] + 1)
                i += 2
            else:
                out.append(tiles[i])
                i += 1
        res[code] = out + [0] * (4 - len(out))
        rew[code] = r
    return jnp.asarray(res), jnp.asarray(rew)


# The cells of each line in the order toward the move's side: 0 up, 1 right, 2 down, 3 left.
LINES = np.array([
    [[4 * r + c for r in range(4)] for c in range(4)],          # up: column c, top first
    [[4 * r + 3 - c for c in range(4)] for r in range(4)],      # right: row r, right first
    [[4 * (3 - r) + c for r in range(4)] for c in range(4)],    # down: column c, bottom first
    [[4 * r + c for c in range(4)] for r in range(4)],          # left: row r, left first
], np.int32)


def make_game():
    res, rew = line_tables()
    lines = jnp.asarray(LINES)
    shifts = jnp.asarray([0, 4, 8, 12], jnp.int32)

    def slide(board, a):  # board [16] int32, a scalar
        idx = lines[a]  # [4, 4]
        codes = jnp.sum(board[idx] << shifts, axis=1)
        new = res[codes]  # [4, 4]
        after = board.at[idx.reshape(-1)].set(new.reshape(-1))
        return after, jnp.sum(rew[codes])

    def legal(board):
        return jax.vmap(lambda a: jnp.any(slide(board, a)[0] != board))(jnp.arange(4))

    def probs(after):
        empty = (after == 0).astype(jnp.float32)
        n = jnp.maximum(jnp.sum(empty), 1.0)
        return jnp.stack([0.9 * empty / n, 0.1 * empty / n], axis=1).reshape(-1)  # [32]

    def place(after, o):
        return after.at[o // 2].set(1 + o % 2)

    return jax.vmap(slide), jax.vmap(legal), jax.vmap(probs), jax.vmap(place)


def mlp_params(h, seed=0):
    """grove's MLP (eval::Mlp): 16 -> h -> h with ELU, policy (4) and value (1) heads, biases."""
    rng = np.random.default_rng(seed)
    w = lambda i, o: jnp.asarray((rng.standard_normal((i, o)) / np.sqrt(i)).astype(np.float32))
    b = lambda o: jnp.asarray((0.1 * rng.standard_normal(o)).astype(np.float32))
    return {"w1": w(16, h), "b1": b(h), "w2": w(h, h), "b2": b(h),
            "wp": w(h, 4), "bp": b(4), "wv": w(h, 1), "bv": b(1)}


def policy(net, h, b, n):
    slide, legal, probs, place = make_game()
    p = mlp_params(h) if net == "mlp" else None

    def predict(board):
        if p is None:
            return jnp.zeros((board.shape[0], 4)), jnp.zeros(board.shape[0])
        x = board.astype(jnp.float32) / 16.0
        z = jax.nn.elu(jax.nn.elu(x @ p["w1"] + p["b1"]) @ p["w2"] + p["b2"])
        return z @ p["wp"] + p["bp"], (z @ p["wv"] + p["bv"])[:, 0]

    def masked(logits, board):
        return jnp.where(legal(board), logits, -1e9)

    def decision_fn(params, key, action, board):
        after, reward = slide(board, action)
        pr = probs(after)
        _, v = predict(after)
        out = mctx.DecisionRecurrentFnOutput(
            chance_logits=jnp.where(pr > 0, jnp.log(jnp.maximum(pr, 1e-30)), -1e9),
            afterstate_value=v)
        return out, (after, reward)

    def chance_fn(params, key, outcome, afterstate):
        after, reward = afterstate
        nxt = place(after, outcome)
        logits, v = predict(nxt)
        over = ~jnp.any(legal(nxt), axis=1)
        out = mctx.ChanceRecurrentFnOutput(
            action_logits=masked(logits, nxt), value=jnp.where(over, 0.0, v), reward=reward,
            discount=jnp.where(over, 0.0, 1.0))
        return out, nxt

    @jax.jit
    def run(key, boards):
        logits, v = predict(boards)
        root = mctx.RootFnOutput(prior_logits=masked(logits, boards), value=v, embedding=boards)
        return mctx.stochastic_muzero_policy(
            params=(), rng_key=key, root=root, decision_recurrent_fn=decision_fn,
            chance_recurrent_fn=chance_fn, num_simulations=n, invalid_actions=~legal(boards),
            dirichlet_fraction=0.0).action_weights

    return run, slide, legal, probs, place


def spawn(boards, rng):
    """One tile on a uniformly chosen empty cell of each board (a 2 w.p. 0.9); full boards stay."""
    out = boards.copy()
    for i in range(len(out)):
        empty = np.flatnonzero(out[i] == 0)
        if len(empty):
            out[i, rng.choice(empty)] = 1 if rng.random() > 0.1 else 2
    return out


def midgame_boards(b, moves, seed, slide, legal, probs, place):
    """Random starts and `moves` random legal moves with their spawns, stopping each board before
    a move that would end its game (grove's game2048::midgame_boards, another random stream)."""
    rng = np.random.default_rng(seed)
    slide, legal = jax.jit(slide), jax.jit(legal)
    boards = spawn(spawn(np.zeros((b, 16), np.int32), rng), rng)
    alive = np.ones(b, bool)
    for _ in range(moves):
        lg = np.asarray(legal(jnp.asarray(boards)))
        pick = np.array([rng.choice(np.flatnonzero(r)) if r.any() else 0 for r in lg], np.int32)
        after, _ = slide(jnp.asarray(boards), jnp.asarray(pick))
        nxt = spawn(np.asarray(after), rng)
        ok = alive & lg.any(axis=1) & np.asarray(legal(jnp.asarray(nxt))).any(axis=1)
        boards = np.where(ok[:, None], nxt, boards)
        alive &= ok
    return jnp.asarray(boards)


def grove_round(grove, net, h, b, n, repeats):
    with tempfile.TemporaryDirectory() as out:
        subprocess.run(
            [grove, "bench", "--env", "2048", "--batch", str(b), "--sims", str(n), "--net", net,
             "--hidden", str(h), "--preset", "muzero", "--repeats", str(repeats), "--out", out],
            check=True, capture_output=True)
        with open(os.path.join(out, "bench.jsonl")) as f:
            row = json.loads(f.readline())
    return row["median_s"]


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--grove", default="target/release/grove")
    ap.add_argument("--rounds", type=int, default=5)
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--batch", type=int, default=1024)
    ap.add_argument("--sims", type=int, default=32)
    ap.add_argument("--hidden", type=int, default=64)
    args = ap.parse_args()
    b, n, h = args.batch, args.sims, args.hidden
    summary = {}
    for net in ["uniform", "mlp"]:
        run, slide, legal, probs, place = policy(net, h, b, n)
        boards = midgame_boards(b, 40, 0, slide, legal, probs, place)
        key = jax.random.PRNGKey(0)
        t0 = time.perf_counter()
        run(key, boards).block_until_ready()
        compile_s = time.perf_counter() - t0
        ratios = []
        for r in range(args.rounds):
            times = []
            for _ in range(args.repeats):
                t0 = time.perf_counter()
                run(key, boards).block_until_ready()
                times.append(time.perf_counter() - t0)
            t_mctx = statistics.median(times)
            t_grove = grove_round(args.grove, net, h, b, n, args.repeats)
            ratios.append(t_mctx / t_grove)
            print(json.dumps({"net": net, "hidden": h if net == "mlp" else 0, "round": r,
                              "mctx_s": t_mctx, "grove_s": t_grove,
                              "grove_over_mctx": t_mctx / t_grove,
                              "mctx_compile_s": compile_s}), flush=True)
        summary[net] = {"median": statistics.median(ratios), "min": min(ratios),
                        "max": max(ratios), "rounds": len(ratios)}
    print(json.dumps({"summary": summary, "batch": b, "sims": n, "hidden": h}))


if __name__ == "__main__":
    main()
