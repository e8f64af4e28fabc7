"""grove.muzero_policy with a NumPy recurrent_fn against mctx.muzero_policy with the same network
in JAX (jitted, CPU), B = 1024 roots, n = 32 simulations, in interleaved rounds in one process
(docs/performance.md, "mctx's policies without JAX").

The network is a MuZero-style MLP over embeddings (E = 32, h = 128, A = 8): the dynamics
tanh([e, onehot(a)] W1) W2 -> e' (tanh), a reward head, and the prediction tanh(e' W3) -> logits
and value. Both sides run the same float32 weights; mctx's search is jitted whole (its
recurrent_fn inlined), grove calls the NumPy function once per simulation wave.

Also measured: grove's own time per wave around the callback (the search's wall time minus the
time inside recurrent_fn, per wave) as a share of the callback's time.

    python python/benchmarks/mctx_policy.py [--rounds 10] [--repeats 3] [--batch 1024] [--sims 32]

Prints one JSON line per round and a summary line: medians over rounds, the ratio of the best
rounds, and the overhead share over every timed search (its median, a 95% interval of it, and the
one-sided sign test against --share-target).

glibc's per-thread heap trimming can make a NumPy callback fault its temporaries in afresh on
every call (twice its time here, in a plain NumPy loop as well as under grove, depending on the
heap's layout); `MALLOC_TOP_PAD_=16777216` keeps the callback's time steady.

Needs jax and mctx (pip install jax mctx) for the mctx side; without them only grove runs.
"""

import argparse
import json
import statistics
import time

import numpy as np

import grove

E, H, A = 32, 128, 8


def weights(seed=0):
    rng = np.random.default_rng(seed)
    w = lambda i, o: (rng.standard_normal((i, o)) / np.sqrt(i)).astype(np.float32)  # noqa: E731
    return {
        "w1": w(E + A, H), "w2": w(H, E), "wr": w(H, 1),
        "w3": w(E, H), "wp": w(H, A), "wv": w(H, 1),
    }


def numpy_fns(p, timer):
    eye = np.eye(A, dtype=np.float32)

    def predict(e):
        h = np.tanh(e @ p["w3"])
        return h @ p["wp"], (h @ p["wv"])[:, 0]

    def recurrent_fn(params, rng_key, action, embedding):
        t0 = time.perf_counter()
        x = np.concatenate([embedding, eye[action]], axis=1)
        h = np.tanh(x @ p["w1"])
        nxt = np.tanh(h @ p["w2"])
        reward = (h @ p["wr"])[:, 0]
        logits, value = predict(nxt)
        out = grove.RecurrentFnOutput(
            reward=reward, discount=np.full(len(action), 0.997, np.float32),
            prior_logits=logits, value=value,
        )
        timer.append(time.perf_counter() - t0)
        return out, nxt

    return predict, recurrent_fn


def jax_policy(p, b, n):
    import jax
    import jax.numpy as jnp
    import mctx

    q = {k: jnp.asarray(v) for k, v in p.items()}

    def predict(e):
        h = jnp.tanh(e @ q["w3"])
        return h @ q["wp"], (h @ q["wv"])[:, 0]

    def recurrent_fn(params, rng_key, action, embedding):
        x = jnp.concatenate([embedding, jax.nn.one_hot(action, A)], axis=1)
        h = jnp.tanh(x @ q["w1"])
        nxt = jnp.tanh(h @ q["w2"])
        logits, value = predict(nxt)
        out = mctx.RecurrentFnOutput(
            reward=(h @ q["wr"])[:, 0], discount=jnp.full(action.shape, 0.997),
            prior_logits=logits, value=value,
        )
        return out, nxt

    @jax.jit
    def run(key, emb):
        logits, value = predict(emb)
        root = mctx.RootFnOutput(prior_logits=logits, value=value, embedding=emb)
        return mctx.muzero_policy(None, key, root, recurrent_fn, n).action_weights

    def search(emb):
        return np.asarray(run(jax.random.PRNGKey(0), emb))

    return search


