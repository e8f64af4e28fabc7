#!/usr/bin/env python3
"""Cost ratio c_train / c_sim of a thesis-like Python AlphaZero stack.

Measures, on this machine, the cost structure of the code behind the thesis
"Generalization and locality in the AlphaZero algorithm" (A. Deichler;
public code annadeichler/tree-rl-adaptive, built on tmoer/alphazero_singleplayer).
This is an independent re-implementation of the *cost structure* only (no code
copied); see docs/results/costmodel/thesis-ratio.md for the references.

Per MCTS simulation (as in tree_search/MCTS_openai_adaptive.py, MCTS_step):
  * copy.deepcopy of the environment at the root,
  * one env.step per tree level walked (selection steps the copied emulator
    along the whole path; the walk stops at the first unexpanded action, which
    is expanded, or at a terminal child),
  * at the new leaf: one batch-1 network call for the policy (State.__init__)
    and, unless terminal, one more batch-1 call for the value (State.evaluate),
  * backup with per-node Python bookkeeping.
Per decision (MCTS()): one extra deepcopy, and one extra batch-1 policy call
at the root (agent.select_action).  The tree is reused across decisions.

Per training step (agent.train_network): assemble a minibatch of 16 from a
Python list of (s, V, pi) tuples (utils.Database.__next__), one gradient step
of loss = 0.5*MSE(V) + mean softmax-CE(pi) with global-norm clipping 2.0 and
Adam.

Frameworks (each in its own subprocess, one thread each):
  torch         PyTorch eager, torch.set_num_threads(1)
  tf1           TensorFlow graph mode through tf.compat.v1 + Session.run with
                feed_dict, fetch list as in the thesis (closest to TF 1.14)
  keras_call    Keras 3 model(x) in eager mode, train_on_batch
  keras_predict Keras model.predict(x) on one row (the slow Keras idiom)

c_sim and c_train (and c_env) are measured in alternating blocks inside one
process, so each repeat gives one ratio under the same load.

Usage:
  /tmp/thesis-venv/bin/python scripts/thesis-cost/harness.py            # all
  ... harness.py --frameworks torch,tf1 --repeats 7 --out FILE
"""

import argparse
import copy
import json
import os
import platform
import random
import statistics
import subprocess
import sys
import time

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("MKL_NUM_THREADS", "1")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("TF_NUM_INTRAOP_THREADS", "1")
os.environ.setdefault("TF_NUM_INTEROP_THREADS", "1")
os.environ.setdefault("TF_CPP_MIN_LOG_LEVEL", "2")
os.environ.setdefault("CUDA_VISIBLE_DEVICES", "")
ENV_BACKEND = "gymnasium"   # or "gym" (thesis-era gym 0.15), chosen in worker()

import numpy as np  # noqa: E402

# Table A-1 of the thesis (thesis.txt lines 773-779): lr, batch, Adam eps, h1=h2,
# c_MAX of the decayed UCB constant (early training), beta of the return
# normalisation (None = not used, as for mountain car).
# Gradient clip 2.0 from hypes/alphago_acrobot.json (solver.clip_norm).
ENVS = {
    "CartPole-v1": dict(lr=1e-3, batch=16, eps=1e-4, hidden=256, c=0.8, beta=1e-3, eta=1e3),
    "MountainCar-v0": dict(lr=1e-3, batch=16, eps=1e-6, hidden=128, c=5.0, beta=None, eta=None),
    "Acrobot-v1": dict(lr=5e-4, batch=16, eps=1e-4, hidden=256, c=1.0, beta=1e-3, eta=1e3),
}
# CartPole-v1 above uses the thesis's normalised reward r_t,norm (Appendix A-1;
# CartPoleWrapper name 'CartPole-vr': 0.005 per step, -1 on failure).  The raw
# +1 reward makes the tree a single greedy trace into a terminal state (thesis
# section 3-1, Figure 3-1a), which changes env steps and network calls per
# simulation; it is measured as the extra entry "CartPole-v1-raw".
ENVS["CartPole-v1-raw"] = dict(ENVS["CartPole-v1"])
NORMALISED_REWARD = {"CartPole-v1"}
# the thesis-era gym (0.15) is made with CartPole-v0 (utils/utils_tf.py create_environment);
# the dynamics are those of v1, only the (stripped) TimeLimit differs.
OLD_GYM_NAME = {"CartPole-v1": "CartPole-v0"}
CLIP_NORM = 2.0
DB_SIZE = 5000          # Table A-1 "db size"
MAX_EP_STEPS = 200      # hypes/alphago_acrobot.json max_ep_steps


