"""grove.make_vec against Gymnasium: the same dynamics step for step from the same states, the same
next-step autoreset, and the vector API's shapes and dtypes."""

import json

import numpy as np
import pytest

import grove
from conftest import DATA

gym = pytest.importorskip("gymnasium")

# (grove name, Gymnasium id, state tolerance, angle components, near-threshold test on a state)
ENVS = [
    (
        "cartpole",
        "CartPole-v1",
        1e-5,
        (),
        lambda s: abs(abs(s[0]) - 2.4) < 1e-5 or abs(abs(s[2]) - 12 * 2 * np.pi / 360) < 1e-5,
    ),
    (
        "mountaincar",
        "MountainCar-v0",
        1e-5,
        (),
        lambda s: abs(s[0] - 0.5) < 1e-5 or (s[0] >= 0.5 and abs(s[1]) < 1e-5),
    ),
    (
        "acrobot",
        "Acrobot-v1",
        2e-5,
        (0, 1),
        lambda s: abs(-np.cos(s[0]) - np.cos(s[1] + s[0]) - 1.0) < 1e-5,
    ),
]


def gym_states(genv):
    return np.array([np.asarray(e.unwrapped.state, dtype=np.float64) for e in genv.envs])


def set_gym_states(genv, states):
    for e, s in zip(genv.envs, states):
        e.unwrapped.state = np.asarray(s, dtype=np.float64)


def state_diff(a, b, angles):
    d = np.abs(np.asarray(a, np.float64) - np.asarray(b, np.float64))
    for k in angles:
        d[..., k] = np.minimum(d[..., k], 2 * np.pi - d[..., k])
    return d


@pytest.mark.parametrize("name,gym_id,tol,angles,near", ENVS, ids=[e[0] for e in ENVS])
def test_steps_match_gymnasium_from_the_same_states(name, gym_id, tol, angles, near):
    """Every step starts both from the same (float32) states; rewards, flags and the next
    observations must agree. Truncation comes from a short episode limit. After an episode end
    Gymnasium's vector environment resets on the next step even though its state was set; grove's
    `set_state` makes the set state live (it steps from it): those steps are compared with a
    single grove environment stepped from the same state, and Gymnasium's reset is not."""
    n, limit, steps = 8, 40, 400
    genv = gym.make_vec(gym_id, num_envs=n, vectorization_mode="sync", max_episode_steps=limit)
    envs = grove.make_vec(name, n, max_episode_steps=limit)
    assert genv.metadata["autoreset_mode"] == envs.metadata["autoreset_mode"]
    genv.reset(seed=3)
    envs.reset(seed=3)
    one = grove.make_vec(name, 1, max_episode_steps=10_000)
    one.reset(seed=0)
    rng = np.random.default_rng(7)
    checked = resets = ends = 0
    pending = np.zeros(n, dtype=bool)
    for t in range(steps):
        states = gym_states(genv).astype(np.float32)
        set_gym_states(genv, states)
        envs.set_state(states)
        assert not envs.autoreset_pending.any(), "a state set by the user is live"
        actions = rng.integers(0, envs.num_actions, size=n)
        g_obs, g_rew, g_term, g_trunc, _ = genv.step(actions)
        obs, rew, term, trunc, infos = envs.step(actions)
        assert infos == {}
        assert obs.dtype == np.float32 and obs.shape == (n, envs.obs_size)
        assert rew.dtype == np.float64 and term.dtype == np.bool_ and trunc.dtype == np.bool_
        np.testing.assert_array_equal(trunc, g_trunc, err_msg=f"truncations at step {t}")
        new_states = gym_states(genv)
        for i in range(n):
            if pending[i]:
                # Gymnasium reset this environment (reward 0, flags false); grove stepped from the
                # state it was given, as one environment does from that state.
                resets += 1
                assert g_rew[i] == 0.0 and not g_term[i]
                one.set_state(states[i : i + 1])
                o1, r1, t1, _, _ = one.step(actions[i : i + 1])
                np.testing.assert_array_equal(obs[i], o1[0])
                assert rew[i] == r1[0] and term[i] == t1[0]
                term[i] = False
                continue
            if term[i] != g_term[i]:
                assert near(new_states[i]), f"{name}: termination differs at step {t}, env {i}"
                # Within rounding of the threshold: start both again from the same state.
                term[i] = g_term[i]
            else:
                assert rew[i] == g_rew[i], f"{name}: reward at step {t}, env {i}"
            np.testing.assert_allclose(obs[i], g_obs[i], rtol=0, atol=2 * tol)
            d = state_diff(envs.get_state()[i], new_states[i], angles)
            assert d.max() <= tol, f"{name}: state at step {t}, env {i} differs by {d.max()}"
            checked += 1
        ends += int(np.sum(term | trunc))
        if pending.any():
            # Gymnasium's step counters of the environments it reset start again at 0: so do
            # grove's (the states are set from Gymnasium's at the next step).
            envs.reset(options={"reset_mask": pending})
        pending = term | g_trunc
        if np.any(term != g_term):
            break
    print(f"{name}: {checked} steps compared, {resets} autoresets, {ends} episode ends")
    assert checked > steps * n // 2
    assert resets > 0 and ends > 0


