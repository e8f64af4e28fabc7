"""grove.Planner: the same results as the Rust planner on the same roots, a numpy MLP as a Python
evaluator against the built-in network, errors from evaluators, bad input, the GIL and Ctrl-C."""

import json
import signal
import subprocess
import threading
import time

import numpy as np
import pytest

import grove
from conftest import reference_binary


def roots(env, b, seed):
    envs = grove.make_vec(env, b)
    envs.reset(seed=seed)
    return envs.get_state()


def numpy_mlp(weights, dtype=np.float32):
    """grove's two-headed network written in numpy (PyTorch's nn.Linear layout: y = x W^T + b)."""
    w = {k: np.asarray(v, dtype) for k, v in weights.items()}

    def elu(x):
        return np.where(x > 0, x, np.expm1(np.minimum(x, 0)))

    def forward(obs):
        h = elu(obs.astype(dtype) @ w["l1.weight"].T + w["l1.bias"])
        h = elu(h @ w["l2.weight"].T + w["l2.bias"])
        logits = h @ w["policy.weight"].T + w["policy.bias"]
        values = (h @ w["value.weight"].T + w["value.bias"])[:, 0]
        z = np.exp(logits - logits.max(axis=1, keepdims=True))
        return z / z.sum(axis=1, keepdims=True), values

    return forward


CASES = [
    # env, preset, evaluator, trees (<= 8 runs on the calling thread, more on the pool), n
    ("cartpole", "thesis", "mlp", 16, 32),
    ("cartpole", "uct", "rollout", 5, 24),
    ("acrobot", "grove", "uniform", 12, 16),
    ("mountaincar", "original", "mlp", 3, 40),
    ("racecar", "thesis", "rollout", 9, 16),
]


@pytest.mark.parametrize("env,preset,evaluator,b,n", CASES, ids=[f"{c[0]}-{c[2]}" for c in CASES])
def test_planner_matches_the_rust_planner(env, preset, evaluator, b, n):
    """The same request through grove.Planner and through a separate Rust process
    (examples/plan_reference.rs, grove::Planner used directly): three decisions with tree reuse,
    every array equal to the bit."""
    binary = reference_binary()
    states = roots(env, b, seed=b + n)
    keys = [1000 + 7 * t for t in range(b)]
    request = {
        "env": env,
        "preset": preset,
        "simulations": n,
        "evaluator": evaluator,
        "hidden": 32,
        "net_seed": 5,
        "rollout_depth": 20,
        "keys": keys,
        "roots": states.tolist(),
        "decisions": 3,
    }
    out = subprocess.run(
        [str(binary)], input=json.dumps(request), capture_output=True, text=True, check=True
    )
    rust = json.loads(out.stdout)["decisions"]
    planner = grove.Planner(
        env,
        preset,
        simulations=n,
        evaluator=evaluator,
        hidden=32,
        net_seed=5,
        rollout_depth=20,
        keys=keys,
    )
    assert planner.trees == b
    for d, want in enumerate(rust):
        r = planner.plan(states) if d == 0 else planner.plan()
        f32 = lambda x: np.array(x, dtype=np.float32)  # noqa: E731
        np.testing.assert_array_equal(r.action, want["action"], err_msg=f"decision {d}")
        np.testing.assert_array_equal(r.visit_counts, want["visits"])
        np.testing.assert_array_equal(r.policy, f32(want["policy"]))
        np.testing.assert_array_equal(r.q, f32(want["q"]))
        np.testing.assert_array_equal(r.prior, f32(want["prior"]))
        np.testing.assert_array_equal(r.root_value, f32(want["root_value"]))
        np.testing.assert_array_equal(r.simulations, want["simulations"])
        step = planner.advance(r.action)
        np.testing.assert_array_equal(step.next_states, f32(want["next_states"]))
        np.testing.assert_array_equal(step.rewards, f32(want["rewards"]))
        np.testing.assert_array_equal(step.terminated, want["terminated"])
        np.testing.assert_array_equal(step.reused, want["reused"])
    assert planner.decisions.tolist() == [3] * b


