"""grove: batched AlphaZero-style Monte Carlo tree search, from Python.

B trees searched together on the CPU (rayon) or a GPU (wgpu), one root state each:

    import grove

    envs = grove.make_vec("cartpole", num_envs=1024, seed=0)   # Gymnasium's vector API
    envs.reset()
    planner = grove.Planner("cartpole", preset="thesis", trees=1024, simulations=32)
    result = planner.plan(envs.get_state())     # numpy: action [B], policy [B, A], ...
    obs, rewards, terminations, truncations, infos = envs.step(result.action)

- ``make_vec`` / ``VectorEnv``: the batched environments with ``get_state``/``set_state``;
- ``Planner``: ``plan``, ``advance`` (tree reuse), the built-in network (``load_weights``,
  ``weights``, ``set_weights``) or any Python callable as the evaluator;
- ``train``, ``sweep``, ``merge``, ``bench``, ``evaluate``, ``envs``: the CLI's commands;
- ``read_weights`` / ``write_weights``: safetensors files as dicts of numpy arrays;
- ``Planner(model=...)``: a model written in Python (your dynamics, a learned model) searched
  once per simulation wave; ``Planner(env=obj)`` an environment written in Python;
- ``muzero_policy`` / ``gumbel_muzero_policy`` (``grove.mctx``): mctx's policies without JAX,
  with a NumPy ``recurrent_fn``; ``Planner.tree()`` the trees as arrays in mctx's layout.
"""

from . import _grove
from ._grove import PRESETS, PlanResult, Planner, Transition, read_weights, write_weights
from .runs import RunResult, bench, envs, evaluate, merge, sweep, train
from .vector import VectorEnv, make_vec
from . import mctx
from .mctx import (
    PolicyOutput,
    RecurrentFnOutput,
    RootFnOutput,
    SearchTree,
    gumbel_muzero_policy,
    muzero_policy,
)

__version__ = _grove.__version__

__all__ = [
    "Planner",
    "PlanResult",
    "Transition",
    "VectorEnv",
    "make_vec",
    "train",
    "sweep",
    "merge",
    "bench",
    "evaluate",
    "envs",
    "read_weights",
    "write_weights",
    "RunResult",
    "mctx",
    "muzero_policy",
    "gumbel_muzero_policy",
    "RootFnOutput",
    "RecurrentFnOutput",
    "PolicyOutput",
    "SearchTree",
    "PRESETS",
    "__version__",
]