def test_cartpole_matches_recorded_gymnasium_steps():
    """One step from every recorded state of tests/data/gym/CartPole-v1.json (Gymnasium 1.3.0,
    float64 states), as the Rust parity test does, through make_vec's set_state and step."""
    ref = json.loads((DATA / "CartPole-v1.json").read_text())
    envs = grove.make_vec("cartpole", 1, max_episode_steps=10_000)
    envs.reset(seed=0)
    compared = 0
    for ep in ref["episodes"]:
        prev = np.array(ep["reset_state"], dtype=np.float64)
        for t, a in enumerate(ep["actions"]):
            envs.set_state(prev.astype(np.float32)[None])
            obs, rew, term, trunc, _ = envs.step(np.array([a]))
            want = np.array(ep["states"][t], dtype=np.float64)
            np.testing.assert_allclose(envs.get_state()[0], want, rtol=0, atol=1e-5)
            np.testing.assert_allclose(obs[0], np.array(ep["obs"][t], np.float32), atol=1e-5)
            assert rew[0] == ep["rewards"][t]
            if ep["terminated"][t] != bool(term[0]):
                assert abs(abs(want[0]) - 2.4) < 1e-5 or abs(abs(want[2]) - 0.20944) < 1e-5
            prev = want
            compared += 1
            if term[0]:
                # The next step would autoreset: start the following record from a reset.
                envs.reset(seed=0)
    assert compared > 50


def test_spaces_and_gymnasium_vector_env():
    envs = grove.make_vec("acrobot", 3, seed=1)
    assert isinstance(envs, gym.vector.VectorEnv)
    assert isinstance(envs.single_observation_space, gym.spaces.Box)
    assert envs.single_observation_space.shape == (6,)
    assert envs.single_observation_space.dtype == np.float32
    assert envs.single_action_space == gym.spaces.Discrete(3)
    assert envs.observation_space.shape == (3, 6)
    assert envs.action_space == gym.spaces.MultiDiscrete([3, 3, 3])
    obs, info = envs.reset()
    assert obs.shape == (3, 6) and info == {}
    assert envs.get_state().shape == (3, 4) and envs.get_state().dtype == np.float32
    np.testing.assert_array_equal(envs.observe(envs.get_state()), obs)
    obs2, *_ = envs.step(envs.action_space.sample())
    assert envs.single_observation_space.contains(obs2[0])


def test_reset_seeds_are_deterministic():
    a = grove.make_vec("cartpole", 5)
    b = grove.make_vec("cartpole", 5)
    np.testing.assert_array_equal(a.reset(seed=11)[0], b.reset(seed=11)[0])
    assert not np.array_equal(a.reset(seed=12)[0], b.reset(seed=11)[0])
    # make_vec's seed is the first reset's; later resets without a seed draw new states.
    c = grove.make_vec("cartpole", 5, seed=11)
    first = c.reset()[0]
    np.testing.assert_array_equal(first, b.reset(seed=11)[0])
    assert not np.array_equal(c.reset()[0], first)
    # One seed per environment.
    per = grove.make_vec("cartpole", 2)
    o1 = per.reset(seed=[4, 9])[0]
    o2 = grove.make_vec("cartpole", 2).reset(seed=[4, 9])[0]
    np.testing.assert_array_equal(o1, o2)
    # The same seeds give the same autoreset episodes.
    for env in (a, b):
        env.reset(seed=5)
    for _ in range(60):
        act = np.ones(5, dtype=np.int64)
        np.testing.assert_array_equal(a.step(act)[0], b.step(act)[0])


def test_truncation_autoreset_and_masked_reset():
    envs = grove.make_vec("mountaincar", 2, max_episode_steps=3)
    obs0, _ = envs.reset(seed=0)
    for k in range(1, 4):
        obs, rew, term, trunc, _ = envs.step(np.array([1, 1]))
        np.testing.assert_array_equal(trunc, [k == 3, k == 3])
        assert list(rew) == [-1.0, -1.0]
    np.testing.assert_array_equal(envs.autoreset_pending, [True, True])
    obs, rew, term, trunc, _ = envs.step(np.array([0, 2]))  # the reset step
    assert list(rew) == [0.0, 0.0] and not term.any() and not trunc.any()
    np.testing.assert_array_equal(envs.elapsed_steps, [0, 0])
    np.testing.assert_array_equal(obs, envs.observe(envs.get_state()))
    before = envs.get_state()
    obs, _ = envs.reset(options={"reset_mask": np.array([False, True])})
    after = envs.get_state()
    np.testing.assert_array_equal(after[0], before[0])
    assert not np.array_equal(after[1], before[1])


