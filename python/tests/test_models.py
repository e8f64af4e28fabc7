"""Models and environments written in Python, mctx's interface, and the trees as arrays.

The mctx port is checked against mctx's own outputs: the cases `scripts/mctx-check.py` wrote
with mctx (tests/data/mctx, or the folder GROVE_MCTX_CASES names, as CI regenerates them), each
a hashed MDP (single-player, two-player with discount -1, masked roots) with mctx's root visit
counts, searched again here through `grove.muzero_policy` and `grove.gumbel_muzero_policy` with
a NumPy `recurrent_fn`.
"""

import json
import os
import pathlib
import traceback

import numpy as np
import pytest

import grove
from conftest import ROOT

CASES = pathlib.Path(os.environ.get("GROVE_MCTX_CASES", ROOT / "tests" / "data" / "mctx"))


def cases():
    files = sorted(CASES.glob("*.json"))
    assert len(files) >= 6, f"the mctx cases are missing in {CASES}"
    return [json.loads(f.read_text()) | {"file": f.name} for f in files]


class Table:
    """A case's table as a NumPy recurrent_fn: the embedding is the state index [L, 1]."""

    def __init__(self, table):
        a = table["actions"]
        self.a = a
        self.next = np.array(table["next"]).reshape(-1, a)
        self.reward = np.array(table["reward"], dtype=np.float32).reshape(-1, a)
        self.discount = np.array(table["discount"], dtype=np.float32).reshape(-1, a)
        self.logits = np.array(table["logits"], dtype=np.float32).reshape(-1, a)
        self.value = np.array(table["value"], dtype=np.float32)

    def recurrent_fn(self, params, rng_key, action, embedding):
        i = embedding[:, 0].astype(np.int64)
        j = self.next[i, action]
        out = grove.RecurrentFnOutput(
            reward=self.reward[i, action],
            discount=self.discount[i, action],
            prior_logits=self.logits[j],
            value=self.value[j],
        )
        return out, j[:, None].astype(np.float32)

    def root(self, roots):
        r = np.array(roots)
        return grove.RootFnOutput(
            prior_logits=self.logits[r], value=self.value[r], embedding=r[:, None].astype(np.float32)
        )


def invalid(case):
    if case.get("legal") is None:
        return None
    return ~np.array(case["legal"], dtype=bool).reshape(len(case["roots"]), -1)


@pytest.mark.parametrize("case", cases(), ids=lambda c: c["file"])
def test_muzero_policy_matches_mctx(case):
    t = Table(case["table"])
    out = grove.muzero_policy(
        params=None,
        rng_key=0,
        root=t.root(case["roots"]),
        recurrent_fn=t.recurrent_fn,
        num_simulations=case["simulations"],
        invalid_actions=invalid(case),
        dirichlet_fraction=0.0,
        temperature=0.0,
    )
    want = np.array(case["muzero_visits"])
    got = out.search_tree.summary().visit_counts
    differ = int((got != want).any(axis=1).sum())
    # mctx breaks near-ties with 1e-7 noise; tests/mctx.rs allows 2% of roots, as here.
    assert differ <= 0.02 * len(want), f"{differ} of {len(want)} roots differ from mctx"
    assert np.allclose(out.action_weights.sum(axis=1), 1.0)
    if case.get("legal") is not None:
        assert not (out.action_weights[invalid(case)] > 0).any()
        assert not invalid(case)[np.arange(len(out.action)), out.action].any()


@pytest.mark.parametrize("case", cases(), ids=lambda c: c["file"])
def test_gumbel_muzero_policy_matches_mctx(case):
    t = Table(case["table"])
    out = grove.gumbel_muzero_policy(
        params=None,
        rng_key=0,
        root=t.root(case["roots"]),
        recurrent_fn=t.recurrent_fn,
        num_simulations=case["simulations"],
        invalid_actions=invalid(case),
        gumbel_scale=0.0,
    )
    want = np.array(case["gumbel_visits"])
    got = out.search_tree.summary().visit_counts
    differ = (got != want).any(axis=1)
    assert differ.sum() <= 0.02 * len(want), f"{differ.sum()} of {len(want)} roots differ"
    same = ~differ
    assert (out.action[same] == np.array(case["gumbel_action"])[same]).all()
    assert np.allclose(out.action_weights[same], np.array(case["gumbel_weights"])[same], atol=2e-4)