@pytest.mark.parametrize("env", ["cartpole", "acrobot", "mountaincar"])
def test_numpy_mlp_evaluator_matches_the_builtin_network(env):
    """A numpy MLP with the built-in network's weights, as a Python evaluator: the same visit
    counts on every tree over three decisions with tree reuse (64 trees, n = 32)."""
    b = 64
    builtin = grove.Planner(env, trees=b, simulations=32, evaluator="mlp", hidden=64, net_seed=2)
    calls = []

    def forward(obs):
        assert obs.dtype == np.float32 and obs.shape[1] == builtin.obs_size
        calls.append(len(obs))
        return numpy_mlp(builtin.weights())(obs)

    python = grove.Planner(env, trees=b, simulations=32, evaluator=forward)
    assert python.evaluator.startswith("python:")
    states = roots(env, b, seed=4)
    for d in range(3):
        a = builtin.plan(states) if d == 0 else builtin.plan()
        p = python.plan(states) if d == 0 else python.plan()
        np.testing.assert_array_equal(p.visit_counts, a.visit_counts, err_msg=f"decision {d}")
        np.testing.assert_array_equal(p.action, a.action)
        np.testing.assert_allclose(p.prior, a.prior, rtol=1e-5, atol=1e-6)
        np.testing.assert_allclose(p.root_value, a.root_value, rtol=1e-4, atol=1e-5)
        builtin.advance(a.action)
        python.advance(a.action)
    # Once per wave for all trees: the roots, then one call per simulation (32 per search).
    assert len(calls) <= 1 + 3 * 32 and max(calls) <= b


def test_weights_round_trip(tmp_path):
    p = grove.Planner("cartpole", trees=4, evaluator="mlp", hidden=16, net_seed=1)
    w = p.weights()
    assert {k: v.shape for k, v in w.items()} == {
        "l1.weight": (16, 4),
        "l1.bias": (16,),
        "l2.weight": (16, 16),
        "l2.bias": (16,),
        "policy.weight": (2, 16),
        "policy.bias": (2,),
        "value.weight": (1, 16),
        "value.bias": (1,),
    }
    path = tmp_path / "net.safetensors"
    grove.write_weights(path, {k: v * 2 for k, v in w.items()})
    back = grove.read_weights(path)
    for k in w:
        np.testing.assert_array_equal(back[k], w[k] * 2)
    states = roots("cartpole", 4, seed=0)
    before = p.plan(states).prior
    p.load_weights(path)
    for k in w:
        np.testing.assert_array_equal(p.weights()[k], w[k] * 2)
    assert not np.array_equal(p.plan(states).prior, before)
    # From a file, the hidden width is read from it.
    q = grove.Planner("cartpole", trees=4, weights=path)
    assert q.evaluator == "mlp"
    np.testing.assert_array_equal(q.plan(states).prior, p.plan(states).prior)
    # set_weights takes float64 too (converted).
    p.set_weights({k: v.astype(np.float64) for k, v in w.items()})
    np.testing.assert_array_equal(p.plan(states).prior, before)


def test_evaluator_exception_comes_back_and_the_planner_stays_usable():
    boom = RuntimeError("the network fell over")
    state = {"raise": True}

    def flaky(obs):
        if state["raise"] and len(obs) > 0:
            raise boom
        return np.full((len(obs), 2), 0.5, np.float32), np.zeros(len(obs), np.float32)

    for b in (3, 32):  # the calling thread, and the pool
        p = grove.Planner("cartpole", trees=b, simulations=8, evaluator=flaky)
        states = roots("cartpole", b, seed=1)
        state["raise"] = True
        with pytest.raises(RuntimeError) as info:
            p.plan(states)
        assert info.value is boom
        with pytest.raises(ValueError, match="no root states"):
            p.plan()  # mid-search trees need fresh roots
        state["raise"] = False
        r = p.plan(states)
        assert r.visit_counts.sum() == b * 8


