"""``grove.make_vec``: grove's batched environments with Gymnasium's vector API."""

from __future__ import annotations

from typing import Any, Optional, Sequence, Union

import numpy as np

from . import _grove
from . import spaces as _spaces

if _spaces.HAVE_GYMNASIUM:
    import gymnasium as _gym

    _Base = _gym.vector.VectorEnv
    try:
        _AUTORESET = _gym.vector.AutoresetMode.NEXT_STEP
    except AttributeError:  # pragma: no cover - gymnasium 1.0 had no enum
        _AUTORESET = "next-step"
else:  # pragma: no cover - exercised where gymnasium is missing
    _Base = object
    _AUTORESET = "next-step"

SeedArg = Union[int, Sequence[int], None]


class VectorEnv(_Base):
    """N copies of one grove environment stepped together (a ``gymnasium.vector.VectorEnv``
    when Gymnasium is installed). Make one with ``grove.make_vec``.

    Shapes: N = ``num_envs``, O observation values, S state values, A actions.

    - ``reset(seed=None, options=None) -> (obs float32 [N, O], {})``
    - ``step(actions int [N]) -> (obs float32 [N, O], rewards float64 [N], terminations bool [N],
      truncations bool [N], {})``
    - ``get_state() -> float32 [N, S]`` and ``set_state(states)``: the full environment states
      (what a planner's roots are), which Gymnasium's API lacks.
    - ``observe(states float32 [L, S]) -> float32 [L, O]``.

    Autoreset is Gymnasium 1.x's default, next-step: the step after an episode ends
    (``terminations | truncations``) resets that environment instead of stepping it, returns its
    first observation with reward 0 and both flags false, and ignores its action (which must
    still be a valid action). ``truncations`` is true on the ``max_episode_steps``-th step of an
    episode (grove's limits: 200 for the classic-control tasks, as in the thesis, not
    Gymnasium's 500 for CartPole-v1).

    ``reset(options={"reset_mask": mask})`` restarts only the environments where ``mask``
    (bool [N]) is true, as Gymnasium's ``SyncVectorEnv`` does.

    The GIL is released while the environments step.
    """

    metadata = {"autoreset_mode": _AUTORESET, "render_modes": []}
    render_mode = None

    def __init__(
        self,
        env: str,
        num_envs: int = 1,
        seed: SeedArg = None,
        *,
        max_episode_steps: Optional[int] = None,
    ):
        self._core = _grove.VecEnvCore(env, num_envs, max_episode_steps)
        self._seed = seed
        self._reset_once = False
        self.num_envs = self._core.num_envs
        self.closed = False
        o, a = self._core.obs_size, self._core.num_actions
        self.single_observation_space = _spaces.observation_space(o)
        self.single_action_space = _spaces.action_space(a)
        self.observation_space = _spaces.observation_space(o, self.num_envs)
        self.action_space = _spaces.action_space(a, self.num_envs)

    # ----- Gymnasium's vector API -----

    def reset(
        self,
        *,
        seed: SeedArg = None,
        options: Optional[dict] = None,
    ) -> tuple:
        """reset(*, seed=None, options=None) -> (obs float32 [N, O], infos {})

        ``seed``: an int (the batch's start states; environment ``i`` from stream ``i``), a list of
        N ints (one per environment), or None (new start states; the first reset uses
        ``make_vec``'s seed). ``options={"reset_mask": mask}`` (bool [N]) restarts only the
        masked environments and keeps the others as they are.
        """
        if options and options.get("reset_mask") is not None:
            if seed is not None:
                raise ValueError("reset(): give either seed or options['reset_mask'], not both")
            obs = self._core.reset_masked(options["reset_mask"])
            return obs, {}
        if seed is None and not self._reset_once:
            seed = self._seed
        if seed is not None and _spaces.HAVE_GYMNASIUM:
            # What gymnasium's VectorEnv.reset does with a seed: seed its np_random.
            if isinstance(seed, (int, np.integer)):
                super().reset(seed=int(seed))
        self._reset_once = True
        return self._core.reset(seed), {}

    def step(self, actions) -> tuple:
        """step(actions) -> (obs float32 [N, O], rewards float64 [N], terminations bool [N],
        truncations bool [N], infos {})

        ``actions``: integers [N] in ``0..A``.
        """
        obs, rewards, terminations, truncations = self._core.step(actions)
        return obs, rewards, terminations, truncations, {}

    def close(self, **kwargs: Any) -> None:
        """Nothing to release; marks the environments closed."""
        self.closed = True

    # ----- what planning needs -----

    def get_state(self) -> np.ndarray:
        """get_state() -> float32 [N, S]: a copy of every environment's full state."""
        return self._core.get_state()

    def set_state(self, states) -> None:
        """set_state(states float32 [N, S]): replaces every environment's state. Step counts and
        pending autoresets stay as they are (``reset`` clears them)."""
        self._core.set_state(states)

    def observe(self, states) -> np.ndarray:
        """observe(states float32 [L, S]) -> float32 [L, O]: observations of any states."""
        return self._core.observe(states)

    @property
    def elapsed_steps(self) -> np.ndarray:
        """int64 [N]: steps since each environment's last reset."""
        return self._core.elapsed_steps

    @property
    def autoreset_pending(self) -> np.ndarray:
        """bool [N]: environments whose next ``step`` starts a new episode."""
        return self._core.autoreset_pending

    @property
    def env_name(self) -> str:
        """grove's name of the environment (``cartpole``, ``acrobot-norm``...)."""
        return self._core.name

    @property
    def state_size(self) -> int:
        """S."""
        return self._core.state_size

    @property
    def obs_size(self) -> int:
        """O."""
        return self._core.obs_size

    @property
    def num_actions(self) -> int:
        """A."""
        return self._core.num_actions

    @property
    def max_episode_steps(self) -> int:
        """Steps per episode before truncation."""
        return self._core.max_episode_steps

    def __repr__(self) -> str:
        return f"grove.VectorEnv({self.env_name!r}, num_envs={self.num_envs})"


def make_vec(
    env: str,
    num_envs: int = 1,
    seed: SeedArg = None,
    *,
    max_episode_steps: Optional[int] = None,
) -> VectorEnv:
    """make_vec(env, num_envs=1, seed=None, *, max_episode_steps=None) -> VectorEnv

    ``num_envs`` copies of a grove environment (``"cartpole"``, ``"mountaincar"``, ``"acrobot"``,
    ``"racecar"``, each also ``-norm``; Gymnasium ids such as ``"CartPole-v1"`` are accepted) with
    Gymnasium's vector API. ``seed`` is used by the first ``reset()`` that has none;
    ``max_episode_steps`` overrides the environment's episode limit. See ``VectorEnv``.
    """
    return VectorEnv(env, num_envs, seed, max_episode_steps=max_episode_steps)