# ----------------------------------------------------------------------------
# Environment, thesis style: gym.make(...) with the TimeLimit layer stripped
# (utils/env_wrappers.py: `self.env = env.env`), wrapped in a thin object whose
# step returns the old 4-tuple.  This whole object is what gets deep-copied.
# ----------------------------------------------------------------------------
class ThinWrapper:
    def __init__(self, name, seed):
        self.name = name
        self.norm_reward = name in NORMALISED_REWARD
        if name.endswith("-raw"):
            name = name[:-len("-raw")]
        self.env_seed = seed
        if ENV_BACKEND == "gymnasium":
            import gymnasium as gym
            self.env = gym.make(name).unwrapped
            self.env.reset(seed=seed)
            self._new_api = True
        else:  # thesis-era gym: gym.make(...).env strips TimeLimit, env.seed(...)
            import gym
            self.env = gym.make(OLD_GYM_NAME.get(name, name)).env
            self.env.seed(seed)
            self._new_api = False
        self.action_space = self.env.action_space
        self.observation_space = self.env.observation_space

    def step(self, a):
        if self._new_api:
            s, r, term, _trunc, info = self.env.step(a)
        else:
            s, r, term, info = self.env.step(a)
        if self.norm_reward:
            r = -1.0 if term else 0.005
        return s, r, term, info

    def reset(self):
        if self._new_api:
            return self.env.reset()[0]
        return self.env.reset()


# ----------------------------------------------------------------------------
# MCTS in the thesis's style (own code).  `net` has predict_pi(x), predict_v(x)
# for x of shape (1, obs_dim), each one framework call.
# ----------------------------------------------------------------------------
class Action:
    __slots__ = ("index", "parent_state", "W", "n", "Q", "child_state")

    def __init__(self, index, parent_state, q_init=0.0):
        self.index = index
        self.parent_state = parent_state
        self.W = 0.0
        self.n = 0
        self.Q = q_init
        self.child_state = None

    def update(self, R):
        self.n += 1
        self.W += R
        self.Q = float(self.W) / self.n


class State:
    __slots__ = ("index", "r", "terminal", "parent_action", "na", "priors",
                 "child_actions", "n", "V", "returns")

    def __init__(self, index, r, terminal, parent_action, na, net, counter):
        self.index = index
        self.r = r
        self.terminal = terminal
        self.parent_action = parent_action
        self.na = na
        self.returns = []
        self.n = 0
        # policy call happens for every new node, terminal or not
        self.priors = np.squeeze(net.predict_pi(np.asarray(index, dtype=np.float32)[None, :]))
        counter[0] += 1
        if terminal:
            self.V = 0.0
        else:
            self.V = net.predict_v(np.asarray(index, dtype=np.float32)[None, :])
            counter[0] += 1
        v0 = float(np.squeeze(self.V))
        self.child_actions = [Action(a, self, v0) for a in range(na)]

    def select(self, c, nu=0.0, sigma=1.0):
        sq = np.sqrt(self.n)
        Q = [(ca.Q - nu) / sigma for ca in self.child_actions]
        U = [c * (sq / (1 + ca.n)) for ca in self.child_actions]
        scores = np.squeeze(np.array([Q]) + self.priors * np.array([U]))
        winners = np.argwhere(scores == np.max(scores)).flatten()
        return self.child_actions[random.choice(list(winners))]