def test_set_state_after_an_episode_end_steps_from_the_state():
    """A state set after an episode ended is live: the next step steps from it (no autoreset),
    as a fresh environment set to the same state does."""
    envs = grove.make_vec("cartpole", 1, max_episode_steps=10_000)
    envs.reset(seed=0)
    done = False
    while not done:
        _, _, term, trunc, _ = envs.step(np.array([0]))
        done = bool(term[0] or trunc[0])
    assert envs.autoreset_pending[0]
    s = np.array([[0.01, 0.02, 0.03, 0.04]], np.float32)
    envs.set_state(s)
    assert not envs.autoreset_pending[0]
    obs, rew, term, _, _ = envs.step(np.array([1]))
    fresh = grove.make_vec("cartpole", 1)
    fresh.reset(seed=1)
    fresh.set_state(s)
    want, want_rew, _, _, _ = fresh.step(np.array([1]))
    np.testing.assert_array_equal(obs, want)
    assert rew[0] == want_rew[0] == 1.0 and not term[0]
    assert envs.elapsed_steps[0] == 1, "the step count starts again at the set state"


def test_get_set_state_round_trip():
    envs = grove.make_vec("racecar", 4)
    envs.reset(seed=2)
    saved = envs.get_state()
    a = np.array([0, 1, 2, 3]) % envs.num_actions
    first = envs.step(a)[0]
    envs.set_state(saved)
    again = envs.step(a)[0]
    np.testing.assert_array_equal(first, again)


@pytest.mark.parametrize(
    "call,error,words",
    [
        (lambda: grove.make_vec("cartpol", 2), ValueError, "valid names"),
        (lambda: grove.make_vec(" cartpole", 2), ValueError, "whitespace"),
        (lambda: grove.make_vec("cartpole", 0), ValueError, "num_envs"),
        (lambda: grove.make_vec("cartpole", -1), OverflowError, None),
        (lambda: grove.make_vec("cartpole", 2, max_episode_steps=0), ValueError, "episode_limit"),
    ],
)
def test_bad_construction_raises(call, error, words):
    with pytest.raises(error, match=words):
        call()


def test_bad_calls_raise():
    envs = grove.make_vec("cartpole", 3)
    with pytest.raises(ValueError, match="reset"):
        envs.step(np.zeros(3, dtype=np.int64))
    envs.reset(seed=0)
    with pytest.raises(ValueError, match=r"shape \[3\]"):
        envs.step(np.zeros(4, dtype=np.int64))
    with pytest.raises(ValueError, match="integers"):
        envs.step(np.zeros(3, dtype=np.float32))
    with pytest.raises(ValueError, match="out of range"):
        envs.step(np.array([0, 2, 1]))
    with pytest.raises(ValueError, match="out of range"):
        envs.step(np.array([0, -1, 1]))
    with pytest.raises(ValueError, match="integers"):
        envs.step("left")
    with pytest.raises(ValueError, match=r"\[N, S\] = \[3, 4\]"):
        envs.set_state(np.zeros((3, 5), dtype=np.float32))
    with pytest.raises(ValueError, match="float32"):
        envs.set_state(np.zeros((3, 4)))
    with pytest.raises(ValueError, match="seed"):
        envs.reset(seed=[1, 2])
    with pytest.raises(ValueError, match="seed"):
        envs.reset(seed="x")
    with pytest.raises(ValueError, match="bool"):
        envs.reset(options={"reset_mask": np.array([1, 0, 1])})
    # Still usable.
    envs.step(np.array([0, 1, 0]))
    # A strided (non-contiguous) float32 array is accepted.
    big = np.zeros((3, 8), dtype=np.float32)
    envs.set_state(big[:, ::2])
    np.testing.assert_array_equal(envs.get_state(), np.zeros((3, 4), np.float32))


def test_threads_share_one_vector_env_without_deadlock():
    """Steps (the GIL released, the state locked) and reads from several threads at once."""
    import threading

    envs = grove.make_vec("cartpole", 512, seed=0)
    envs.reset()
    errors = []

    def work(k):
        try:
            for _ in range(300):
                if k % 2:
                    envs.step(np.ones(512, dtype=np.int64))
                else:
                    envs.set_state(envs.get_state())
                    envs.elapsed_steps
        except Exception as e:  # noqa: BLE001 - reported below
            errors.append(e)

    threads = [threading.Thread(target=work, args=(k,)) for k in range(4)]
    for t in threads:
        t.start()
    for t in threads:
        t.join(timeout=60)
    assert not any(t.is_alive() for t in threads) and errors == []