def test_muzero_policy_draws_its_action_from_the_visits_at_the_temperature():
    t = Table(cases()[0]["table"])
    b = 2048
    roots = [k % 4 for k in range(b)]
    kw = dict(params=None, root=t.root(roots), recurrent_fn=t.recurrent_fn, num_simulations=16,
              dirichlet_fraction=0.0)
    greedy = grove.muzero_policy(rng_key=1, temperature=0.0, **kw)
    counts = greedy.search_tree.summary().visit_counts
    # Weights are the visit probabilities; temperature 0 takes the most visited (first of ties).
    assert np.array_equal(greedy.action_weights, (counts / counts.sum(1, keepdims=True)).astype(np.float32))
    assert np.array_equal(greedy.action, counts.argmax(1))
    for temperature in (1.0, 0.5):
        drawn = grove.muzero_policy(rng_key=1, temperature=temperature, **kw).action
        assert drawn.dtype == np.int32
        assert (counts[np.arange(b), drawn] > 0).all(), "an unvisited action was drawn"
        # The frequency of each tree's most visited action against p = n^(1/T) / sum n^(1/T)
        # (the searches are the same: no noise), within four standard errors.
        w = counts.astype(np.float64) ** (1.0 / temperature)
        p = (w / w.sum(1, keepdims=True))[np.arange(b), counts.argmax(1)]
        hits = (drawn == counts.argmax(1)).mean()
        assert abs(hits - p.mean()) <= 4 * np.sqrt((p * (1 - p)).sum()) / b, (temperature, hits, p.mean())
    result = grove.Planner("cartpole", trees=2, simulations=4).plan(np.zeros((2, 4), np.float32))
    with pytest.raises(ValueError, match="temperature"):
        result.draw_actions(-1.0, 0)


def test_search_tree_is_mctx_layout():
    case = cases()[0]
    t = Table(case["table"])
    n = case["simulations"]
    out = grove.muzero_policy(None, 1, t.root(case["roots"]), t.recurrent_fn, n, dirichlet_fraction=0.0)
    tree = out.search_tree
    b = len(case["roots"])
    assert tree.node_visits.shape == (b, n + 1) or tree.node_visits.shape[1] <= n + 1
    assert (tree.node_visits[:, 0] == n + 1).all()
    assert (tree.parents[:, 0] == grove.SearchTree.NO_PARENT).all()
    assert tree.embeddings.shape[:2] == tree.node_visits.shape and tree.embeddings.shape[2] == 1
    s = tree.summary()
    assert (s.visit_counts.sum(axis=1) == n).all()
    assert np.allclose(s.value, tree.node_values[:, 0])
    # mctx's qvalues: r + d V(child) on every expanded root edge.
    idx = tree.children_index[:, 0]
    rows = np.arange(b)[:, None].repeat(idx.shape[1], 1)
    has = idx >= 0
    q = tree.children_rewards[:, 0] + tree.children_discounts[:, 0] * tree.children_values[:, 0]
    assert np.allclose(q[has], s.qvalues[has], atol=1e-5)
    assert (tree.action_from_parent[rows[has], idx[has]] == np.nonzero(has)[1]).all()


def test_a_search_tree_read_after_the_next_call_is_its_own_search():
    # A policy's tree is copied out of the kept planner lazily: one still unread when the same
    # planner searches again must keep its own search, not show the later one.
    case = cases()[0]
    t = Table(case["table"])
    n = case["simulations"]
    root = t.root(case["roots"])
    first = grove.muzero_policy(None, 1, root, t.recurrent_fn, n, dirichlet_fraction=0.0)
    eager = grove.muzero_policy(None, 1, root, t.recurrent_fn, n, dirichlet_fraction=0.0)
    eager_counts = eager.search_tree.children_visits.copy()
    # Another call on the same kept planner, with other roots (every root the table's state 0).
    other = t.root([0] * len(case["roots"]))
    later = grove.muzero_policy(None, 2, other, t.recurrent_fn, n, dirichlet_fraction=0.0)
    assert (first.search_tree.children_visits == eager_counts).all()
    assert (first.search_tree.summary().visit_probs == first.action_weights).all()
    assert (later.search_tree.embeddings[:, 0, 0] == 0).all()
    assert not (first.search_tree.embeddings[:, 0, 0] == 0).all()


class Chain:
    """A Python environment: a chain of 5 cells, actions left / right; reaching cell 4 pays 1
    and ends the episode, every other step pays 0. State [L, 1] the cell."""

    state_size = 1
    num_actions = 2
    name = "chain"

    def __init__(self):
        self.calls = 0

    def step(self, states, actions):
        self.calls += 1
        cell = states[:, 0] + np.where(actions == 1, 1.0, -1.0)
        cell = np.clip(cell, 0, 4)
        done = cell == 4
        return cell[:, None].astype(np.float32), done.astype(np.float32), done


