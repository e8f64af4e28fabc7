"""mctx's policies without JAX: ``muzero_policy`` and ``gumbel_muzero_policy`` with mctx's
argument names, defaults and outputs, searched by grove with a NumPy ``recurrent_fn``.

An mctx program moves over by changing its import (``import grove.mctx as mctx``) and writing its
``recurrent_fn`` in NumPy (or anything that returns arrays NumPy can read: a CPU PyTorch tensor, a
JAX array). What still differs from mctx, and why:

- ``rng_key``: an int seed (a JAX key or a NumPy ``Generator`` is reduced to one). grove draws
  its own Dirichlet and Gumbel noise from it; the draws are not JAX's, so with noise on a search
  is reproducible in grove but not equal to mctx's. With the noise off (``dirichlet_fraction=0``,
  ``gumbel_scale=0``) the visit counts are mctx's (``scripts/mctx-check.py`` and
  ``tests/mctx.rs`` compare them; mctx breaks near-ties with 1e-7 noise, grove does not).
- ``embedding``: one float array ``[B, ...]`` (not any pytree); grove stores it flat,
  ``[B, S]``, and hands ``recurrent_fn`` the original trailing shape back.
- ``recurrent_fn`` is called once per simulation wave with the L trees that expand a leaf
  (``L <= B``), not always B: rows are trees, in tree order. Its ``rng_key`` is an int derived from
  the search's, one per wave.
- ``loop_fn`` is accepted and ignored (grove's executors run the loop).
- ``qtransform``: ``muzero_policy`` takes ``qtransform_by_parent_and_siblings`` (the default) and
  ``gumbel_muzero_policy`` ``qtransform_completed_by_mix_value`` (the default, its
  ``value_scale``, ``maxvisit_init`` through ``functools.partial``); other transforms are refused.
- ``search_tree`` is a :class:`SearchTree` of NumPy arrays in mctx's layout (``summary()``
  included), with grove's extras (``children_q``, ``children_legal``). Its arrays are copied out
  of the planner when first read (or when the kept planner is about to search again), so a caller
  that reads only ``action`` and ``action_weights`` never pays for the copy.
- ``max_depth`` is the deepest edge count below the root, as in mctx.
- Speed: grove keeps up to 8 planners between calls (one per batch size, action count, embedding
  size, simulation count and setting; ``Planner.restart`` starts one over with the call's seed),
  as mctx's jit compiles once per shape. A kept planner serves one thread at a time: from
  several threads at once, a second call raises a "busy" ``RuntimeError``.
"""

from __future__ import annotations

import functools
import json
import weakref
from typing import Any, Callable, NamedTuple, Optional

import numpy as np

from . import _grove


class RootFnOutput(NamedTuple):
    """The roots: ``prior_logits [B, A]``, ``value [B]``, ``embedding [B, ...]``."""

    prior_logits: Any
    value: Any
    embedding: Any


class RecurrentFnOutput(NamedTuple):
    """One step of L leaves: ``reward [L]``, ``discount [L]`` (-1 hands the move to the other
    player, 0 ends the episode), ``prior_logits [L, A]``, ``value [L]``."""

    reward: Any
    discount: Any
    prior_logits: Any
    value: Any


class SearchSummary(NamedTuple):
    """mctx's ``SearchSummary``: ``visit_counts [B, A]``, ``visit_probs [B, A]``, ``value [B]``
    (the root's node value) and ``qvalues [B, A]``."""

    visit_counts: np.ndarray
    visit_probs: np.ndarray
    value: np.ndarray
    qvalues: np.ndarray


def _visit_probs(counts: np.ndarray) -> np.ndarray:
    """Visit counts ``[B, A]`` as probabilities per row (a row of zeros stays zero)."""
    return counts / np.maximum(counts.sum(axis=-1, keepdims=True), 1)


