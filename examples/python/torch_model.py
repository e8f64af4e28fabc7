"""PyTorch networks plan with grove: `python examples/python/torch_model.py [--require-torch]`.

1. **AlphaZero on CartPole with a torch policy-value network.** grove's planner searches B trees
   with the `torch.nn.Module` as its evaluator: one call per simulation wave with the new leaves of
   all trees as one batch `[L, O]`, under `torch.inference_mode()` (`torch.from_numpy` shares the
   arrays, no copy). The trees play CartPole; the search's policy targets and root values train
   the network with torch's Adam, and the trained network plans the next round.
2. **A MuZero-style torch model through mctx's interface.** `grove.muzero_policy` with a
   `recurrent_fn` whose dynamics and prediction are torch modules over embeddings.

Checks (the script fails if one does not hold):
- the torch evaluator searches like grove's built-in MLP with the same weights (the module has the
  built-in network's layout and parameter names, so `set_weights(state_dict)` copies it): the same
  root visit counts on at least 90% of the trees (float32 sums in another order, and torch's
  kernels differ from CPU to CPU, can flip a near-tie);
- training lowers the loss on the search's targets (KL to the policy targets plus the value's
  squared error) to less than half of the untrained network's;
- the torch `recurrent_fn` and the same weights in NumPy give the same root visit counts on at
  least 90% of the roots.

Where torch is not installed the script says so and stops (`--require-torch`: an error); CI
installs torch and runs it with `--require-torch`.
"""

import argparse
import sys
import time

import numpy as np

import grove

B, N, HIDDEN = 64, 32, 64


def alphazero(torch, nn):
    class PolicyValueNet(nn.Module):
        """obs -> ELU(l1) -> ELU(l2) -> (policy logits, value): grove's built-in network."""

        def __init__(self, obs, actions, hidden):
            super().__init__()
            self.l1, self.l2 = nn.Linear(obs, hidden), nn.Linear(hidden, hidden)
            self.policy, self.value = nn.Linear(hidden, actions), nn.Linear(hidden, 1)

        def forward(self, x):
            h = nn.functional.elu(self.l2(nn.functional.elu(self.l1(x))))
            return self.policy(h), self.value(h)[:, 0]

    torch.manual_seed(0)
    net = PolicyValueNet(4, 2, HIDDEN)

    def evaluate(obs):
        """grove's evaluator: obs float32 [L, O] -> (priors [L, A], values [L])."""
        with torch.inference_mode():
            logits, value = net(torch.from_numpy(obs))
            return torch.softmax(logits, dim=1).numpy(), value.numpy()

    planner = grove.Planner("cartpole", preset="thesis", trees=B, simulations=N, evaluator=evaluate)
    builtin = grove.Planner("cartpole", preset="thesis", trees=B, simulations=N, evaluator="mlp",
                            hidden=HIDDEN)
    envs = grove.make_vec("cartpole", num_envs=B)
    envs.reset(seed=0)
    rng = np.random.default_rng(0)

    def self_play(steps):
        """steps moves in each of the B environments: observations [steps * B, O], the search's
        policy targets [steps * B, A] and root values [steps * B]."""
        obs, pis, values = [], [], []
        for _ in range(steps):
            states = envs.get_state()
            result = planner.plan(states)
            obs.append(envs.observe(states))
            pis.append(result.policy)
            values.append(result.root_value)
            u = rng.uniform(size=(B, 1))
            actions = (u > np.cumsum(result.policy, axis=1)).sum(axis=1).clip(0, 1)
            envs.step(actions)
        return (torch.from_numpy(np.concatenate(obs)), torch.from_numpy(np.concatenate(pis)),
                torch.from_numpy(np.concatenate(values)))

    def loss_of(obs, pi, value):
        """KL(pi || p) (the cross-entropy less the targets' own entropy, so a perfect fit is 0)
        plus the value's squared error in units of 10 steps of CartPole's return."""
        logits, v = net(obs)
        log_pi = torch.log(pi.clamp_min(1e-12))
        kl = (pi * (log_pi - torch.log_softmax(logits, dim=1))).sum(dim=1).mean()
        return kl + ((v - value) / 10.0).pow(2).mean()

    optimizer = torch.optim.Adam(net.parameters(), lr=3e-3)
    first = None
    start = time.perf_counter()
    for iteration in range(4):
        data = self_play(8)
        with torch.no_grad():
            before = float(loss_of(*data))
        first = before if first is None else first
        for _ in range(100):
            optimizer.zero_grad()
            loss = loss_of(*data)
            loss.backward()
            optimizer.step()
        print(f"iteration {iteration}: {len(data[0])} positions, loss {before:.3f} -> "
              f"{float(loss.detach()):.3f}, mean root value {float(data[2].mean()):.1f}")
    with torch.no_grad():
        last = float(loss_of(*data))
    print(f"AlphaZero with a torch network: 4 iterations in {time.perf_counter() - start:.1f} s, "
          f"loss {first:.3f} -> {last:.3f}")
    assert last < 0.5 * first, f"training did not lower the loss: {first:.3f} -> {last:.3f}"

    # The torch evaluator against grove's own network with the same (trained) weights.
    builtin.set_weights({k: v.detach().numpy() for k, v in net.state_dict().items()})
    states = envs.get_state()
    a, b = planner.plan(states), builtin.plan(states)
    same = int(np.all(a.visit_counts == b.visit_counts, axis=1).sum())
    print(f"torch evaluator and grove's MLP with the same weights: the same visits on {same} "
          f"of {B} trees")
    assert same >= 0.9 * B