def test_a_python_environment_is_planned_with_one_call_per_wave():
    env = Chain()
    p = grove.Planner(env, preset="uct", trees=8, simulations=64, config={"gamma": 0.9})
    r = p.plan((np.arange(8)[:, None] % 4).astype(np.float32))
    assert (r.action == 1).all(), "right leads to the reward from every cell"
    assert env.calls <= 64, "one step call per wave, not per tree"
    assert p.env == "chain"


class Nim:
    """A two-player game in Python: a pile of stones, take 1 or 2; who takes the last stone
    wins (+1 to the mover). Legal: take at most what is left."""

    state_size = 1
    num_actions = 2
    zero_sum = True

    def step(self, states, actions):
        pile = states[:, 0] - (actions + 1)
        done = pile <= 0
        return np.maximum(pile, 0)[:, None].astype(np.float32), done.astype(np.float32), done

    def legal_actions(self, states):
        pile = states[:, 0:1]
        return np.arange(2)[None, :] + 1 <= pile


def test_a_two_player_python_game_is_solved():
    # From piles 4, 5, 7, 8 the winning move leaves a multiple of 3: take 1, 2, 1, 2.
    p = grove.Planner(Nim(), preset="uct", trees=4, simulations=400)
    r = p.plan(np.array([[4.0], [5.0], [7.0], [8.0]], np.float32))
    assert list(r.action) == [0, 1, 0, 1]
    # From a pile of 1 taking 2 is illegal: never visited.
    r = p.plan(np.ones((4, 1), np.float32))
    assert (r.visit_counts[:, 1] == 0).all()


def test_a_gymnasium_environment_through_its_state():
    """Gymnasium's Taxi (not one of grove's): its state is one integer, read and set on the
    unwrapped environment, so a batch steps it row by row."""
    gym = pytest.importorskip("gymnasium")
    core = gym.make("Taxi-v4").unwrapped
    core.reset(seed=0)

    class Taxi:
        state_size = 1
        num_actions = 6

        def step(self, states, actions):
            nxt, rew, done = [], [], []
            for s, a in zip(states[:, 0].astype(int), actions):
                core.s = int(s)
                s2, r, term, trunc, _ = core.step(int(a))
                nxt.append(s2), rew.append(r / 20.0), done.append(term)
            return np.array(nxt, np.float32)[:, None], np.array(rew, np.float32), np.array(done)

    p = grove.Planner(Taxi(), preset="uct", trees=2, simulations=200, config={"gamma": 0.95})
    # Taxi at (0, 0) with the passenger in the taxi, destination R (0, 0): dropoff (5) wins +20.
    state = core.encode(0, 0, 4, 0)
    r = p.plan(np.array([[state], [state]], np.float32))
    assert (r.action == 5).all()


def test_bad_callback_outputs_are_clear_errors_and_the_planner_stays_usable():
    class Bad:
        state_size = 1
        num_actions = 2
        mode = "shape"

        def step(self, states, actions):
            l = len(actions)
            if self.mode == "shape":
                return np.zeros((l + 1, 1), np.float32), np.zeros(l, np.float32), np.zeros(l, bool)
            if self.mode == "nan":
                return np.zeros((l, 1), np.float32), np.full(l, np.nan, np.float32), np.zeros(l, bool)
            if self.mode == "raise":
                raise RuntimeError("my simulator broke")
            return np.zeros((l, 1), np.float32), np.zeros(l, np.float32), np.zeros(l, bool)

    env = Bad()
    p = grove.Planner(env, preset="uct", trees=2, simulations=8)
    roots = np.zeros((2, 1), np.float32)
    with pytest.raises(ValueError, match=r"step next states.*\[L, S\] = \[2, 1\]"):
        p.plan(roots)
    env.mode = "nan"
    with pytest.raises(ValueError, match="tree"):
        p.plan(roots)
    env.mode = "raise"
    with pytest.raises(RuntimeError, match="my simulator broke") as err:
        p.plan(roots)
    assert "step" in "".join(traceback.format_tb(err.value.__traceback__)), "its traceback"
    env.mode = "ok"
    assert p.plan(roots).visit_counts.sum() == 16

    class Model:
        def root(self, s):
            return np.zeros((len(s), 2), np.float32), np.zeros(len(s), np.float32)

        def recurrent(self, s, a):
            return s, np.zeros(len(a), np.float32), np.ones(len(a), np.float32), "bad", np.zeros(len(a))

    m = grove.Planner(model=Model(), preset="muzero", trees=2, simulations=4, state_size=1, actions=2)
    with pytest.raises(ValueError, match="model priors"):
        m.plan(roots)
    with pytest.raises(ValueError, match="state_size"):
        grove.Planner(model=Model(), trees=2)
    with pytest.raises(ValueError, match="root priors"):
        m.plan(roots, root=(np.zeros((2, 3)), np.zeros(2)))


