"""The Python section of docs/performance.md: simulations per second of one search over B fresh
CartPole roots (B = 1024, n = 32, preset thesis), measured in one process, in interleaved rounds:

- ``rust``: the Rust planner as ``grove bench`` times it (``grove.bench``: the same Rust code);
- ``python``: ``grove.Planner.plan`` called from Python on the same roots, same network;
- ``callback``: a numpy MLP (h = 256, the built-in network's weights) as a Python evaluator;
- ``mctx``: mctx's ``muzero_policy`` on JAX (CPU) with the same network and CartPole written in
  jax.numpy, jitted (only where jax and mctx are importable: ``pip install jax mctx``).

    python python/benchmarks/speed.py [--rounds 20] [--repeats 3] [--skip-mctx]

Each figure is B x n / the median of ``repeats`` timed searches (after one warm-up). A round
measures every case once, each Python figure right after its Rust twin, so a round's ratios come
from the same seconds of the machine; the summary gives the median over rounds of each figure and
ratio, and the ratio of the best rounds (the least disturbed by other load on a shared machine).
Prints one JSON line per round, then the summary.
"""

import argparse
import json
import statistics
import tempfile
import time

import numpy as np

import grove

B, N, H = 1024, 32, 256


def elu(x):
    return np.where(x > 0, x, np.expm1(np.minimum(x, 0)))


def numpy_mlp(weights, timer):
    """grove's network in numpy (PyTorch's nn.Linear layout), timing itself into ``timer``."""
    w = {k: np.asarray(v, np.float32) for k, v in weights.items()}
    w1t, w2t = w["l1.weight"].T.copy(), w["l2.weight"].T.copy()
    wpt, wvt = w["policy.weight"].T.copy(), w["value.weight"].T.copy()

    def forward(obs):
        t0 = time.perf_counter()
        h = elu(obs @ w1t + w["l1.bias"])
        h = elu(h @ w2t + w["l2.bias"])
        logits = h @ wpt + w["policy.bias"]
        values = (h @ wvt + w["value.bias"])[:, 0]
        z = np.exp(logits - logits.max(axis=1, keepdims=True))
        out = z / z.sum(axis=1, keepdims=True), values
        timer.append(time.perf_counter() - t0)
        return out

    return forward


def median_rate(plan, repeats):
    plan()
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        plan()
        times.append(time.perf_counter() - t0)
    return B * N / statistics.median(times)


