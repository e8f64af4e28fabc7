"""Plays 128 CartPole episodes at once, one search tree each, with tree reuse:
`python examples/python/plan.py` (after `pip install ./python`).

Each decision is one `plan()` over all 128 trees (UCT with random rollouts of 20 steps, 32
simulations per tree); the real environments (`grove.make_vec`, Gymnasium's vector API) take the
chosen actions, and `advance` takes the same actions inside the planner, so each tree keeps the
subtree under its action. Gymnasium's next-step autoreset starts a new episode on the step after
one ends; those trees start again from the new episode's state (`reset_mask`, `reset_states`).
"""

import time

import numpy as np

import grove

B = 128
N = 32
envs = grove.make_vec("cartpole", num_envs=B, seed=0)  # 200-step episodes, as in the thesis
envs.reset()
planner = grove.Planner(
    "cartpole",
    preset="uct",
    trees=B,
    simulations=N,
    evaluator="rollout",
    rollout_depth=20,
)
print(planner, "|", planner.backend_note)

result = planner.plan(envs.get_state())  # fresh roots [B, S]
returns = np.zeros(B)
finished = []
start = time.perf_counter()
decisions = 0
while len(finished) < B:
    restarting = envs.autoreset_pending  # these environments start a new episode in this step
    obs, rewards, terminations, truncations, infos = envs.step(result.action)
    planner.advance(result.action, reset_mask=restarting, reset_states=envs.get_state())
    result = planner.plan()  # continues from the reused subtrees
    decisions += 1
    returns += rewards
    for i in np.flatnonzero(terminations | truncations):
        finished.append(returns[i])
        returns[i] = 0.0
seconds = time.perf_counter() - start
print(f"{len(finished)} episodes, mean return {np.mean(finished):.1f} (200 is the limit)")
print(
    f"{decisions} decisions of {B} trees in {seconds:.1f} s: "
    f"{decisions * B * N / seconds:,.0f} simulations/s"
)
print("tree 0 now: visits", result.visit_counts[0], "Q", result.q[0], "pi", result.policy[0])
