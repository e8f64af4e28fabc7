#!/usr/bin/env python3
"""grove against mctx on hashed MDPs: writes the cases that tests/mctx.rs checks grove against.

Each case is a random MDP given by tables (K states, A actions: next state, reward, discount,
prior logits, value), searched from B roots by mctx's `muzero_policy` (no Dirichlet noise) and
`gumbel_muzero_policy` (no Gumbel noise, so both searches are deterministic), with the embedding
being the state's index. The tables, the roots, the root masks and mctx's root visit counts,
action weights and actions go into one JSON file per case; `cargo test --test mctx` searches the
same tables with grove's `TableModel` (`muzero` preset, and `gumbel` with mctx's constants) and
compares.

Cases: single-player (discount 0.97, a few transitions ending the episode), two-player zero-sum
(discount -1), and masked roots (mctx's `invalid_actions`). In OUT_DIR/stochastic: hashed
stochastic MDPs (afterstates, C chance outcomes with random logits) searched by mctx's
`stochastic_muzero_policy` (no Dirichlet noise), which `tests/chance.rs` searches with grove's
`TableChanceModel` (the `muzero` preset with `chance = { select = "lagging", backup = "mean" }`).

    python3 scripts/mctx-check.py OUT_DIR      # needs jax and mctx (pip install mctx)

CI runs it into a fresh folder and then `GROVE_MCTX_CASES=OUT_DIR cargo test --test mctx`; the
committed cases (tests/data/mctx) were written by it with mctx 0.0.71 and jax 0.10.2 on CPU (each
case records its versions).
"""

import importlib.metadata
import json
import os
import sys

import jax
import jax.numpy as jnp
import mctx
import numpy as np


def make_case(seed, k, a, b, sims, kind):
    rng = np.random.default_rng(seed)
    nxt = rng.integers(0, k, size=(k, a)).astype(np.int32)
    reward = rng.normal(size=(k, a)).astype(np.float32)
    if kind == "two-player":
        discount = np.full((k, a), -1.0, np.float32)
    else:
        discount = np.full((k, a), 0.97, np.float32)
    # A few transitions end the episode.
    ends = rng.random(size=(k, a)) < 0.05
    discount[ends] = 0.0
    logits = (1.5 * rng.normal(size=(k, a))).astype(np.float32)
    value = rng.normal(size=(k,)).astype(np.float32)
    roots = rng.integers(0, k, size=(b,)).astype(np.int32)
    invalid = np.zeros((b, a), bool)
    if kind == "masked":
        invalid = rng.random(size=(b, a)) < 0.4
        invalid[np.arange(b), rng.integers(0, a, size=b)] = False  # one legal action at least
    return dict(nxt=nxt, reward=reward, discount=discount, logits=logits, value=value,
                roots=roots, invalid=invalid, sims=sims, kind=kind, seed=seed)


def run_mctx(c):
    nxt, reward, discount = map(jnp.asarray, (c["nxt"], c["reward"], c["discount"]))
    logits, value = jnp.asarray(c["logits"]), jnp.asarray(c["value"])

    def recurrent_fn(params, key, action, embedding):
        del params, key
        n = nxt[embedding, action]
        out = mctx.RecurrentFnOutput(
            reward=reward[embedding, action],
            discount=discount[embedding, action],
            prior_logits=logits[n],
            value=value[n],
        )
        return out, n

    roots = jnp.asarray(c["roots"])
    root = mctx.RootFnOutput(prior_logits=logits[roots], value=value[roots], embedding=roots)
    invalid = jnp.asarray(c["invalid"]) if c["kind"] == "masked" else None
    key = jax.random.PRNGKey(c["seed"])
    mz = mctx.muzero_policy(
        params=(), rng_key=key, root=root, recurrent_fn=recurrent_fn,
        num_simulations=c["sims"], invalid_actions=invalid, dirichlet_fraction=0.0,
        temperature=1.0)
    gz = mctx.gumbel_muzero_policy(
        params=(), rng_key=key, root=root, recurrent_fn=recurrent_fn,
        num_simulations=c["sims"], invalid_actions=invalid, gumbel_scale=0.0,
        max_num_considered_actions=16)
    visits = lambda out: np.asarray(out.search_tree.summary().visit_counts).astype(int)
    return {
        "muzero_visits": visits(mz).tolist(),
        "gumbel_visits": visits(gz).tolist(),
        "gumbel_action": np.asarray(gz.action).astype(int).tolist(),
        "gumbel_weights": np.asarray(gz.action_weights).astype(float).tolist(),
    }


def make_stochastic_case(seed, k, a, c, b, sims):
    rng = np.random.default_rng(seed)
    ka = 2 * k  # afterstates
    after = rng.integers(0, ka, size=(k, a)).astype(np.int32)
    chance = (1.5 * rng.normal(size=(ka, c))).astype(np.float32)  # logits
    nxt = rng.integers(0, k, size=(ka, c)).astype(np.int32)
    reward = rng.normal(size=(ka, c)).astype(np.float32)
    discount = np.full((ka, c), 0.97, np.float32)
    discount[rng.random(size=(ka, c)) < 0.05] = 0.0
    logits = (1.5 * rng.normal(size=(k, a))).astype(np.float32)
    value = rng.normal(size=(k,)).astype(np.float32)
    after_value = rng.normal(size=(ka,)).astype(np.float32)
    roots = rng.integers(0, k, size=(b,)).astype(np.int32)
    return dict(after=after, chance=chance, nxt=nxt, reward=reward, discount=discount,
                logits=logits, value=value, after_value=after_value, roots=roots, sims=sims,
                seed=seed, a=a, c=c)