def mctx_case(weights, roots):
    """mctx.muzero_policy over the same roots with the same network, or None without jax."""
    try:
        import jax
        import jax.numpy as jnp
        import mctx
    except ImportError:
        return None
    p = {k: jnp.asarray(v) for k, v in weights.items()}

    def net(obs):
        h = jax.nn.elu(obs @ p["l1.weight"].T + p["l1.bias"])
        h = jax.nn.elu(h @ p["l2.weight"].T + p["l2.bias"])
        return h @ p["policy.weight"].T + p["policy.bias"], (h @ p["value.weight"].T)[:, 0] + p[
            "value.bias"
        ][0]

    def cartpole(s, a):
        # grove's CartPole (Gymnasium CartPole-v1: Euler, 0.02 s), in float32.
        x, x_dot, th, th_dot = s[:, 0], s[:, 1], s[:, 2], s[:, 3]
        force = jnp.where(a == 1, 10.0, -10.0)
        sin, cos = jnp.sin(th), jnp.cos(th)
        temp = (force + 0.05 * th_dot * th_dot * sin) / 1.1
        th_acc = (9.8 * sin - cos * temp) / (0.5 * (4.0 / 3.0 - 0.1 * cos * cos / 1.1))
        x_acc = temp - 0.05 * th_acc * cos / 1.1
        nx, nth = x + 0.02 * x_dot, th + 0.02 * th_dot
        nxt = jnp.stack([nx, x_dot + 0.02 * x_acc, nth, th_dot + 0.02 * th_acc], axis=1)
        done = (jnp.abs(nx) > 2.4) | (jnp.abs(nth) > 12 * 2 * np.pi / 360)
        return nxt, jnp.ones_like(nx), done

    def recurrent_fn(params, key, action, state):
        nxt, reward, done = cartpole(state, action)
        logits, value = net(nxt)
        out = mctx.RecurrentFnOutput(
            reward=reward,
            discount=jnp.where(done, 0.0, 1.0),
            prior_logits=logits,
            value=value,
        )
        return out, nxt

    @jax.jit
    def search(key, states):
        logits, value = net(states)
        root = mctx.RootFnOutput(prior_logits=logits, value=value, embedding=states)
        out = mctx.muzero_policy(
            None, key, root, recurrent_fn, num_simulations=N, dirichlet_fraction=0.0
        )
        return out.action, out.action_weights

    states = jnp.asarray(roots)
    key = jax.random.PRNGKey(0)
    return lambda: jax.block_until_ready(search(key, states))


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--rounds", type=int, default=20)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--skip-mctx", action="store_true")
    args = ap.parse_args()

    envs = grove.make_vec("cartpole", B)
    envs.reset(seed=0)  # the roots grove bench searches: env.reset(0) of the batch
    roots = envs.get_state()
    uniform = grove.Planner("cartpole", "thesis", trees=B, simulations=N)
    mlp = grove.Planner("cartpole", "thesis", trees=B, simulations=N, evaluator="mlp", hidden=H)
    weights = mlp.weights()  # seed 0, as grove bench's network
    timer = []
    callback = grove.Planner(
        "cartpole", "thesis", trees=B, simulations=N, evaluator=numpy_mlp(weights, timer)
    )
    same = np.array_equal(callback.plan(roots).visit_counts, mlp.plan(roots).visit_counts)
    jax_search = None if args.skip_mctx else mctx_case(weights, roots)
    print(json.dumps({"machine": grove.bench(batch=1, sims=1, net="uniform", repeats=1,
                                             out=tempfile.mkdtemp()).summary[0]["machine"],
                      "numpy": np.__version__, "callback_visits_equal_builtin": bool(same),
                      "mctx": jax_search is not None}))
    rows = []
    out = tempfile.mkdtemp()
    for r in range(args.rounds):
        # One round: every case once, each Rust figure right before its Python twin.
        row = {"round": r}
        for net, planner in (("uniform", uniform), ("mlp", mlp)):
            bench = grove.bench(batch=B, sims=N, net=net, hidden=H, repeats=args.repeats,
                                out=out).summary[0]
            row[f"rust_{net}"] = bench["sims_per_s"]
            row[f"python_{net}"] = median_rate(lambda: planner.plan(roots), args.repeats)
        timer.clear()
        t0 = time.perf_counter()
        row["callback_numpy"] = median_rate(lambda: callback.plan(roots), args.repeats)
        row["callback_share"] = sum(timer) / (time.perf_counter() - t0)
        if jax_search is not None:
            row["mctx_jax_cpu"] = median_rate(jax_search, args.repeats)
        row["ratio_uniform"] = row["python_uniform"] / row["rust_uniform"]
        row["ratio_mlp"] = row["python_mlp"] / row["rust_mlp"]
        row["ratio_callback_builtin"] = row["callback_numpy"] / row["python_mlp"]
        if jax_search is not None:
            row["ratio_callback_mctx"] = row["callback_numpy"] / row["mctx_jax_cpu"]
        print(json.dumps({k: round(v, 4) if isinstance(v, float) else v for k, v in row.items()}))
        rows.append(row)
    print(f"\nover {len(rows)} rounds (B = {B}, n = {N}, h = {H}, cartpole, thesis): "
          "median, and the best round (least disturbed by other load)")
    for k in rows[0]:
        if k == "round":
            continue
        values = [r[k] for r in rows]
        med, best = statistics.median(values), max(values)
        if "ratio" in k or "share" in k:
            print(f"  {k:<24} {med:>10.3f}")
        else:
            print(f"  {k:<24} {med:>12,.0f} sims/s   best {best:>12,.0f}")
    for a, b in (("python_uniform", "rust_uniform"), ("python_mlp", "rust_mlp"),
                 ("callback_numpy", "python_mlp"), ("callback_numpy", "mctx_jax_cpu")):
        if a in rows[0] and b in rows[0]:
            best = max(r[a] for r in rows) / max(r[b] for r in rows)
            print(f"  best {a} / best {b}: {best:.3f}")


if __name__ == "__main__":
    main()