@pytest.mark.parametrize(
    "output,error,words",
    [
        (lambda l: (np.ones((l, 3)), np.zeros(l)), ValueError, r"\[L, A\] = \[\d+, 2\]"),
        (lambda l: (np.ones((l, 2)) / 2, np.zeros((l, 1))), ValueError, r"\[L\] = \[\d+\]"),
        (lambda l: (np.ones((l, 2), np.int64), np.zeros(l)), ValueError, "dtype"),
        (lambda l: np.ones((l, 2)), TypeError, r"must return \(priors"),
        (lambda l: None, TypeError, r"must return \(priors"),
        (lambda l: (np.ones((l, 2)) / 2, np.full(l, np.nan)), ValueError, "non-finite"),
        (lambda l: (-np.ones((l, 2)), np.zeros(l)), ValueError, "non-finite|>= 0"),
        (lambda l: ("ab", np.zeros(l)), ValueError, "priors"),
    ],
)
def test_bad_evaluator_outputs_raise(output, error, words):
    p = grove.Planner("cartpole", trees=4, simulations=4, evaluator=lambda obs: output(len(obs)))
    with pytest.raises(error, match=words):
        p.plan(roots("cartpole", 4, seed=0))


def test_evaluator_states_input():
    seen = []

    def f(x):
        seen.append(x.shape)
        return np.full((len(x), 3), 1 / 3, np.float32), np.zeros(len(x), np.float32)

    p = grove.Planner("acrobot", trees=2, simulations=4, evaluator=f, evaluator_input="states")
    p.plan(roots("acrobot", 2, seed=0))
    assert all(s[1] == 4 for s in seen)  # S = 4 (O = 6)


def test_bad_arguments_raise():
    states = roots("cartpole", 4, seed=0)
    with pytest.raises(ValueError, match="valid names"):
        grove.Planner("cartpol")
    with pytest.raises(ValueError, match="valid presets"):
        grove.Planner("cartpole", preset="thesys")
    with pytest.raises(ValueError, match="backend"):
        grove.Planner("cartpole", backend="tpu")
    with pytest.raises(ValueError, match="evaluator `mpl`"):
        grove.Planner("cartpole", evaluator="mpl")
    with pytest.raises(TypeError, match="callable"):
        grove.Planner("cartpole", evaluator=42)
    with pytest.raises(ValueError, match="trees"):
        grove.Planner("cartpole", trees=0)
    with pytest.raises(OverflowError):
        grove.Planner("cartpole", trees=-3)
    with pytest.raises(ValueError, match="simulations"):
        grove.Planner("cartpole", simulations=0)
    with pytest.raises(ValueError, match="available"):
        grove.Planner("cartpole", trees=1 << 23, simulations=1 << 19)
    with pytest.raises(ValueError, match="unknown field"):
        grove.Planner("cartpole", config={"tree_reuse": True, "bogus": 1})
    with pytest.raises(ValueError, match="gamma"):
        grove.Planner("cartpole", config={"gamma": 2.0})
    with pytest.raises(ValueError, match="keys"):
        grove.Planner("cartpole", trees=3, keys=[1, 2])
    with pytest.raises(ValueError, match="activation"):
        grove.Planner("cartpole", evaluator="mlp", activation="gelu")
    with pytest.raises(ValueError, match="evaluator_input"):
        grove.Planner("cartpole", evaluator=lambda x: x, evaluator_input="pixels")
    p = grove.Planner("cartpole", trees=4, simulations=4)
    with pytest.raises(ValueError, match="no root states"):
        p.plan()
    with pytest.raises(ValueError, match="no root states"):
        p.advance(np.zeros(4, np.int64))
    with pytest.raises(ValueError, match=r"\[B, S\] = \[4, 4\]"):
        p.plan(states[:3])
    with pytest.raises(ValueError, match="float32"):
        p.plan(states.astype(np.float64))
    with pytest.raises(ValueError, match="could not convert|float32"):
        p.plan("not states")
    r = p.plan(states)
    with pytest.raises(ValueError, match="out of range"):
        p.advance(np.array([0, 1, 2, 0]))
    with pytest.raises(ValueError, match=r"shape \[4\]"):
        p.advance(r.action[:2])
    with pytest.raises(ValueError, match="go together"):
        p.advance(r.action, reset_mask=np.ones(4, bool))
    with pytest.raises(ValueError, match="not the built-in network"):
        p.load_weights("x.safetensors")
    with pytest.raises(ValueError, match="not the built-in network"):
        p.weights()
    with pytest.raises(IndexError):
        r.tree(4)
    row = r.tree(1)
    assert row["visit_counts"] == r.visit_counts[1].tolist() and row["action"] == r.action[1]
    with pytest.raises(ValueError, match="weights= loads the built-in network"):
        grove.Planner("cartpole", evaluator="uniform", weights="x.safetensors")
    m = grove.Planner("cartpole", trees=4, evaluator="mlp", hidden=8)
    with pytest.raises(FileNotFoundError, match="no such weights file"):
        m.load_weights("/nonexistent/weights.safetensors")
    acro = grove.Planner("acrobot", trees=1, evaluator="mlp", hidden=8)
    with pytest.raises(KeyError, match="l1.weight"):
        m.set_weights({})
    with pytest.raises(ValueError, match=r"\[8, 4\]"):
        m.set_weights(acro.weights())
    # Everything above left the planners usable.
    np.testing.assert_array_equal(p.plan(states).visit_counts.sum(axis=1), [4] * 4)


