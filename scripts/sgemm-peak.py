"""This machine's float32 matrix-product peak and XLA's time for the MuZero recurrent forward of
scripts/mctx-bench.py, the two figures behind docs/performance.md's bound on grove / mctx at
h = 256 (no search can run faster than the peak over the networks' FLOP per simulation).

    OPENBLAS_NUM_THREADS=2 python3 scripts/sgemm-peak.py [--hidden 256] [--rows 1024]

Prints one JSON line: the sgemm GFLOP/s of NumPy (OpenBLAS) and XLA at 2048^3, the recurrent
forward's FLOP per row, its time at `rows` rows in XLA, and the bound in simulations per second.
Needs numpy and jax.
"""

import argparse
import json
import statistics
import timeit

import numpy as np


def median_time(f, repeats):
    f()  # warm-up (jit)
    return statistics.median(timeit.repeat(f, number=1, repeat=repeats))


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--hidden", type=int, default=256)
    ap.add_argument("--rows", type=int, default=1024)
    ap.add_argument("--embedding", type=int, default=32)
    ap.add_argument("--actions", type=int, default=2)
    args = ap.parse_args()
    import jax
    import jax.numpy as jnp

    n = 2048
    a = np.random.default_rng(0).random((n, n), dtype=np.float32)
    b = np.random.default_rng(1).random((n, n), dtype=np.float32)
    flop = 2 * n ** 3
    numpy_peak = flop / median_time(lambda: a @ b, 10) / 1e9
    ja, jb = jnp.asarray(a), jnp.asarray(b)
    mm = jax.jit(lambda x, y: x @ y)
    xla_peak = flop / median_time(lambda: mm(ja, jb).block_until_ready(), 10) / 1e9

    e, h, k, rows = args.embedding, args.hidden, args.actions, args.rows
    dims = [(e + k, h), (h, h), (h, e), (h, 1), (e, h), (h, h), (h, k), (h, 1)]
    keys = jax.random.split(jax.random.PRNGKey(0), len(dims))
    p = [(jax.random.normal(kk, d) * 0.05, jnp.zeros(d[1])) for kk, d in zip(keys, dims)]

    def lin(w, x):
        return x @ w[0] + w[1]

    @jax.jit
    def recurrent(p, action, s):
        x = jnp.concatenate([s, jax.nn.one_hot(action, k)], axis=1)
        x = jax.nn.relu(lin(p[1], jax.nn.relu(lin(p[0], x))))
        nxt, reward = jnp.tanh(lin(p[2], x)), lin(p[3], x)[:, 0]
        y = jax.nn.relu(lin(p[5], jax.nn.relu(lin(p[4], nxt))))
        return nxt, reward, lin(p[6], y), lin(p[7], y)[:, 0]

    s = jax.random.normal(keys[0], (rows, e))
    act = jnp.zeros(rows, jnp.int32)
    t = median_time(lambda: jax.block_until_ready(recurrent(p, act, s)), 50)
    per_row = 2 * sum(i * o for i, o in dims)
    peak = max(numpy_peak, xla_peak)
    print(json.dumps({
        "numpy_sgemm_gflops": round(numpy_peak, 1), "xla_sgemm_gflops": round(xla_peak, 1),
        "hidden": h, "flop_per_simulation": per_row, "xla_recurrent_ms": round(t * 1e3, 3),
        "xla_recurrent_gflops": round(per_row * rows / t / 1e9, 1),
        "bound_sims_per_s": round(peak * 1e9 / per_row),
    }))


if __name__ == "__main__":
    main()