def run_stochastic(c):
    after, chance, nxt = map(jnp.asarray, (c["after"], c["chance"], c["nxt"]))
    reward, discount = jnp.asarray(c["reward"]), jnp.asarray(c["discount"])
    logits, value = jnp.asarray(c["logits"]), jnp.asarray(c["value"])
    after_value = jnp.asarray(c["after_value"])

    def decision_fn(params, key, action, embedding):
        del params, key
        x = after[embedding, action]
        return mctx.DecisionRecurrentFnOutput(
            chance_logits=chance[x], afterstate_value=after_value[x]), x

    def chance_fn(params, key, outcome, afterstate):
        del params, key
        n = nxt[afterstate, outcome]
        return mctx.ChanceRecurrentFnOutput(
            action_logits=logits[n], value=value[n],
            reward=reward[afterstate, outcome], discount=discount[afterstate, outcome]), n

    roots = jnp.asarray(c["roots"])
    root = mctx.RootFnOutput(prior_logits=logits[roots], value=value[roots], embedding=roots)
    out = mctx.stochastic_muzero_policy(
        params=(), rng_key=jax.random.PRNGKey(c["seed"]), root=root,
        decision_recurrent_fn=decision_fn, chance_recurrent_fn=chance_fn,
        num_simulations=c["sims"], dirichlet_fraction=0.0, temperature=1.0)
    visits = np.asarray(out.search_tree.summary().visit_counts).astype(int)
    return {"visits": visits.tolist()}


def write_stochastic(out):
    os.makedirs(os.path.join(out, "stochastic"), exist_ok=True)
    for seed, k, a, c, b, sims in [(41, 64, 4, 3, 32, 32), (42, 200, 6, 5, 48, 64),
                                   (43, 100, 3, 8, 48, 50)]:
        case = make_stochastic_case(seed, k, a, c, b, sims)
        res = run_stochastic(case)
        doc = {
            "seed": seed,
            "simulations": sims,
            "mctx": importlib.metadata.version("mctx"),
            "jax": importlib.metadata.version("jax"),
            "table": {
                "actions": a,
                "outcomes": c,
                "after": case["after"].reshape(-1).tolist(),
                "reward": [0.0] * (k * a),
                "chance": case["chance"].reshape(-1).astype(float).tolist(),
                "chance_logits": True,
                "next": case["nxt"].reshape(-1).tolist(),
                "outcome_reward": case["reward"].reshape(-1).astype(float).tolist(),
                "discount": case["discount"].reshape(-1).astype(float).tolist(),
                "logits": case["logits"].reshape(-1).astype(float).tolist(),
                "value": case["value"].astype(float).tolist(),
                "after_value": case["after_value"].astype(float).tolist(),
            },
            "roots": case["roots"].tolist(),
            **res,
        }
        path = os.path.join(out, "stochastic", f"stochastic-{seed}.json")
        with open(path, "w") as f:
            json.dump(doc, f)
        print(f"{path}: B = {b}, K = {k}, A = {a}, C = {c}, n = {sims}")


def main():
    out = sys.argv[1] if len(sys.argv) > 1 else "tests/data/mctx"
    os.makedirs(out, exist_ok=True)
    cases = [
        ("single", 11, 64, 4, 32, 32),
        ("single", 12, 200, 6, 48, 64),
        ("two-player", 21, 64, 3, 32, 32),
        ("two-player", 22, 200, 7, 48, 50),
        ("masked", 31, 64, 5, 32, 32),
        ("masked", 32, 200, 8, 48, 64),
    ]
    for kind, seed, k, a, b, sims in cases:
        c = make_case(seed, k, a, b, sims, kind)
        res = run_mctx(c)
        doc = {
            "kind": kind,
            "seed": seed,
            "simulations": sims,
            "mctx": importlib.metadata.version("mctx"),
            "jax": importlib.metadata.version("jax"),
            "table": {
                "actions": a,
                "next": c["nxt"].reshape(-1).tolist(),
                "reward": c["reward"].reshape(-1).astype(float).tolist(),
                "discount": c["discount"].reshape(-1).astype(float).tolist(),
                "logits": c["logits"].reshape(-1).astype(float).tolist(),
                "value": c["value"].astype(float).tolist(),
            },
            "roots": c["roots"].tolist(),
            "legal": (~c["invalid"]).reshape(-1).tolist() if kind == "masked" else None,
            **res,
        }
        path = os.path.join(out, f"{kind}-{seed}.json")
        with open(path, "w") as f:
            json.dump(doc, f)
        print(f"{path}: B = {b}, K = {k}, A = {a}, n = {sims}")
    write_stochastic(out)


if __name__ == "__main__":
    main()
