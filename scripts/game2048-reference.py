#!/usr/bin/env python3
"""Gymnasium-2048 trajectories for grove's 2048 parity test (tests/game2048.rs).

Plays EPISODES episodes of `gymnasium_2048/TwentyFortyEight-v0` (gymnasium-2048 0.1.2) with
uniformly random actions (legal and illegal alike) from a seeded numpy generator, up to MAX_STEPS
steps each or until `terminated`, and writes tests/data/game2048/trajectories.json: per episode the
reset seed and the board after `reset`, per step the board before (16 exponents, row-major, from
`info["board"]`), the action, the reward, the board after the step (the tile spawned), terminated
and `info["is_legal"]`.

    python scripts/game2048-reference.py [OUT_FILE]

It assumes `gymnasium` and `gymnasium-2048==0.1.2` (and with it numpy and pygame) are importable,
e.g. `python3 -m venv VENV && VENV/bin/pip install gymnasium gymnasium-2048==0.1.2 numpy`. The
output is deterministic for given package versions (recorded in the file).
"""

import importlib.metadata
import json
import os
import sys

import gymnasium as gym
import gymnasium_2048  # noqa: F401  (registers the environment)
import numpy as np

ENV_ID = "gymnasium_2048/TwentyFortyEight-v0"
EPISODES = 40
MAX_STEPS = 400
ACTION_SEED = 2048
FIRST_RESET_SEED = 1000

OUT = os.path.join(
    os.path.dirname(os.path.abspath(__file__)), "..", "tests", "data", "game2048", "trajectories.json"
)


def board_of(info):
    board = np.asarray(info["board"])
    assert board.shape == (4, 4), board.shape
    return [int(x) for x in board.reshape(-1)]


def main():
    out = sys.argv[1] if len(sys.argv) > 1 else OUT
    env = gym.make(ENV_ID)
    actions = np.random.default_rng(ACTION_SEED)
    episodes = []
    for ep in range(EPISODES):
        seed = FIRST_RESET_SEED + ep
        _, info = env.reset(seed=seed)
        board = board_of(info)
        ep_out = {"seed": seed, "reset": board, "steps": []}
        for _ in range(MAX_STEPS):
            action = int(actions.integers(0, 4))
            _, reward, terminated, truncated, info = env.step(action)
            assert not truncated
            nxt = board_of(info)
            assert info["step_score"] == reward
            ep_out["steps"].append(
                {
                    "board": board,
                    "action": action,
                    "reward": int(reward),
                    "next": nxt,
                    "terminated": bool(terminated),
                    "is_legal": bool(info["is_legal"]),
                }
            )
            board = nxt
            if terminated:
                break
        episodes.append(ep_out)
    env.close()

    versions = {p: importlib.metadata.version(p) for p in ("gymnasium", "gymnasium-2048", "numpy")}
    header = {
        "generator": "scripts/game2048-reference.py",
        "env_id": ENV_ID,
        "versions": versions,
        "episodes_played": EPISODES,
        "max_steps": MAX_STEPS,
        "action_seed": ACTION_SEED,
        "board": "16 log2 exponents, 0 = empty, row-major (info['board'])",
        "actions": "0 up, 1 right, 2 down, 3 left; uniform random, illegal ones included",
    }
    # One step per line: small and diffable.
    os.makedirs(os.path.dirname(os.path.abspath(out)), exist_ok=True)
    with open(out, "w") as f:
        f.write("{\n")
        for k, v in header.items():
            f.write(f"{json.dumps(k)}: {json.dumps(v)},\n")
        f.write('"episodes": [\n')
        for i, ep in enumerate(episodes):
            f.write(f'{{"seed": {ep["seed"]}, "reset": {json.dumps(ep["reset"], separators=(",", ":"))}, "steps": [\n')
            rows = [json.dumps(s, separators=(",", ":")) for s in ep["steps"]]
            f.write(",\n".join(rows))
            f.write("\n]}" + ("," if i + 1 < len(episodes) else "") + "\n")
        f.write("]\n}\n")
    steps = sum(len(ep["steps"]) for ep in episodes)
    legal = sum(s["is_legal"] for ep in episodes for s in ep["steps"])
    ended = sum(bool(ep["steps"]) and ep["steps"][-1]["terminated"] for ep in episodes)
    print(f"{out}: {len(episodes)} episodes ({ended} terminated), {steps} steps ({legal} legal)")


if __name__ == "__main__":
    main()
