"""Junk into every entry point: each call returns or raises an ordinary Python exception, and
the objects stay usable (no crash, no panic, no hang)."""

import numpy as np
import pytest

import grove

JUNK = [
    None,
    0,
    -1,
    2**70,
    1.5,
    float("nan"),
    "cartpole",
    "",
    b"\x00\xff",
    [],
    [[]],
    [1, 2, 3],
    [[0.0] * 4] * 3,
    {"a": 1},
    object(),
    np.zeros(0),
    np.zeros((3, 4), np.float32),
    np.zeros((3, 4), np.float64),
    np.zeros((3, 4), np.complex64),
    np.zeros((3, 4, 1), np.float32),
    np.full((3, 4), np.nan, np.float32),
    np.full((3, 4), np.inf, np.float32),
    np.full((3, 4), 1e38, np.float32),
    np.zeros(3, np.int64),
    np.array([0, 1, 5]),
    np.array([-1, 0, 1]),
    np.array([True, False, True]),
    np.array(["a", "b", "c"]),
    np.array([object(), None, 1], dtype=object),
    np.zeros((4, 3), np.float32).T,
    np.arange(12, dtype=np.float32).reshape(3, 4)[:, ::-1],
]


def call(f, *args):
    try:
        f(*args)
    except Exception:  # noqa: BLE001 - any ordinary exception is a fine answer to junk
        pass


@pytest.mark.parametrize("junk", JUNK, ids=[f"junk{i}" for i in range(len(JUNK))])
def test_junk_never_crashes(junk):
    envs = grove.make_vec("cartpole", 3, seed=0)
    envs.reset()
    planner = grove.Planner("cartpole", trees=3, simulations=4)
    mlp = grove.Planner("cartpole", trees=3, simulations=4, evaluator="mlp", hidden=8)
    states = envs.get_state()
    call(envs.step, junk)
    call(envs.set_state, junk)
    call(envs.observe, junk)
    call(lambda: envs.reset(seed=junk))
    call(lambda: envs.reset(options={"reset_mask": junk}))
    call(grove.make_vec, junk, 2)
    call(grove.make_vec, "cartpole", junk)
    call(planner.plan, junk)
    call(planner.set_roots, junk)
    call(planner.set_roots, states, junk)
    call(planner.advance, junk)
    call(planner.advance, np.zeros(3, np.int64), junk, junk)
    call(mlp.set_weights, junk)
    call(mlp.load_weights, junk)
    call(grove.read_weights, junk)
    call(lambda: grove.Planner("cartpole", trees=3, simulations=junk))
    call(lambda: grove.Planner("cartpole", trees=3, config=junk))
    call(lambda: grove.Planner("cartpole", trees=3, evaluator=junk))
    call(lambda: grove.Planner("cartpole", trees=3, keys=junk))
    call(lambda: grove.Planner(junk, trees=3))
    # A Python evaluator returning junk.
    bad = grove.Planner("cartpole", trees=3, simulations=4, evaluator=lambda obs: (junk, junk))
    call(bad.plan, states)
    bad2 = grove.Planner("cartpole", trees=3, simulations=4, evaluator=lambda obs: junk)
    call(bad2.plan, states)
    # Everything still works.
    r = planner.plan(states)
    assert r.visit_counts.sum() == 12
    planner.advance(r.action)
    envs.step(np.zeros(3, np.int64))
    assert mlp.plan(states).visit_counts.sum() == 12


def test_make_vec_without_gymnasium(tmp_path):
    """Where Gymnasium is not installed, make_vec has small stand-in spaces with the same API."""
    import subprocess
    import sys

    code = (
        "import sys; sys.modules['gymnasium'] = None\n"
        "import grove, numpy as np\n"
        "e = grove.make_vec('acrobot', 2, seed=0)\n"
        "obs, info = e.reset()\n"
        "assert obs.shape == (2, 6) and info == {}\n"
        "assert e.single_action_space.n == 3 and e.single_observation_space.shape == (6,)\n"
        "assert e.metadata['autoreset_mode'] == 'next-step'\n"
        "a = e.action_space.sample()\n"
        "assert e.action_space.contains(a) and a.shape == (2,)\n"
        "out = e.step(a)\n"
        "assert e.single_observation_space.contains(out[0][0])\n"
        "print('ok')\n"
    )
    # From another folder: `-c` puts the current one on sys.path (here, the source package).
    done = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, cwd=tmp_path
    )
    assert done.returncode == 0 and done.stdout.strip() == "ok", done.stderr
