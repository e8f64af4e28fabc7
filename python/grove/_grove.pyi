"""Type hints of grove's extension module (``grove._grove``); import ``grove`` instead.

Shapes: B trees, N environments, L leaves of a wave, S state values, O observation values,
A actions.
"""

import os
from typing import Any, Callable, Dict, List, Optional, Sequence, Tuple, Union

import numpy as np
import numpy.typing as npt

__version__: str
#: The search presets ``Planner(preset=...)`` accepts.
PRESETS: List[str]

F32 = npt.NDArray[np.float32]
I64 = npt.NDArray[np.int64]
I32 = npt.NDArray[np.int32]
Bool = npt.NDArray[np.bool_]
PathLike = Union[str, "os.PathLike[str]"]
#: f(x float32 [L, O] (or [L, S])) -> (priors [L, A], values [L])
EvaluatorFn = Callable[[F32], Tuple[npt.ArrayLike, npt.ArrayLike]]

class PlanResult:
    """The results of one search over B trees (``Planner.plan``)."""

    @property
    def action(self) -> I64:
        """[B] the most visited root action."""
    @property
    def policy(self) -> F32:
        """[B, A] the policy target pi_hat (2-13)."""
    @property
    def root_value(self) -> F32:
        """[B] the root's mean value estimate V_hat."""
    @property
    def visit_counts(self) -> I64:
        """[B, A] root visit counts (reused subtrees' visits included)."""
    @property
    def q(self) -> F32:
        """[B, A] root Q, raw."""
    @property
    def q_norm(self) -> F32:
        """[B, A] root Q as the tree policy saw it (normalized)."""
    @property
    def explore(self) -> F32:
        """[B, A] the exploration term per root action."""
    @property
    def prior(self) -> F32:
        """[B, A] the evaluator's root prior."""
    @property
    def network_value(self) -> F32:
        """[B] the evaluator's value of the root, V(root)."""
    @property
    def return_mean(self) -> F32:
        """[B] mean of the search's root returns."""
    @property
    def return_var(self) -> F32:
        """[B] variance of the search's root returns."""
    @property
    def simulations(self) -> I64:
        """[B] simulations run per tree."""
    @property
    def n_adt(self) -> I64:
        """[B] additional simulations of (4-1)."""
    @property
    def variance(self) -> F32:
        """[B] R~_t (4-1)."""
    @property
    def baseline(self) -> F32:
        """[B] R~_roll (4-1)."""
    @property
    def variance_ratio(self) -> F32:
        """[B] R~_t / R~_roll."""
    @property
    def tau(self) -> F32:
        """[B] the policy target's temperature."""
    @property
    def c(self) -> F32:
        """[B] the exploration constant of this search."""
    @property
    def entropy(self) -> F32:
        """[B] H(pi_hat) in nats."""
    @property
    def overflow(self) -> I64:
        """[B] simulations that found the tree full."""
    @property
    def tree_nodes(self) -> I64:
        """[B] nodes per tree after the search."""
    @property
    def trees(self) -> int: ...
    @property
    def num_actions(self) -> int: ...
    def draw_actions(self, temperature: float, seed: int) -> I32:
        """[B] an action per tree drawn from its root visit counts, p(a) ~ n(a)^(1/temperature)
        (mctx's muzero_policy); temperature 0: the most visited."""
    def tree(self, t: int) -> Dict[str, Any]:
        """Tree t's row of every field."""
    def __len__(self) -> int: ...

class Transition:
    """One step of every root (``Planner.advance``)."""

    @property
    def next_states(self) -> F32:
        """[B, S]"""
    @property
    def rewards(self) -> F32:
        """[B]"""
    @property
    def terminated(self) -> Bool:
        """[B]"""
    @property
    def reused(self) -> Bool:
        """[B] the tree kept the subtree under its action."""