def mcts_step(env, root, net, c, gamma, counter, steps, norm):
    state = root
    mcts_env = copy.deepcopy(env)
    while True:
        action = state.select(c, norm["nu"], norm["sigma"])
        s1, r, t, _ = mcts_env.step(action.index)
        steps[0] += 1
        if action.child_state is not None:
            state = action.child_state
        else:
            state = State(s1, r, t, action, state.na, net, counter)
            action.child_state = state
            break
        if state.terminal:
            break
    R = float(np.squeeze(state.V))
    while state.parent_action is not None:
        R = state.r + gamma * R
        action = state.parent_action
        action.update(R)
        state = action.parent_state
        state.n += 1
        state.returns.append(R)


def search(env, root, root_index, net, n_mcts, c, gamma, counter, steps, norm):
    _unused = copy.deepcopy(env)  # MCTS(): mcts_env = copy.deepcopy(Env)
    if root is None:
        root = State(root_index, 0.0, False, None, env.action_space.n, net, counter)
    else:
        root.parent_action = None
    for _ in range(n_mcts):
        mcts_step(env, root, net, c, gamma, counter, steps, norm)
    # agent.select_action: one more policy call at the root
    net.predict_pi(np.asarray(root.index, dtype=np.float32)[None, :])
    counter[0] += 1
    counts = np.array([float(ca.n) for ca in root.child_actions], dtype=np.float32)
    pi = counts / counts.sum()
    return root, pi


def update_norm(norm, root, t):
    """Return normalisation of the thesis (eq. 3-7): exponential moving first and
    second moments of the root returns, bias-corrected step size."""
    b = norm["beta"]
    if b is None:
        return
    beta = b * (1 - (1 - b) ** (t + 1)) ** (-1)
    rets = np.asarray(root.returns, dtype=np.float64)
    norm["nu"] = (1 - beta) * norm["nu"] + beta * np.mean(rets)
    norm["eta"] = (1 - beta) * norm["eta"] + beta * np.mean(rets ** 2)
    norm["sigma"] = float(np.sqrt(max(norm["eta"] - norm["nu"] ** 2, 1e-8)))


def sim_block(env_name, net, n_sims, n_mcts, seed, gamma=1.0):
    """Run decisions until n_sims simulations were made.  Times search() and the
    return-normalisation update; the real env.step is not timed here."""
    cfg = ENVS[env_name]
    c = cfg["c"]
    norm = dict(beta=cfg["beta"], nu=0.0, sigma=1.0, eta=cfg["eta"] or 0.0)
    env = ThinWrapper(env_name, seed)
    rng = np.random.RandomState(seed)
    random.seed(seed)
    s = env.reset()
    root = None
    t_ep = 0
    done_sims = 0
    counter = [0]
    steps = [0]
    elapsed = 0.0
    depths = []
    while done_sims < n_sims:
        t0 = time.perf_counter()
        root, pi = search(env, root, s, net, n_mcts, c, gamma, counter, steps, norm)
        update_norm(norm, root, t_ep)
        elapsed += time.perf_counter() - t0
        done_sims += n_mcts
        a = int(rng.choice(len(pi), p=pi))
        s1, r, term, _ = env.step(a)       # real step, not timed here
        t_ep += 1
        nxt = root.child_actions[a].child_state
        if term or t_ep >= MAX_EP_STEPS or nxt is None or nxt.terminal:
            depths.append(t_ep)
            s = env.reset()
            root = None
            t_ep = 0
        else:
            root = nxt
            s = s1
    depths.append(t_ep)
    return dict(c_sim=elapsed / done_sims, sims=done_sims,
                mean_episode_len=float(np.mean(depths)),
                calls_per_sim=counter[0] / done_sims,
                env_steps_per_sim=steps[0] / done_sims)


def make_db(env_name, seed):
    env = ThinWrapper(env_name, seed)
    na = env.action_space.n
    rng = np.random.RandomState(seed)
    db = []
    s = env.reset()
    for _ in range(DB_SIZE):
        pi = rng.dirichlet(np.ones(na)).astype(np.float32)
        V = np.array([rng.normal()], dtype=np.float64)
        db.append((np.asarray(s), V, pi))
        s, _, term, _ = env.step(int(rng.randint(na)))
        if term:
            s = env.reset()
    return db