class SearchTree:
    """The search trees as NumPy arrays in mctx's ``Tree`` layout (``grove.Planner.tree()``):
    ``node_visits``, ``raw_values``, ``node_values``, ``parents``, ``action_from_parent``
    ``[B, N]``; ``children_index``, ``children_prior_logits``, ``children_visits``,
    ``children_rewards``, ``children_discounts``, ``children_values`` ``[B, N, A]``;
    ``embeddings [B, N, ...]``; ``root_invalid_actions [B, A]``. grove adds ``children_prior``,
    ``children_q`` (W / n, which is mctx's ``qvalues``) and ``children_legal``."""

    ROOT_INDEX = 0
    NO_PARENT = -1
    UNVISITED = -1

    def __init__(self, arrays: Optional[dict] = None, embedding_shape: tuple = (), *,
                 load: Optional[Callable[[], dict]] = None):
        if (arrays is None) == (load is None):
            raise TypeError("SearchTree takes either its arrays or a load function, not both")
        self._shape = tuple(embedding_shape)
        self._load = load
        if arrays is not None:
            self._fill(arrays)

    def _fill(self, arrays: dict):
        for name, value in arrays.items():
            setattr(self, name, value)
        if self._shape:
            b, n = self.node_visits.shape
            self.embeddings = self.embeddings.reshape((b, n) + self._shape)
        self._names = sorted(arrays)
        self._load = None

    def _materialize(self):
        """Copy the arrays out of the planner now (before it searches again)."""
        load = self.__dict__.get("_load")
        if load is not None:
            self._fill(load())

    def __getattr__(self, name):
        # Called only for names not set yet: the arrays of a tree still in its planner, which a
        # policy call leaves there until first read (most callers read only action and weights).
        if name.startswith("_") or self.__dict__.get("_load") is None:
            raise AttributeError(f"SearchTree has no attribute {name!r}")
        self._materialize()
        return getattr(self, name)

    @property
    def num_actions(self) -> int:
        return self.children_index.shape[-1]

    @property
    def num_simulations(self) -> int:
        return self.node_visits.shape[-1] - 1

    def qvalues(self, indices) -> np.ndarray:
        """Q of every action at node ``indices[b]`` of each tree: ``[B, A]``."""
        b = np.arange(self.node_visits.shape[0])
        return self.children_q[b, np.asarray(indices)]

    def summary(self) -> SearchSummary:
        """The roots' visit counts and probabilities, value and Q (mctx's ``Tree.summary``)."""
        counts = self.children_visits[:, 0].astype(np.int32)
        return SearchSummary(
            visit_counts=counts,
            visit_probs=_visit_probs(counts),
            value=self.node_values[:, 0],
            qvalues=self.children_q[:, 0],
        )

    def __repr__(self) -> str:
        b, n = self.node_visits.shape
        return f"SearchTree(B={b}, N={n}, A={self.num_actions})"


class PolicyOutput(NamedTuple):
    """``action [B]``, ``action_weights [B, A]`` (the policy target), ``search_tree``."""

    action: np.ndarray
    action_weights: np.ndarray
    search_tree: SearchTree


def qtransform_by_parent_and_siblings(*args, **kwargs):
    """A name for mctx's default ``muzero_policy`` Q transform (grove implements it natively)."""
    raise TypeError("grove's qtransform names are descriptors: pass them to the policy, do not call them")


def qtransform_completed_by_mix_value(*args, **kwargs):
    """A name for mctx's default ``gumbel_muzero_policy`` Q transform (grove implements it
    natively; ``value_scale`` and ``maxvisit_init`` through ``functools.partial``)."""
    raise TypeError("grove's qtransform names are descriptors: pass them to the policy, do not call them")


def _qtransform(q, wanted: str, allowed: tuple) -> dict:
    """The name and keywords of a Q transform (grove's, mctx's, or a ``functools.partial`` of
    either), checked against ``wanted``."""
    keywords: dict = {}
    if isinstance(q, functools.partial):
        keywords = dict(q.keywords)
        q = q.func
    name = getattr(q, "__name__", repr(q))
    if name != wanted:
        raise ValueError(
            f"qtransform {name} is not run by grove here: this policy takes {wanted} "
            f"(with {', '.join(allowed) or 'no keywords'})"
        )
    unknown = set(keywords) - set(allowed)
    if unknown:
        raise ValueError(f"qtransform {name}: grove does not take {sorted(unknown)}; valid: {allowed}")
    return keywords


def _seed(rng_key) -> int:
    """An int seed from an int, a NumPy Generator or a JAX key (its raw words)."""
    if isinstance(rng_key, (int, np.integer)):
        return int(rng_key) & (2**64 - 1)
    if isinstance(rng_key, np.random.Generator):
        return int(rng_key.integers(0, 2**63))
    try:
        import jax  # noqa: F401  (only to read a JAX key's words)

        words = np.asarray(jax.random.key_data(rng_key)).ravel()
    except Exception:
        words = np.asarray(rng_key).ravel()
    seed = 0
    for w in words.astype(np.uint64):
        seed = (seed * 0x9E3779B97F4A7C15 + int(w)) & (2**64 - 1)
    return seed


