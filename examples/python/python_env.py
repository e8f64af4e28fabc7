"""A Gymnasium environment grove does not have, planned through its state:
`python examples/python/python_env.py` (needs gymnasium).

Taxi-v4's state is one integer on the unwrapped environment, which can be read and set, so a
batch of states steps it row by row: any environment whose state can be read and set goes the
same way. grove calls `step` once per simulation wave for the leaves of all trees, and here a
Python evaluator too: V(s) = gamma^(d + 1), d the moves from the taxi to the destination around
the walls (a breadth-first search over Taxi's own transition table), uniform priors. 16 taxis with their passenger on board, at random places, each planned
with 200 simulations per move (mctx's PUCT, the muzero preset without root noise, gamma 0.95), drive until they have dropped
the passenger at its destination or 30 moves have passed.
"""

import numpy as np

import grove

try:
    import gymnasium as gym
except ImportError:
    raise SystemExit("this example needs gymnasium: pip install gymnasium")


class Taxi:
    state_size, num_actions, name = 1, 6, "Taxi-v4"

    def __init__(self):
        self.core = gym.make("Taxi-v4").unwrapped
        self.core.reset(seed=0)

    def step(self, states, actions):
        nxt, rew, done = [], [], []
        for s, a in zip(states[:, 0].astype(int), actions):
            self.core.s = int(s)
            s2, r, term, _, _ = self.core.step(int(a))
            nxt.append(s2)
            rew.append(r / 20.0)  # rewards in [-0.5, 1]
            done.append(term)
        return np.array(nxt, np.float32)[:, None], np.array(rew, np.float32), np.array(done)


def distance_evaluator(env):
    """V(s) = gamma^(d + 1) with d the taxi's moves to the destination around the walls."""
    # Moves to each destination from every cell, around the walls: a breadth-first search
    # backwards over the four moves of Taxi's transition table (P[s][a] = [(p, s', r, done)]).
    moves = {}
    for dest in range(4):
        goal = env.core.locs[dest]
        dist, frontier = {goal: 0}, [goal]
        while frontier:
            nxt = []
            for r in range(5):
                for c in range(5):
                    if (r, c) in dist:
                        continue
                    s = env.core.encode(r, c, 4, dest)
                    for a in range(4):
                        r2, c2, _, _ = env.core.decode(env.core.P[s][a][0][1])
                        if (r2, c2) in frontier:
                            dist[(r, c)] = dist[(r2, c2)] + 1
                            nxt.append((r, c))
                            break
            frontier = nxt
        moves[dest] = dist

    def distance_value(obs):  # obs [L, 1]: the states (a Python environment's default)
        values = []
        for s in obs[:, 0].astype(int):
            row, col, passenger, dest = env.core.decode(s)
            if passenger != 4:  # delivered (or never picked up): nothing more to gain
                values.append(0.0)
                continue
            values.append(0.95 ** (moves[dest][(row, col)] + 1))
        return np.full((len(obs), 6), 1 / 6, np.float32), np.array(values, np.float32)

    return distance_value


def main():
    env = Taxi()
    b = 16

    distance_value = distance_evaluator(env)
    planner = grove.Planner(env, preset="muzero", trees=b, simulations=200,
                            evaluator=distance_value, config={"gamma": 0.95, "root_noise": None})
    rng = np.random.default_rng(0)
    # Random taxi positions and destinations, the passenger in the taxi (index 4).
    states = np.array([[env.core.encode(rng.integers(5), rng.integers(5), 4, d)]
                       for d in rng.integers(4, size=b)], np.float32)
    finished = np.zeros(b, bool)
    for _ in range(30):
        actions = planner.plan(states).action
        nxt, _, done = env.step(states, actions)
        states = np.where(finished[:, None], states, nxt)
        finished |= done
        if finished.all():
            break
    print(f"{finished.sum()} of {b} taxis delivered their passenger")
    assert finished.mean() >= 0.75


if __name__ == "__main__":
    main()