def muzero(torch, nn):
    E, A, H = 16, 4, 64
    torch.manual_seed(1)
    dynamics = nn.Sequential(nn.Linear(E + A, H), nn.Tanh(), nn.Linear(H, E + 1))
    prediction = nn.Sequential(nn.Linear(E, H), nn.Tanh(), nn.Linear(H, A + 1))
    eye = torch.eye(A)

    def torch_recurrent(params, rng_key, action, embedding):
        with torch.inference_mode():
            x = torch.cat([torch.from_numpy(embedding), eye[torch.from_numpy(action)]], dim=1)
            out = dynamics(x)
            nxt = torch.tanh(out[:, :E])
            pred = prediction(nxt)
            return grove.RecurrentFnOutput(
                reward=out[:, E].numpy(), discount=np.full(len(action), 0.99, np.float32),
                prior_logits=pred[:, :A].numpy(), value=pred[:, A].numpy(),
            ), nxt.numpy()

    w = {k: v.detach().numpy().astype(np.float64) for k, v in
         {**{f"d{k}": v for k, v in dynamics.state_dict().items()},
          **{f"p{k}": v for k, v in prediction.state_dict().items()}}.items()}

    def numpy_recurrent(params, rng_key, action, embedding):
        x = np.concatenate([embedding, np.eye(A)[action]], axis=1)
        out = np.tanh(x @ w["d0.weight"].T + w["d0.bias"]) @ w["d2.weight"].T + w["d2.bias"]
        nxt = np.tanh(out[:, :E])
        pred = np.tanh(nxt @ w["p0.weight"].T + w["p0.bias"]) @ w["p2.weight"].T + w["p2.bias"]
        return grove.RecurrentFnOutput(
            reward=out[:, E], discount=np.full(len(action), 0.99), prior_logits=pred[:, :A],
            value=pred[:, A],
        ), nxt.astype(np.float32)

    emb = np.tanh(np.random.default_rng(2).standard_normal((B, E))).astype(np.float32)
    with torch.inference_mode():
        pred = prediction(torch.from_numpy(emb)).numpy()
    root = grove.RootFnOutput(prior_logits=pred[:, :A], value=pred[:, A], embedding=emb)
    a = grove.muzero_policy(None, 0, root, torch_recurrent, N, dirichlet_fraction=0.0)
    b = grove.muzero_policy(None, 0, root, numpy_recurrent, N, dirichlet_fraction=0.0)
    va, vb = a.search_tree.summary().visit_counts, b.search_tree.summary().visit_counts
    same = int(np.all(va == vb, axis=1).sum())
    print(f"muzero_policy with a torch recurrent_fn and with its NumPy twin: the same visits on "
          f"{same} of {B} roots; root 0 {va[0]}")
    assert (va.sum(axis=1) == N).all() and same >= 0.9 * B


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--require-torch", action="store_true")
    args = ap.parse_args()
    try:
        import torch
        from torch import nn
    except ImportError:
        if args.require_torch:
            sys.exit("torch is required (--require-torch) but is not installed")
        print("torch is not installed here: nothing to run (pip install torch)")
        return
    torch.set_num_threads(1)  # grove's threads and torch's would share the same cores
    alphazero(torch, nn)
    muzero(torch, nn)


if __name__ == "__main__":
    main()