class Planner:
    """Batched planning: B trees searched together (see ``help(grove.Planner)``)."""

    def __init__(
        self,
        env: Union[str, Any, None] = None,
        preset: str = "thesis",
        trees: Optional[int] = None,
        simulations: Union[int, Dict[str, Any], None] = None,
        backend: str = "cpu",
        evaluator: Union[str, EvaluatorFn, None] = None,
        *,
        model: Any = None,
        state_size: Optional[int] = None,
        actions: Optional[int] = None,
        logits: bool = True,
        masks: bool = False,
        adapter: str = "auto",
        hidden: Optional[int] = None,
        activation: Optional[str] = None,
        net_seed: int = 0,
        weights: Optional[PathLike] = None,
        rollout_depth: int = 50,
        evaluator_input: str = "obs",
        keys: Optional[Sequence[int]] = None,
        seed: Optional[int] = None,
        threads: int = 0,
        config: Optional[Dict[str, Any]] = None,
        max_episode_steps: Optional[int] = None,
    ) -> None: ...
    def plan(
        self,
        states: Optional[npt.ArrayLike] = None,
        legal: Optional[npt.ArrayLike] = None,
        root: Optional[Tuple[npt.ArrayLike, npt.ArrayLike]] = None,
    ) -> PlanResult:
        """One search of every tree; ``states`` float32 [B, S] makes fresh roots first, ``legal``
        bool [B, A] masks them, ``root`` gives a model planner the roots' (priors, values)."""
    def tree(self) -> Dict[str, npt.NDArray[Any]]:
        """The trees of the last search as arrays in mctx's layout."""
    def advance(
        self,
        actions: npt.ArrayLike,
        reset_mask: Optional[npt.ArrayLike] = None,
        reset_states: Optional[npt.ArrayLike] = None,
    ) -> Transition:
        """Takes actions [B]; tree reuse keeps the chosen subtrees; masked trees restart."""
    def set_roots(self, states: npt.ArrayLike, mask: Optional[npt.ArrayLike] = None) -> None:
        """Fresh roots from states float32 [B, S] (only where ``mask`` is true, if given)."""
    def restart(self, seed: int) -> None:
        """Start over as a new planner made with ``seed`` (the forest stays allocated)."""
    def set_budgets(self, budgets: npt.ArrayLike) -> None:
        """Each tree's own simulations per search, integers [B] (0: the planner's)."""
    def load_weights(self, path: PathLike) -> None:
        """The built-in network's parameters from a weights file or a run folder."""
    def weights(self) -> Dict[str, F32]:
        """The built-in network's parameters (PyTorch nn.Linear layout)."""
    def set_weights(self, weights: Dict[str, npt.ArrayLike]) -> None:
        """Replaces the built-in network's parameters."""
    def set_profiling(self, on: bool) -> None: ...
    def phase_times(self) -> Optional[Dict[str, float]]: ...
    @property
    def trees(self) -> int: ...
    @property
    def num_actions(self) -> int: ...
    @property
    def state_size(self) -> int: ...
    @property
    def obs_size(self) -> int: ...
    @property
    def env(self) -> str: ...
    @property
    def preset(self) -> str: ...
    @property
    def evaluator(self) -> str: ...
    @property
    def executor(self) -> str: ...
    @property
    def backend_note(self) -> str: ...
    @property
    def simulations(self) -> int: ...
    @property
    def config(self) -> Dict[str, Any]: ...
    @property
    def decisions(self) -> I64: ...

class VecEnvCore:
    """The core of ``grove.VectorEnv``."""

    def __init__(self, env: str, num_envs: int, max_episode_steps: Optional[int] = None) -> None: ...
    def reset(self, seed: Union[int, Sequence[int], None] = None) -> F32: ...
    def reset_masked(self, mask: npt.ArrayLike) -> F32: ...
    def step(self, actions: npt.ArrayLike) -> Tuple[F32, npt.NDArray[np.float64], Bool, Bool]: ...
    def get_state(self) -> F32: ...
    def set_state(self, states: npt.ArrayLike) -> None: ...
    def observe(self, states: npt.ArrayLike) -> F32: ...
    @property
    def elapsed_steps(self) -> I64: ...
    @property
    def autoreset_pending(self) -> Bool: ...
    @property
    def num_envs(self) -> int: ...
    @property
    def name(self) -> str: ...
    @property
    def state_size(self) -> int: ...
    @property
    def obs_size(self) -> int: ...
    @property
    def num_actions(self) -> int: ...
    @property
    def max_episode_steps(self) -> int: ...

def env_specs() -> List[Dict[str, Any]]: ...
def read_weights(path: PathLike) -> Dict[str, npt.NDArray[np.float32]]: ...
def write_weights(path: PathLike, weights: Dict[str, npt.ArrayLike]) -> None: ...
def train(
    env: str = "cartpole",
    preset: str = "thesis",
    **kwargs: Any,
) -> Tuple[str, str]: ...
def sweep(
    env: List[str],
    n_mcts: List[str],
    variants: List[str],
    seeds: List[int],
    budget: Union[str, float],
    **kwargs: Any,
) -> Tuple[str, str]: ...
def merge(dir: PathLike) -> str: ...
def bench(
    env: str = "cartpole",
    batch: List[int] = ...,
    sims: List[int] = ...,
    net: List[str] = ...,
    **kwargs: Any,
) -> Tuple[str, str]: ...
def evaluate(run_dir: PathLike, episodes: int = 20, seed: int = 12345) -> List[float]: ...
