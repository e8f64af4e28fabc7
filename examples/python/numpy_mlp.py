"""Drives grove's search with a network written in Python: a PyTorch-style two-headed MLP in
plain numpy, called once per simulation wave with the new leaves of all trees.

    python examples/python/numpy_mlp.py             # a freshly initialized network
    python examples/python/numpy_mlp.py runs/<run>  # the network `grove.train` trained there

Any callable `f(obs [L, O] float32) -> (priors [L, A], values [L])` works the same way, e.g. a
PyTorch module wrapped as `lambda x: [t.detach().numpy() for t in net(torch.from_numpy(x))]`.
The script checks that the numpy network searches exactly like grove's built-in one with the same
weights (the same visit counts on every tree) and prints both throughputs.
"""

import sys
import time

import numpy as np

import grove


class Linear:
    """torch.nn.Linear: y = x W^T + b, W [out, in], initialized U(-1/sqrt(in), 1/sqrt(in))."""

    def __init__(self, n_in, n_out, rng):
        bound = 1.0 / np.sqrt(n_in)
        self.weight = rng.uniform(-bound, bound, (n_out, n_in)).astype(np.float32)
        self.bias = rng.uniform(-bound, bound, n_out).astype(np.float32)

    def __call__(self, x):
        return x @ self.weight.T + self.bias


def elu(x):
    return np.where(x > 0, x, np.expm1(np.minimum(x, 0)))


class PolicyValueNet:
    """obs -> ELU(l1) -> ELU(l2) -> (softmax(policy), value): the thesis's network (A-2-2),
    with grove's parameter names, so `load_state_dict(grove.read_weights(...))` loads a run."""

    def __init__(self, obs, actions, hidden=256, seed=0):
        rng = np.random.default_rng(seed)
        self.l1 = Linear(obs, hidden, rng)
        self.l2 = Linear(hidden, hidden, rng)
        self.policy = Linear(hidden, actions, rng)
        self.value = Linear(hidden, 1, rng)

    def state_dict(self):
        return {
            f"{name}.{p}": getattr(getattr(self, name), p)
            for name in ("l1", "l2", "policy", "value")
            for p in ("weight", "bias")
        }

    def load_state_dict(self, weights):
        for key, array in weights.items():
            layer, p = key.split(".")
            setattr(getattr(self, layer), p, np.asarray(array, dtype=np.float32))

    def __call__(self, obs):
        h = elu(self.l2(elu(self.l1(obs))))
        logits = self.policy(h)
        z = np.exp(logits - logits.max(axis=1, keepdims=True))
        return z / z.sum(axis=1, keepdims=True), self.value(h)[:, 0]


B, N = 1024, 32
net = PolicyValueNet(obs=4, actions=2, hidden=256)
if len(sys.argv) > 1:
    net.load_state_dict(grove.read_weights(sys.argv[1]))  # a run folder or a weights file
    print(f"loaded the network of {sys.argv[1]}")
hidden = net.l1.weight.shape[0]

envs = grove.make_vec("cartpole", num_envs=B)
envs.reset(seed=0)
roots = envs.get_state()

python_planner = grove.Planner("cartpole", preset="thesis", trees=B, simulations=N, evaluator=net)
builtin = grove.Planner("cartpole", preset="thesis", trees=B, simulations=N, evaluator="mlp",
                        hidden=hidden)
builtin.set_weights(net.state_dict())  # the same parameters in grove's own network

for planner in (python_planner, builtin):
    planner.plan(roots)  # warm-up
    start = time.perf_counter()
    result = planner.plan(roots)
    seconds = time.perf_counter() - start
    print(f"{planner.evaluator:>26}: {B * N / seconds:>12,.0f} simulations/s "
          f"(B = {B}, n = {N}, h = {hidden})")

a, b = python_planner.plan(roots), builtin.plan(roots)
same = np.all(a.visit_counts == b.visit_counts, axis=1).sum()
print(f"same visit counts on {same} of {B} trees; tree 0: {a.visit_counts[0]}, "
      f"pi {a.policy[0]}, V {a.root_value[0]:.3f}")
