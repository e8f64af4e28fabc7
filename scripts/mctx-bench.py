#!/usr/bin/env python3
"""mctx's muzero_policy with the same three networks as `grove bench --model muzero`, on this CPU.

The networks are grove's `MuZeroModel` (src/model/muzero.rs) in JAX, with the same sizes:
representation O -> h -> E (ReLU, tanh), dynamics (E + A) -> h -> h -> E (tanh) and reward,
prediction E -> h -> h -> A logits and value; E = 32 (`bench::MUZERO_EMBEDDING`). The weights
are random (speed does not depend on them). One JSON line per round on stdout:
{"impl": "mctx", "batch", "sims", "hidden", "median_s", "sims_per_s"}. The search runs jitted,
after a warm-up call that compiles it.

    python3 scripts/mctx-bench.py --obs 4 --actions 2 --batch 1024 --sims 32 --hidden 256
"""

import argparse
import json
import time

import jax
import jax.numpy as jnp
import mctx


def dense(key, inp, out):
    bound = 1.0 / inp ** 0.5
    kw, kb = jax.random.split(key)
    return (jax.random.uniform(kw, (inp, out), minval=-bound, maxval=bound),
            jax.random.uniform(kb, (out,), minval=-bound, maxval=bound))


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--obs", type=int, default=4)
    ap.add_argument("--actions", type=int, default=2)
    ap.add_argument("--embedding", type=int, default=32)
    ap.add_argument("--hidden", type=int, default=256)
    ap.add_argument("--batch", type=int, default=1024)
    ap.add_argument("--sims", type=int, default=32)
    ap.add_argument("--repeats", type=int, default=5)
    args = ap.parse_args()
    o, e, h, a = args.obs, args.embedding, args.hidden, args.actions
    keys = jax.random.split(jax.random.PRNGKey(0), 10)
    dims = [(o, h), (h, e), (e + a, h), (h, h), (h, e), (h, 1), (e, h), (h, h), (h, a), (h, 1)]
    params = [dense(k, i, j) for k, (i, j) in zip(keys, dims)]

    def lin(p, x):
        return x @ p[0] + p[1]

    def represent(params, obs):
        x = jax.nn.relu(lin(params[0], obs))
        return jnp.tanh(lin(params[1], x))

    def predict(params, s):
        x = jax.nn.relu(lin(params[6], s))
        x = jax.nn.relu(lin(params[7], x))
        return lin(params[8], x), lin(params[9], x)[:, 0]

    def recurrent_fn(params, key, action, s):
        del key
        x = jnp.concatenate([s, jax.nn.one_hot(action, a)], axis=1)
        x = jax.nn.relu(lin(params[2], x))
        x = jax.nn.relu(lin(params[3], x))
        nxt = jnp.tanh(lin(params[4], x))
        reward = lin(params[5], x)[:, 0]
        logits, value = predict(params, nxt)
        out = mctx.RecurrentFnOutput(reward=reward, discount=jnp.ones_like(reward),
                                     prior_logits=logits, value=value)
        return out, nxt

    # The roots' embeddings are computed once, outside the timed search, as grove's bench does.
    @jax.jit
    def search(params, key, s):
        logits, value = predict(params, s)
        root = mctx.RootFnOutput(prior_logits=logits, value=value, embedding=s)
        return mctx.muzero_policy(params, key, root, recurrent_fn, num_simulations=args.sims)

    obs = jax.random.normal(jax.random.PRNGKey(1), (args.batch, o))
    roots = jax.block_until_ready(jax.jit(represent)(params, obs))
    key = jax.random.PRNGKey(2)
    jax.block_until_ready(search(params, key, roots).action)  # compiles
    times = []
    for _ in range(args.repeats):
        t0 = time.perf_counter()
        jax.block_until_ready(search(params, key, roots).action)
        times.append(time.perf_counter() - t0)
    times.sort()
    med = times[len(times) // 2]
    print(json.dumps({"impl": "mctx", "batch": args.batch, "sims": args.sims, "hidden": h,
                      "median_s": med, "min_s": times[0], "max_s": times[-1],
                      "sims_per_s": args.batch * args.sims / med}))


if __name__ == "__main__":
    main()