def test_load_weights_of_another_environment_raises(tmp_path):
    acro = grove.Planner("acrobot", trees=1, evaluator="mlp", hidden=8)
    path = tmp_path / "acrobot.safetensors"
    grove.write_weights(path, acro.weights())
    m = grove.Planner("cartpole", trees=1, evaluator="mlp", hidden=8)
    with pytest.raises(ValueError, match="hidden size or environment differ"):
        m.load_weights(path)
    with pytest.raises(ValueError, match="another environment"):
        grove.Planner("cartpole", weights=path)


def test_advance_reset_mask_and_set_roots():
    b = 6
    p = grove.Planner("cartpole", trees=b, simulations=16)
    states = roots("cartpole", b, seed=3)
    r = p.plan(states)
    fresh = roots("cartpole", b, seed=9)
    mask = np.array([True, False] * 3)
    step = p.advance(r.action, reset_mask=mask, reset_states=fresh)
    assert step.next_states.shape == (b, 4) and step.reused.all()
    r2 = p.plan()
    # Reset trees start from 0 visits (16 after the search); reused ones keep their subtree's.
    totals = r2.visit_counts.sum(axis=1)
    assert (totals[mask] == 16).all() and (totals[~mask] > 16).all()
    p.set_roots(fresh, mask=~mask)
    assert (p.plan().visit_counts.sum(axis=1)[~mask] == 16).all()


def test_adaptive_simulations_give_per_tree_budgets():
    sims = {"kind": "adaptive", "n_base": 8, "n_min": 4, "n_max": 32,
            "baseline": {"kind": "all-history"}}
    p = grove.Planner("racecar", trees=32, simulations=sims, evaluator="rollout", rollout_depth=30)
    states = roots("racecar", 32, seed=2)
    seen = set()
    for d in range(4):
        r = p.plan(states) if d == 0 else p.plan()
        assert ((r.simulations >= 8) & (r.simulations <= 40)).all()
        seen.update(r.simulations.tolist())
        p.advance(r.action)
    assert p.simulations == 40 and len(seen) > 1


def test_set_budgets_gives_each_tree_its_own_simulations():
    states = roots("cartpole", 4, seed=3)
    for preset in ["thesis", "gumbel"]:
        p = grove.Planner("cartpole", preset=preset, trees=4, simulations=16)
        p.set_budgets(np.array([2, 0, 9, 40]))
        r = p.plan(states)
        assert r.simulations.tolist() == [2, 16, 9, 40]
        assert r.visit_counts.sum(axis=1).tolist() == [2, 16, 9, 40]
        p.set_budgets([0, 0, 0, 0])
        assert p.plan(states).simulations.tolist() == [16] * 4
    with pytest.raises(ValueError, match=r"budgets"):
        p.set_budgets(np.array([1, 2]))
    with pytest.raises(ValueError, match=r"budgets\[0\] = -1"):
        p.set_budgets(np.array([-1, 0, 0, 0]))


def test_the_gil_is_released_during_plan():
    """A second Python thread runs while a search is in progress (each search takes about 40 ms
    on 2 cores, so the ticker gets dozens of turns if the GIL is released and almost none if not)."""
    p = grove.Planner("cartpole", trees=256, simulations=256, evaluator="rollout",
                      rollout_depth=100)
    states = roots("cartpole", 256, seed=0)
    p.plan(states)
    done = threading.Event()
    ticks = []

    def count():
        while not done.is_set():
            ticks.append(time.perf_counter())
            time.sleep(0.001)

    t = threading.Thread(target=count)
    t0 = time.perf_counter()
    t.start()
    p.plan(states)
    p.plan(states)
    elapsed = time.perf_counter() - t0
    done.set()
    t.join()
    assert elapsed > 0.02
    assert len(ticks) >= 5, (len(ticks), elapsed)