def timed(f, repeats):
    f()  # warm-up (jit, first allocations)
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        f()
        times.append(time.perf_counter() - t0)
    return statistics.median(times)


def median_interval(n, z=1.96):
    """Indices (into n sorted values) of a distribution-free ~95% interval of the median: the
    order statistics n/2 -+ z sqrt(n)/2 (the normal approximation of the binomial)."""
    half = z * n ** 0.5 / 2
    return max(0, int(n / 2 - half)), min(n - 1, int(n / 2 + half + 1) - 1)


def sign_test_p(k, n):
    """One-sided sign test: P(at least k of n below) when the median sits at the target."""
    from math import comb
    return sum(comb(n, i) for i in range(k, n + 1)) / 2 ** n


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--rounds", type=int, default=10)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--batch", type=int, default=1024)
    ap.add_argument("--sims", type=int, default=32)
    ap.add_argument("--share-target", type=float, default=0.10,
                    help="the overhead share the sign test compares the median with")
    args = ap.parse_args()
    b, n = args.batch, args.sims
    p = weights()
    timer = []
    predict, recurrent_fn = numpy_fns(p, timer)
    emb = np.tanh(np.random.default_rng(1).standard_normal((b, E))).astype(np.float32)
    logits, value = predict(emb)
    root = grove.RootFnOutput(prior_logits=logits, value=value, embedding=emb)

    def grove_search():
        return grove.muzero_policy(None, 0, root, recurrent_fn, n).action_weights

    try:
        mctx_search = jax_policy(p, b, n)
    except ImportError as e:
        mctx_search = None
        print(json.dumps({"mctx": f"skipped: {e}"}))
    rows = []
    for r in range(args.rounds):
        grove_search()  # warm-up
        walls, callbacks, calls = [], [], 0
        for _ in range(args.repeats):
            timer.clear()
            t0 = time.perf_counter()
            grove_search()
            walls.append(time.perf_counter() - t0)
            callbacks.append(sum(timer))
            calls = len(timer)
        t_grove = statistics.median(walls)
        # Each search's own share (its wall time and the time inside its callbacks, paired),
        # the median over the round's searches.
        shares = [(w - c) / c for w, c in zip(walls, callbacks)]
        row = {
            "round": r, "batch": b, "sims": n,
            "grove_s": t_grove, "grove_sims_per_s": b * n / t_grove,
            "callback_s": statistics.median(callbacks), "waves": calls,
            "overhead_share": statistics.median(shares), "shares": shares,
        }
        if mctx_search is not None:
            t_mctx = timed(lambda: mctx_search(emb), args.repeats)
            row |= {"mctx_s": t_mctx, "mctx_sims_per_s": b * n / t_mctx, "grove_over_mctx": t_mctx / t_grove}
        rows.append(row)
        print(json.dumps(row), flush=True)
    shares = sorted(x for r in rows for x in r["shares"])
    lo, hi = median_interval(len(shares))
    below = sum(x < args.share_target for x in shares)
    summary = {
        "grove_sims_per_s": statistics.median(r["grove_sims_per_s"] for r in rows),
        "overhead_share": statistics.median(shares),
        # A distribution-free 95% interval of the median share over every timed search, and the
        # one-sided sign test of "the median share is below the target".
        "overhead_share_ci95": [shares[lo], shares[hi]],
        "searches": len(shares),
        "share_target": args.share_target,
        "searches_below_target": below,
        "sign_test_p": sign_test_p(below, len(shares)),
    }
    if mctx_search is not None:
        ratios = [r["grove_over_mctx"] for r in rows]
        summary |= {
            "mctx_sims_per_s": statistics.median(r["mctx_sims_per_s"] for r in rows),
            "grove_over_mctx_median": statistics.median(ratios),
            "grove_over_mctx_min": min(ratios), "grove_over_mctx_max": max(ratios),
            "best_over_best": min(r["mctx_s"] for r in rows) / min(r["grove_s"] for r in rows),
        }
    print(json.dumps({"summary": summary}))


if __name__ == "__main__":
    main()