def train_block(db, net, batch, n_steps, seed):
    """Database.__next__-style batch assembly + one gradient step each."""
    order = np.arange(len(db))
    random.Random(seed).shuffle(order)
    t0 = time.perf_counter()
    batches = []
    idx = 0
    for _ in range(n_steps):
        if idx + batch > len(db):
            idx = 0
        ind = order[idx:idx + batch]
        idx += batch
        b = [db[i] for i in ind]
        batches.append(tuple(np.array([e[k] for e in b]) for k in range(3)))
    t_asm = time.perf_counter() - t0
    t0 = time.perf_counter()
    for sb, Vb, pib in batches:
        net.train(sb, Vb, pib)
    t_grad = time.perf_counter() - t0
    out = dict(c_train=(t_asm + t_grad) / n_steps, c_batch=t_asm / n_steps,
               c_grad=t_grad / n_steps)
    if hasattr(net, "train_plain"):
        half = batches[: max(1, n_steps // 2)]
        t0 = time.perf_counter()
        for sb, Vb, pib in half:
            net.train_plain(sb, Vb, pib)
        out["c_grad_plain"] = (time.perf_counter() - t0) / len(half)
    return out


def env_block(env_name, n_steps, seed):
    env = ThinWrapper(env_name, seed)
    na = env.action_space.n
    rng = np.random.RandomState(seed)
    acts = rng.randint(na, size=n_steps).tolist()
    env.reset()
    elapsed = 0.0
    t_ep = 0
    for a in acts:
        t0 = time.perf_counter()
        _, _, term, _ = env.step(a)
        elapsed += time.perf_counter() - t0
        t_ep += 1
        if term or t_ep >= MAX_EP_STEPS:
            env.reset()
            t_ep = 0
    # diagnostic: deepcopy alone, and one batch-1 forward is done in worker
    t0 = time.perf_counter()
    n_copy = 1000
    for _ in range(n_copy):
        copy.deepcopy(env)
    c_copy = (time.perf_counter() - t0) / n_copy
    return dict(c_env=elapsed / n_steps, c_copy=c_copy)


def fwd_block(net, obs_dim, n=2000):
    x = np.random.RandomState(0).normal(size=(1, obs_dim)).astype(np.float32)
    t0 = time.perf_counter()
    for _ in range(n):
        net.predict_v(x)
    return (time.perf_counter() - t0) / n


# ----------------------------------------------------------------------------
# Framework back-ends
# ----------------------------------------------------------------------------
def build_torch(obs_dim, na, cfg):
    import torch
    import torch.nn as nn
    torch.set_num_threads(1)
    try:
        torch.set_num_interop_threads(1)
    except RuntimeError:
        pass  # already set for an earlier network in this process
    torch.manual_seed(0)
    h = cfg["hidden"]

    class Net(nn.Module):
        def __init__(self):
            super().__init__()
            self.fc1 = nn.Linear(obs_dim, h)
            self.fc2 = nn.Linear(h, h)
            self.pi = nn.Linear(h, na)
            self.v = nn.Linear(h, 1)

        def trunk(self, x):
            return nn.functional.elu(self.fc2(nn.functional.elu(self.fc1(x))))

        def forward(self, x):
            f = self.trunk(x)
            return self.pi(f), self.v(f)

    net = Net()
    opt = torch.optim.Adam(net.parameters(), lr=cfg["lr"], eps=cfg["eps"])

    class W:
        def predict_pi(self, x):
            with torch.no_grad():
                return torch.softmax(net.pi(net.trunk(torch.from_numpy(x))), -1).numpy()

        def predict_v(self, x):
            with torch.no_grad():
                return net.v(net.trunk(torch.from_numpy(x))).numpy()

        def train(self, sb, Vb, pib):
            sb = torch.from_numpy(sb.astype(np.float32))
            Vb = torch.from_numpy(Vb.astype(np.float32))
            pib = torch.from_numpy(pib.astype(np.float32))
            logits, v = net(sb)
            loss = 0.5 * torch.mean((v - Vb) ** 2) + torch.mean(
                -(pib * torch.log_softmax(logits, -1)).sum(-1))
            opt.zero_grad()
            loss.backward()
            torch.nn.utils.clip_grad_norm_(net.parameters(), CLIP_NORM)
            opt.step()
            return float(loss.item())

    return W(), {"torch": torch.__version__,
                 "torch_threads": torch.get_num_threads()}


def build_tf1(obs_dim, na, cfg):
    import tensorflow as tf
    v1 = tf.compat.v1
    h = cfg["hidden"]
    graph = tf.Graph()
    with graph.as_default():
        v1.set_random_seed(0)
        x = v1.placeholder(tf.float32, [None, obs_dim], name="state")
        Vt = v1.placeholder(tf.float32, [None, 1], name="V")
        pit = v1.placeholder(tf.float32, [None, na], name="pi")
        init = v1.glorot_uniform_initializer()

        def dense(inp, n_in, n_out, name, act=None):
            with v1.variable_scope(name):
                W = v1.get_variable("weights", [n_in, n_out], initializer=init)
                b = v1.get_variable("biases", [n_out], initializer=v1.zeros_initializer())
                y = tf.matmul(inp, W) + b
                return act(y) if act else y

        with v1.variable_scope("agent"):
            f = dense(x, obs_dim, h, "fc1", tf.nn.elu)
            f = dense(f, h, h, "fc2", tf.nn.elu)
            log_pi = dense(f, h, na, "pi")
            pi_hat = tf.nn.softmax(log_pi)
            V_hat = dense(f, h, 1, "V_hat")
        loss = 0.5 * v1.losses.mean_squared_error(labels=Vt, predictions=V_hat) + \
            tf.reduce_mean(v1.nn.softmax_cross_entropy_with_logits_v2(labels=pit, logits=log_pi))
        v1.summary.scalar("loss", loss)
        gstep = tf.Variable(0, trainable=False)
        opt = v1.train.AdamOptimizer(learning_rate=cfg["lr"], epsilon=cfg["eps"])
        gv = opt.compute_gradients(loss)
        grads, tvars = zip(*gv)
        clipped, _ = tf.clip_by_global_norm(grads, CLIP_NORM)
        grads_norm_clipped = [tf.norm(g) for g in clipped]
        grad_summ = v1.summary.merge([v1.summary.histogram(v.op.name + "-grad", g)
                                      for g, v in zip(clipped, tvars)])
        for v in tvars:  # start_session: histogram of every model variable
            v1.summary.histogram(v.op.name, v)
        train_op = opt.apply_gradients(zip(clipped, tvars), global_step=gstep)
        merged = v1.summary.merge_all()
        conf = v1.ConfigProto(intra_op_parallelism_threads=1,
                              inter_op_parallelism_threads=1,
                              device_count={"GPU": 0})
        sess = v1.Session(graph=graph, config=conf)
        sess.run(v1.global_variables_initializer())
        fetches = [train_op, loss, grads_norm_clipped, grads_norm_clipped, grad_summ, merged]

    class W:
        def predict_pi(self, s):
            return sess.run(pi_hat, feed_dict={x: s})

        def predict_v(self, s):
            return sess.run(V_hat, feed_dict={x: s})

        def train(self, sb, Vb, pib):
            out = sess.run(fetches, feed_dict={x: sb, Vt: Vb, pit: pib})
            return out[1]

        def train_plain(self, sb, Vb, pib):
            # same update without the summary/grad-norm fetches (diagnostic)
            return sess.run([train_op, loss], feed_dict={x: sb, Vt: Vb, pit: pib})[1]

    return W(), {"tensorflow": tf.__version__}


def build_keras(obs_dim, na, cfg, use_predict):
    import tensorflow as tf
    import keras
    h = cfg["hidden"]
    keras.utils.set_random_seed(0)
    inp = keras.Input(shape=(obs_dim,))
    f = keras.layers.Dense(h, activation="elu")(inp)
    f = keras.layers.Dense(h, activation="elu")(f)
    logits = keras.layers.Dense(na, name="pi")(f)
    v = keras.layers.Dense(1, name="V")(f)
    model = keras.Model(inp, [logits, v])
    model.compile(
        optimizer=keras.optimizers.Adam(learning_rate=cfg["lr"], epsilon=cfg["eps"],
                                        global_clipnorm=CLIP_NORM),
        loss=[keras.losses.CategoricalCrossentropy(from_logits=True),
              keras.losses.MeanSquaredError()],
        loss_weights=[1.0, 0.5])

    class W:
        if use_predict:
            def predict_pi(self, s):
                lg, _ = model.predict(s, verbose=0)
                return tf.nn.softmax(lg).numpy()

            def predict_v(self, s):
                _, vv = model.predict(s, verbose=0)
                return vv
        else:
            def predict_pi(self, s):
                lg, _ = model(s, training=False)
                return tf.nn.softmax(lg).numpy()

            def predict_v(self, s):
                _, vv = model(s, training=False)
                return vv.numpy()

        def train(self, sb, Vb, pib):
            return model.train_on_batch(sb.astype(np.float32),
                                        [pib.astype(np.float32), Vb.astype(np.float32)])

    return W(), {"tensorflow": tf.__version__, "keras": keras.__version__}


def tf1_episode_overhead(obs_dim, na, cfg, n=3):
    """Per-episode cost the thesis pays (train_openai.run_episode): build graph,
    new Session, init, restore the checkpoint, save it after training."""
    import tempfile
    import tensorflow as tf
    v1 = tf.compat.v1
    d = tempfile.mkdtemp(prefix="thesis-ckpt-")
    times = []
    for i in range(n):
        t0 = time.perf_counter()
        g = tf.Graph()
        with g.as_default():
            x = v1.placeholder(tf.float32, [None, obs_dim])
            W1 = v1.get_variable("w1", [obs_dim, cfg["hidden"]])
            W2 = v1.get_variable("w2", [cfg["hidden"], cfg["hidden"]])
            W3 = v1.get_variable("w3", [cfg["hidden"], na + 1])
            y = tf.matmul(tf.nn.elu(tf.matmul(tf.nn.elu(tf.matmul(x, W1)), W2)), W3)
            loss = tf.reduce_mean(y ** 2)
            train_op = v1.train.AdamOptimizer(1e-3).minimize(loss)
            saver = v1.train.Saver(max_to_keep=5000)
            conf = v1.ConfigProto(intra_op_parallelism_threads=1, inter_op_parallelism_threads=1)
            with v1.Session(graph=g, config=conf) as sess:
                sess.run(v1.global_variables_initializer())
                if i > 0:
                    saver.restore(sess, os.path.join(d, "model.ckpt-%d" % (i - 1)))
                sess.run(train_op, feed_dict={x: np.zeros((1, obs_dim), np.float32)})
                saver.save(sess, os.path.join(d, "model.ckpt"), global_step=i)
        times.append(time.perf_counter() - t0)
    return statistics.median(times[1:] if len(times) > 1 else times)


# ----------------------------------------------------------------------------
def spread(xs):
    return {"min": min(xs), "median": statistics.median(xs), "max": max(xs)}


def worker(fw, args):
    global ENV_BACKEND
    ENV_BACKEND = args.env_backend
    if ENV_BACKEND == "auto":
        try:
            import gymnasium  # noqa: F401
            ENV_BACKEND = "gymnasium"
        except ImportError:
            ENV_BACKEND = "gym"
    envmod = __import__(ENV_BACKEND)
    if fw == "tf1":
        import tensorflow as tf
        tf.compat.v1.disable_eager_execution()
    elif fw.startswith("keras"):
        os.environ["KERAS_BACKEND"] = "tensorflow"
        import tensorflow as tf
        tf.config.threading.set_intra_op_parallelism_threads(1)
        tf.config.threading.set_inter_op_parallelism_threads(1)
    envs = args.envs.split(",")
    n_mcts = args.n_mcts
    n_sims, n_train, n_fwd, repeats, n_warm = args.sims, args.train_steps, 1000, args.repeats, 2 * n_mcts
    if fw == "keras_call":      # ~6 ms per eager call: fewer simulations per block
        n_sims, n_fwd = max(n_mcts, args.sims // 16), 100
    if fw == "keras_predict":   # ~0.2 s per predict call: one decision of 16 per block
        n_mcts = 16
        n_sims, n_train, n_fwd, n_warm = n_mcts, max(20, args.train_steps // 8), 10, 4
        repeats = min(3, args.repeats)
        envs = [e for e in envs if not e.endswith("-raw")]
    nets, dbs, info, versions = {}, {}, {}, {}
    for e in envs:
        probe = ThinWrapper(e, 0)
        obs_dim = probe.observation_space.shape[0]
        na = probe.action_space.n
        cfg = ENVS[e]
        if fw == "torch":
            net, ver = build_torch(obs_dim, na, cfg)
        elif fw == "tf1":
            net, ver = build_tf1(obs_dim, na, cfg)
        else:
            net, ver = build_keras(obs_dim, na, cfg, fw == "keras_predict")
        versions.update(ver)
        nets[e] = net
        dbs[e] = make_db(e, 1)
        info[e] = dict(obs_dim=obs_dim, n_actions=na, hidden=[cfg["hidden"], cfg["hidden"]],
                       activation="elu", heads=["policy softmax", "value linear"],
                       minibatch=cfg["batch"], optimizer="Adam", lr=cfg["lr"],
                       adam_eps=cfg["eps"], clip_global_norm=CLIP_NORM)
        # warm-up (tracing, allocator, first-call costs)
        sim_block(e, net, n_warm, min(n_warm, n_mcts), 999)
        train_block(dbs[e], net, cfg["batch"], 20, 999)
    versions[ENV_BACKEND] = envmod.__version__
    versions["python"] = platform.python_version()
    versions["numpy"] = np.__version__
    rows = {e: [] for e in envs}
    for rep in range(repeats):
        for e in envs:
            cfg = ENVS[e]
            sb = sim_block(e, nets[e], n_sims, n_mcts, 100 + rep)
            tb = train_block(dbs[e], nets[e], cfg["batch"], n_train, 100 + rep)
            eb = env_block(e, args.env_steps, 100 + rep)
            fw_ = fwd_block(nets[e], info[e]["obs_dim"], n_fwd)
            r = dict(sb); r.update(tb); r.update(eb); r["c_fwd"] = fw_
            rows[e].append(r)
            print(f"[{fw}] rep {rep} {e}: c_sim={r['c_sim']*1e6:.1f}us "
                  f"c_train={r['c_train']*1e6:.1f}us c_env={r['c_env']*1e6:.2f}us "
                  f"ratio={r['c_train']/r['c_sim']:.3f}", file=sys.stderr, flush=True)
    out = {}
    for e in envs:
        rs = rows[e]
        med = lambda k: statistics.median(x[k] for x in rs)  # noqa: E731
        ratios = [x["c_train"] / x["c_sim"] for x in rs]
        ratios_env = [x["c_env"] / x["c_sim"] for x in rs]
        out[e] = dict(
            c_sim_s=med("c_sim"), c_train_s=med("c_train"), c_env_s=med("c_env"),
            ratio_train_sim=statistics.median(ratios),
            ratio_env_sim=statistics.median(ratios_env),
            repeats=repeats,
            spread=dict(ratio_train_sim=spread(ratios), ratio_env_sim=spread(ratios_env),
                        c_sim_s=spread([x["c_sim"] for x in rs]),
                        c_train_s=spread([x["c_train"] for x in rs]),
                        c_env_s=spread([x["c_env"] for x in rs])),
            detail=dict(c_train_grad_only_s=med("c_grad"),
                        c_train_grad_no_summaries_s=(med("c_grad_plain") if "c_grad_plain" in rs[0]
                                                     else None), c_train_batch_assembly_s=med("c_batch"),
                        c_deepcopy_env_s=med("c_copy"), c_forward_batch1_s=med("c_fwd"),
                        nn_calls_per_sim=med("calls_per_sim"),
                        env_steps_per_sim=med("env_steps_per_sim"),
                        sims_per_block=rs[0]["sims"], n_mcts_per_decision=n_mcts,
                        train_steps_per_block=n_train, env_steps_per_block=args.env_steps),
            network=info[e], env_backend=ENV_BACKEND)
        if "c_grad_plain" in rs[0]:
            rp = [(x["c_grad_plain"] + x["c_batch"]) / x["c_sim"] for x in rs]
            out[e]["ratio_train_sim_no_summaries"] = statistics.median(rp)
            out[e]["spread"]["ratio_train_sim_no_summaries"] = spread(rp)
        if fw == "tf1":
            out[e]["detail"]["tf1_per_episode_graph_session_ckpt_s"] = tf1_episode_overhead(
                info[e]["obs_dim"], info[e]["n_actions"], ENVS[e])
    return dict(results=out, versions=versions, raw=rows)


def _jsonable(o):
    return o.item() if hasattr(o, "item") else str(o)


def cpu_model():
    try:
        with open("/proc/cpuinfo") as f:
            for line in f:
                if line.startswith("model name"):
                    return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor()


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--frameworks", default="torch,tf1,keras_call,keras_predict")
    ap.add_argument("--envs", default="CartPole-v1,MountainCar-v0,Acrobot-v1,CartPole-v1-raw")
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--sims", type=int, default=1536, help="simulations per timed sim block")
    ap.add_argument("--n-mcts", type=int, default=32, help="simulations per decision")
    ap.add_argument("--train-steps", type=int, default=156,
                    help="minibatch steps per train block (312 = one epoch over db 5000 at 16)")
    ap.add_argument("--env-steps", type=int, default=10000)
    ap.add_argument("--out", default=os.path.join(os.path.dirname(os.path.abspath(__file__)),
                                                  "..", "..", "docs", "results", "costmodel",
                                                  "thesis-ratio.json"))
    ap.add_argument("--env-backend", default="auto", choices=["auto", "gymnasium", "gym"])
    ap.add_argument("--era-python", default=None,
                    help="interpreter of a thesis-era venv (py3.7, tensorflow 1.14, numpy 1.16, "
                         "gym 0.15); adds framework tf1_era run with it")
    ap.add_argument("--worker", default=None, help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.worker:
        res = worker(args.worker, args)
        json.dump(res, sys.stdout, default=_jsonable)
        return
    t_start = time.time()
    merged = {"what": "c_train/c_sim of a thesis-like Python AlphaZero stack "
                      "(annadeichler/tree-rl-adaptive on tmoer/alphazero_singleplayer); "
                      "see docs/results/costmodel/thesis-ratio.md",
              "command": " ".join([os.path.basename(sys.executable)] + sys.argv),
              "cpu_model": cpu_model(), "n_cpus": os.cpu_count(),
              "python": platform.python_version(), "threads": 1,
              "frameworks": {}, "versions": {}, "errors": {}}
    jobs = [(fw, fw, sys.executable) for fw in args.frameworks.split(",") if fw]
    if args.era_python:
        jobs.append(("tf1_era", "tf1", args.era_python))
    for key, fw, py in jobs:
        cmd = [py, os.path.abspath(__file__), "--worker", fw] + \
            [a for a in sys.argv[1:]]
        t0 = time.time()
        p = subprocess.run(cmd, stdout=subprocess.PIPE, universal_newlines=True)
        fw = key
        if p.returncode != 0:
            merged["errors"][fw] = f"worker exited {p.returncode}"
            continue
        res = json.loads(p.stdout)
        merged["frameworks"][fw] = res["results"]
        merged["versions"][fw] = res["versions"]
        merged.setdefault("raw", {})[fw] = res["raw"]
        print(f"{fw}: {time.time() - t0:.0f}s", file=sys.stderr)
    merged["wall_s"] = time.time() - t_start
    os.makedirs(os.path.dirname(os.path.abspath(args.out)), exist_ok=True)
    with open(args.out, "w") as f:
        json.dump(merged, f, indent=1)
    print(f"wrote {os.path.abspath(args.out)}", file=sys.stderr)
    for fw, envs in merged["frameworks"].items():
        for e, r in envs.items():
            s = r["spread"]["ratio_train_sim"]
            print(f"{fw:14s} {e:15s} c_sim={r['c_sim_s']*1e6:8.1f}us c_train={r['c_train_s']*1e6:8.1f}us "
                  f"c_env={r['c_env_s']*1e6:6.2f}us train/sim={r['ratio_train_sim']:.3f} "
                  f"[{s['min']:.3f},{s['max']:.3f}] env/sim={r['ratio_env_sim']:.4f}")


if __name__ == "__main__":
    main()