def test_model_planner_on_the_gpu_matches_the_cpu():
    t = Table(cases()[2]["table"])

    class M:
        def root(self, s):
            i = s[:, 0].astype(int)
            return t.logits[i], t.value[i]

        def recurrent(self, s, a):
            out, e = t.recurrent_fn(None, 0, a, s)
            return e, out.reward, out.discount, out.prior_logits, out.value

    roots = np.arange(16, dtype=np.float32)[:, None] % len(t.value)
    got = {}
    for backend in ("cpu", "gpu"):
        try:
            p = grove.Planner(model=M(), preset="muzero", trees=16, simulations=24, backend=backend,
                              state_size=1, actions=t.a, config={"root_noise": None, "gamma": 1.0})
        except RuntimeError as e:  # no adapter here
            if os.environ.get("CI"):
                raise
            pytest.skip(str(e))
        got[backend] = p.plan(roots).visit_counts
    assert (got["cpu"] == got["gpu"]).all()


def test_ctrl_c_inside_a_model_stops_the_search(sigint_raises):
    """SIGINT while a Python model runs: KeyboardInterrupt soon after (the search stops at its
    next wave), and the planner plans again after it."""
    import signal
    import threading
    import time

    class Slow:
        def root(self, s):
            return np.zeros((len(s), 2), np.float32), np.zeros(len(s), np.float32)

        def recurrent(self, s, a):
            time.sleep(0.01)
            l = len(a)
            return s, np.zeros(l, np.float32), np.ones(l, np.float32), np.zeros((l, 2), np.float32), np.zeros(l, np.float32)

    p = grove.Planner(model=Slow(), preset="muzero", trees=4, simulations=2000, state_size=1, actions=2)
    timer = threading.Timer(0.3, lambda: signal.raise_signal(signal.SIGINT))
    timer.start()
    t0 = time.perf_counter()
    with pytest.raises(KeyboardInterrupt):
        p.plan(np.zeros((4, 1), np.float32))
    timer.join()
    assert time.perf_counter() - t0 < 3.0
    small = grove.Planner(model=Slow(), preset="muzero", trees=4, simulations=3, state_size=1, actions=2)
    assert small.plan(np.zeros((4, 1), np.float32)).visit_counts.sum() == 12


def test_a_python_model_with_masks_never_visits_an_illegal_action():
    """masks=True: the model's sixth output (and root's third) masks every node; priors are
    renormalized over the legal actions, illegal edges are never visited."""
    a = 4

    class Masked:
        def root(self, s):
            i = s[:, 0].astype(int)
            return np.zeros((len(s), a), np.float32), np.zeros(len(s), np.float32), self.legal(i)

        def legal(self, i):
            return np.arange(a)[None, :] != (i % a)[:, None]

        def recurrent(self, s, act):
            i = s[:, 0].astype(int)
            j = (i * 3 + act + 1) % 7
            l = len(act)
            out = (j[:, None].astype(np.float32), np.sin(j).astype(np.float32), np.full(l, -1.0, np.float32),
                   np.zeros((l, a), np.float32), np.zeros(l, np.float32), self.legal(j))
            return out

    p = grove.Planner(model=Masked(), preset="muzero", trees=7, simulations=64, state_size=1, actions=a,
                      masks=True, config={"root_noise": None})
    roots = np.arange(7, dtype=np.float32)[:, None]
    r = p.plan(roots)
    assert (r.visit_counts[np.arange(7), np.arange(7) % a] == 0).all()
    t = p.tree()
    visited = t["node_visits"] > 0
    state = t["embeddings"][..., 0].astype(int)
    illegal = state % a
    b_idx, n_idx = np.nonzero(visited)
    assert (~t["children_legal"][b_idx, n_idx, illegal[b_idx, n_idx]]).all()
    assert (t["children_visits"][b_idx, n_idx, illegal[b_idx, n_idx]] == 0).all()
    with pytest.raises(TypeError, match="tuple of 6"):
        grove.Planner(model=Model5(), preset="muzero", trees=1, simulations=4, state_size=1, actions=a,
                      masks=True).plan(np.zeros((1, 1), np.float32))


class Model5:
    """A model that forgets its legal masks (5 outputs where masks=True asks 6)."""

    def root(self, s):
        return np.zeros((len(s), 4), np.float32), np.zeros(len(s), np.float32), np.ones((len(s), 4), bool)

    def recurrent(self, s, a):
        l = len(a)
        return s, np.zeros(l, np.float32), np.ones(l, np.float32), np.zeros((l, 4), np.float32), np.zeros(l, np.float32)
