"""An mctx program ported to grove: `python examples/python/mctx_port.py [--require-mctx]`.

The program is mctx's usual loop body (a RootFnOutput, a recurrent_fn, muzero_policy and
gumbel_muzero_policy), written once over an array module `xp`: with `xp = numpy` and
`import grove as mctx` it runs on grove; with `xp = jax.numpy` and the real `mctx` it runs on
mctx. The model is a hashed MDP of 16 states and 4 actions (two-player: discount -1 on the moves
that go on), so both compute the same numbers and the visit counts can be compared root for root.
Where jax and mctx are installed (CI installs them) the two outputs are compared; with
`--require-mctx` their absence is an error.
"""

import argparse
import sys

import numpy as np

import grove

K, A, B, N = 16, 4, 64, 48


def tables(seed=0):
    rng = np.random.default_rng(seed)
    return {
        "next": rng.integers(0, K, size=(K, A)).astype(np.int32),
        "reward": rng.uniform(-1, 1, size=(K, A)).astype(np.float32),
        "discount": np.where(rng.uniform(size=(K, A)) < 0.15, 0.0, -1.0).astype(np.float32),
        "logits": rng.normal(size=(K, A)).astype(np.float32),
        "value": rng.uniform(-1, 1, size=K).astype(np.float32),
    }


def program(mctx, xp, params, roots):
    """The ported part: identical for mctx and grove but for `mctx` and `xp`."""

    def recurrent_fn(params, rng_key, action, embedding):
        i = embedding[:, 0].astype(xp.int32)
        j = params["next"][i, action]
        out = mctx.RecurrentFnOutput(
            reward=params["reward"][i, action],
            discount=params["discount"][i, action],
            prior_logits=params["logits"][j],
            value=params["value"][j],
        )
        return out, j[:, None].astype(xp.float32)

    root = mctx.RootFnOutput(
        prior_logits=params["logits"][roots],
        value=params["value"][roots],
        embedding=roots[:, None].astype(xp.float32),
    )
    invalid = (xp.arange(A)[None, :] == (roots % A)[:, None])  # one illegal root action each
    mz = mctx.muzero_policy(params, 0 if xp is np else _key(), root, recurrent_fn, N,
                            invalid_actions=invalid, dirichlet_fraction=0.0)
    gb = mctx.gumbel_muzero_policy(params, 0 if xp is np else _key(), root, recurrent_fn, N,
                                   invalid_actions=invalid, gumbel_scale=0.0)
    return (np.asarray(mz.search_tree.summary().visit_counts),
            np.asarray(gb.search_tree.summary().visit_counts), np.asarray(gb.action))


def _key():
    import jax

    return jax.random.PRNGKey(0)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--require-mctx", action="store_true")
    args = ap.parse_args()
    params = tables()
    roots = np.arange(B) % K
    mz, gb, action = program(grove, np, params, roots)
    assert (mz.sum(axis=1) == N).all() and (gb.sum(axis=1) == N).all()
    assert not mz[np.arange(B), roots % A].any(), "no visit to an invalid root action"
    print(f"grove: muzero_policy visits of root 0 {mz[0]}, gumbel action of root 0 {action[0]}")
    try:
        import jax.numpy as jnp
        import mctx
    except ImportError:
        if args.require_mctx:
            sys.exit("mctx and jax are required (--require-mctx) but are not installed")
        print("mctx is not installed here: grove's side ran alone")
        return
    jparams = {k: jnp.asarray(v) for k, v in params.items()}
    want_mz, want_gb, want_action = program(mctx, jnp, jparams, jnp.asarray(roots))
    differ_mz = int((mz != want_mz).any(axis=1).sum())
    differ_gb = int((gb != want_gb).any(axis=1).sum())
    print(f"against mctx {mctx.__version__}: muzero_policy {differ_mz} of {B} roots differ, "
          f"gumbel_muzero_policy {differ_gb}, gumbel actions equal on "
          f"{int((action == want_action).sum())} of {B}")
    # mctx breaks near-ties with 1e-7 noise (tests/mctx.rs): allow 2% of the roots.
    assert differ_mz <= 0.02 * B and differ_gb <= 0.02 * B


if __name__ == "__main__":
    main()