def _interrupt_after(seconds):
    timer = threading.Timer(seconds, signal.raise_signal, args=(signal.SIGINT,))
    timer.start()
    return timer


def test_ctrl_c_stops_a_long_search(sigint_raises):
    """SIGINT during plan raises KeyboardInterrupt soon after (the search stops after its
    current wave), for a Python evaluator and a built-in one; the planner is usable after."""

    def slow(obs):
        time.sleep(0.01)
        return np.full((len(obs), 2), 0.5, np.float32), np.zeros(len(obs), np.float32)

    for evaluator, b, n in ((slow, 4, 2000), ("rollout", 1024, 512)):
        p = grove.Planner("cartpole", trees=b, simulations=n, evaluator=evaluator,
                          rollout_depth=400)
        states = roots("cartpole", b, seed=0)
        timer = _interrupt_after(0.3)
        t0 = time.perf_counter()
        with pytest.raises(KeyboardInterrupt):
            p.plan(states)
        took = time.perf_counter() - t0
        timer.join()
        assert took < 3.0, took
        small = grove.Planner("cartpole", trees=b, simulations=2, evaluator=evaluator)
        assert small.plan(states).visit_counts.sum() == 2 * b


def test_help_reads_well():
    doc = grove.Planner.__doc__
    for words in ("[B, S]", "plan(states)", "advance(actions)", "evaluator", "simulations"):
        assert words in doc
    assert "[B, A]" in grove.PlanResult.__doc__
    assert "reset_mask" in grove.Planner.advance.__doc__
    assert "float32" in grove.Planner.plan.__doc__
    assert "get_state" in grove.VectorEnv.__doc__
    import pydoc

    text = pydoc.render_doc(grove.Planner, renderer=pydoc.plaintext)
    assert "load_weights" in text and "visit_counts" in pydoc.render_doc(
        grove.PlanResult, renderer=pydoc.plaintext
    )


def test_one_planner_in_two_threads_is_refused_not_deadlocked():
    release = threading.Event()

    def slow(obs):
        release.wait(5)
        return np.full((len(obs), 2), 0.5, np.float32), np.zeros(len(obs), np.float32)

    p = grove.Planner("cartpole", trees=2, simulations=2, evaluator=slow)
    states = roots("cartpole", 2, seed=0)
    t = threading.Thread(target=p.plan, args=(states,))
    t.start()
    time.sleep(0.2)
    with pytest.raises(RuntimeError, match="busy"):
        p.plan(states)
    release.set()
    t.join(10)
    assert not t.is_alive()
    assert p.plan(states).visit_counts.sum() == 4


@pytest.mark.parametrize("evaluator", ["uniform", "mlp", "python"])
def test_gpu_backend_matches_the_cpu(evaluator):
    """The GPU executor (on any adapter; Mesa's software one in CI) gives the CPU's visit counts,
    a Python evaluator included (evaluated on the host between the GPU's kernels)."""
    if evaluator == "python":
        evaluator = lambda o: (np.full((len(o), 2), 0.5, np.float32), o[:, 2].copy())  # noqa
    kw = dict(trees=16, simulations=16, evaluator=evaluator, hidden=32, net_seed=1)
    try:
        gpu = grove.Planner("cartpole", backend="gpu", adapter="auto", **kw)
    except (RuntimeError, ValueError) as e:
        pytest.skip(f"no GPU adapter here: {e}")
    assert gpu.executor == "gpu"
    cpu = grove.Planner("cartpole", **kw)
    states = roots("cartpole", 16, seed=5)
    for d in range(2):
        g = gpu.plan(states) if d == 0 else gpu.plan()
        c = cpu.plan(states) if d == 0 else cpu.plan()
        np.testing.assert_array_equal(g.visit_counts, c.visit_counts)
        gpu.advance(g.action)
        cpu.advance(c.action)
    auto = grove.Planner("cartpole", backend="auto", trees=4, evaluator=lambda o: (
        np.full((len(o), 2), 0.5, np.float32), np.zeros(len(o), np.float32)))
    assert auto.executor == "cpu" and "no GPU shader" in auto.backend_note
