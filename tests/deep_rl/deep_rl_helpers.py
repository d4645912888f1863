"""Shared helpers of the deep_rl tests (explicit forward pass, random driver, test tasks)."""
import numpy as np

from kac_controller.interface import Observation


def explicit_q(params_W, params_b, x, activation="relu"):
    """Independent forward pass from the weight matrices."""
    h = x
    for i, (W, b) in enumerate(zip(params_W, params_b)):
        h = h @ W + b
        if i < len(params_W) - 1:
            h = np.maximum(h, 0) if activation == "relu" else np.tanh(h)
    return h


def random_run(agent, steps, seed=123, state_dim=None):
    """Drive the agent with random states/rewards; return the actions and infos."""
    rng = np.random.default_rng(seed)
    d = agent.state_dim if state_dim is None else state_dim
    obs = Observation(rng.random(d))
    acts, infos = [], []
    for _ in range(steps):
        a = agent.act(obs)
        obs = Observation(rng.random(d))
        infos.append(agent.observe(float(rng.standard_normal()), obs))
        acts.append(int(a.sample[0]))
    return acts, infos


def quadrant(x):
    return 2 * (x[..., 0] >= 0.5).astype(int) + (x[..., 1] >= 0.5).astype(int)


N, SLIP, GAMMA, R_LEFT, R_RIGHT = 6, 0.1, 0.9, 0.1, 0.7


def chain_move(s, a):
    if a == 0:
        return (0, R_LEFT) if s == 0 else (s - 1, 0.0)
    return (0, R_RIGHT) if s == N - 1 else (s + 1, 0.0)


def chain_value_iteration():
    Q = np.zeros((N, 2))
    for _ in range(1000):
        V = Q.max(axis=1)
        Qn = np.zeros_like(Q)
        for s in range(N):
            for a in range(2):
                for actual, p in ((a, 1 - SLIP), (1 - a, SLIP)):
                    s2, r = chain_move(s, actual)
                    Qn[s, a] += p * (r + GAMMA * V[s2])
        Q = Qn
    return Q