class _Recurrent:
    """``recurrent_fn`` as a grove model: rows are trees' embeddings, flat. One per kept planner;
    each call binds its own ``recurrent_fn``, ``params``, key and embedding shape."""

    def __init__(self, name: str):
        self.name = name

    def bind(self, recurrent_fn: Callable, params, seed: int, shape: tuple):
        self.recurrent_fn = recurrent_fn
        self.params = params
        self.key = seed & _MASK64
        self.shape = shape

    def recurrent(self, states: np.ndarray, actions: np.ndarray):
        l = states.shape[0]
        embedding = states.reshape((l,) + self.shape)
        # One key per wave from the search's seed (a 64-bit LCG step, its top 63 bits): a Python
        # int, cheaper than a NumPy Generator draw on every call.
        self.key = (self.key * 0x5851F42D4C957F2D + 0x14057B7EF767814F) & _MASK64
        out, new_embedding = self.recurrent_fn(self.params, self.key >> 1, actions, embedding)
        # The planner converts each output to float32 (numpy.asarray rules) and checks its shape;
        # only the embedding needs its trailing shape flattened here.
        nxt = new_embedding if isinstance(new_embedding, np.ndarray) else np.asarray(new_embedding)
        if nxt.ndim != 2:
            nxt = nxt.reshape(l, -1)
        return nxt, out.reward, out.discount, out.prior_logits, out.value


_MASK64 = 2**64 - 1


def _make(preset, b, a, s, num_simulations, cfg, name):
    model = _Recurrent(name)
    planner = _grove.Planner(
        None,
        preset,
        trees=b,
        simulations=int(num_simulations),
        model=model,
        state_size=s,
        actions=a,
        logits=True,
        config=cfg,
        threads=0,
    )
    return _Kept(model, planner)


class _Kept:
    """A planner kept between calls, its model, and the last call's :class:`SearchTree` while
    that tree's arrays are still in the planner (a weak reference: a dropped tree is never
    copied)."""

    def __init__(self, model: _Recurrent, planner):
        self.model = model
        self.planner = planner
        self.pending: Optional[weakref.ref] = None

    def release_pending(self):
        tree = self.pending() if self.pending is not None else None
        if tree is not None:
            tree._materialize()
        self.pending = None


# Planners kept between calls, by everything they are made with but the seed and the callback
# (a planner allocates its forest and thread pool once; mctx's jit compiles once per shape).
_PLANNERS: dict = {}
_KEEP = 8


def _planner(key: tuple, make: Callable) -> _Kept:
    p = _PLANNERS.pop(key, None)
    if p is None:
        p = make()
        while len(_PLANNERS) >= _KEEP:
            _PLANNERS.pop(next(iter(_PLANNERS))).release_pending()
    _PLANNERS[key] = p  # most recently used last
    return p


def _search(params, rng_key, root: RootFnOutput, recurrent_fn, num_simulations, invalid_actions,
            max_depth, preset: str, config: dict):
    embedding = np.asarray(root.embedding, dtype=np.float32)
    logits = np.asarray(root.prior_logits, dtype=np.float32)
    value = np.asarray(root.value, dtype=np.float32)
    if embedding.ndim < 1 or logits.ndim != 2:
        raise ValueError(
            "root.embedding must be an array [B, ...] and root.prior_logits [B, A]; got shapes "
            f"{embedding.shape} and {logits.shape}"
        )
    b, a = logits.shape
    shape = embedding.shape[1:]
    states = embedding.reshape(b, -1)
    seed = _seed(rng_key)
    cfg = dict(config)
    cfg.update({"gamma": 1.0, "tree_reuse": False, "temperature": {"kind": "fixed", "tau": 1.0},
                "max_depth": int(max_depth or num_simulations + 1)})
    name = getattr(recurrent_fn, "__qualname__", "recurrent_fn")
    s = states.shape[1]
    key = (preset, b, a, s, int(num_simulations), json.dumps(cfg, sort_keys=True))
    kept = _planner(key, lambda: _make(preset, b, a, s, num_simulations, cfg, name))
    # The last call's tree, if still held and unread, is copied out before the planner moves on.
    kept.release_pending()
    planner = kept.planner
    kept.model.bind(recurrent_fn, params, seed, shape)
    planner.restart(seed)
    legal = None if invalid_actions is None else ~np.asarray(invalid_actions, dtype=bool)
    result = planner.plan(states, legal=legal, root=(logits, value))
    tree = SearchTree(embedding_shape=shape, load=planner.tree)
    kept.pending = weakref.ref(tree)
    return result, tree, seed


def muzero_policy(
    params,
    rng_key,
    root: RootFnOutput,
    recurrent_fn: Callable,
    num_simulations: int,
    invalid_actions=None,
    max_depth: Optional[int] = None,
    loop_fn=None,
    *,
    qtransform=qtransform_by_parent_and_siblings,
    dirichlet_fraction: float = 0.25,
    dirichlet_alpha: float = 0.3,
    pb_c_init: float = 1.25,
    pb_c_base: float = 19652,
    temperature: float = 1.0,
) -> PolicyOutput:
    """mctx's ``muzero_policy``: PUCT with c = pb_c_init + ln((n + pb_c_base + 1) / pb_c_base), Q
    normalized by the parent and its siblings, Dirichlet noise at the roots; the action is drawn
    from the visit counts at ``temperature`` (0: the most visited), the weights are the visit
    probabilities. See the module docs for what differs from mctx."""
    del loop_fn
    _qtransform(qtransform, "qtransform_by_parent_and_siblings", ())
    config = {"c": {"c_max": float(pb_c_init), "c_min": float(pb_c_init), "decay_steps": 0},
              "c_base": float(pb_c_base)}
    config["root_noise"] = (
        {"alpha": float(dirichlet_alpha), "fraction": float(dirichlet_fraction)}
        if dirichlet_fraction > 0 else None
    )
    result, tree, seed = _search(params, rng_key, root, recurrent_fn, num_simulations,
                                 invalid_actions, max_depth, "muzero", config)
    # The roots' visit probabilities n / sum n: the planner's policy target at tau = 1 (set in
    # _search), in float32 as mctx's; without simulations a row of zeros, as SearchTree.summary's.
    if num_simulations > 0:
        weights = np.asarray(result.policy)
    else:
        weights = _visit_probs(np.asarray(result.visit_counts)).astype(np.float32)
    # The action: a draw from the visit counts, p ~ n^(1 / temperature) (mctx's softmax of
    # log(n) / temperature; 0: the most visited), made by the planner from the search's seed.
    action = result.draw_actions(float(temperature), seed ^ 0x5EED)
    return PolicyOutput(action=action, action_weights=weights, search_tree=tree)


def gumbel_muzero_policy(
    params,
    rng_key,
    root: RootFnOutput,
    recurrent_fn: Callable,
    num_simulations: int,
    invalid_actions=None,
    max_depth: Optional[int] = None,
    loop_fn=None,
    *,
    qtransform=qtransform_completed_by_mix_value,
    max_num_considered_actions: int = 16,
    gumbel_scale: float = 1.0,
) -> PolicyOutput:
    """mctx's ``gumbel_muzero_policy``: Gumbel top-k sampling and Sequential Halving at the roots,
    the deterministic completed-Q selection below; the action is Sequential Halving's, the weights
    the improved policy softmax(logits + sigma(completed Q)). See the module docs."""
    del loop_fn
    kw = _qtransform(qtransform, "qtransform_completed_by_mix_value",
                     ("value_scale", "maxvisit_init"))
    config = {
        "formula": "gumbel",
        "q_norm": "none",
        "root_noise": None,
        "gumbel": {
            "max_considered": int(max_num_considered_actions),
            "c_visit": float(kw.get("maxvisit_init", 50.0)),
            "c_scale": float(kw.get("value_scale", 0.1)),
            "noise_scale": float(gumbel_scale),
        },
    }
    result, tree, _ = _search(params, rng_key, root, recurrent_fn, num_simulations,
                              invalid_actions, max_depth, "gumbel", config)
    return PolicyOutput(
        action=np.asarray(result.action, dtype=np.int32),
        action_weights=np.asarray(result.policy, dtype=np.float32),
        search_tree=tree,
    )
