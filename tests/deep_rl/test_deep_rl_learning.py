"""The agent learns known optimal policies from a few thousand online steps, across seeds.

1. Contextual bandit with the crawler's 4 actions (1,500 steps; accuracy >= 0.99 on 10 of 10
   seeds when chosen): state x in [0,1]^2, the best action is the
   quadrant of x (reward 1 for it, 0 otherwise, plus N(0, 0.1) noise); gamma = 0.
2. Continuing 6-state chain with slip (action inverted w.p. 0.1), gamma 0.9: 'left' at state 0
   pays 0.1 and stays, 'right' at state 5 pays 0.7 and teleports to 0. Value iteration gives the
   optimal policy (left at 0, right elsewhere); the state is s/5 (one scalar, as the plants'
   normalised states). 3,000 steps: the greedy policy was optimal on 10 of 10 seeds at 2,000
   steps too, but Q was within 15 % of Q* only from about 3,000.
"""
import numpy as np
import pytest

from kac_controller.deep_rl import CRAWLER_ACTIONS, DQNAgent, DQNConfig
from kac_controller.interface import Observation

from deep_rl_helpers import (GAMMA, N, SLIP, chain_move, chain_value_iteration,
                             quadrant)

SEEDS = [0, 1, 2, 3]


@pytest.mark.parametrize("seed", SEEDS)
def test_contextual_bandit_reaches_best_action(seed):
    cfg = DQNConfig(gamma=0.0, hidden=(32, 32), learning_starts=100, eps_decay_steps=750,
                    seed=seed)
    agent = DQNAgent(2, CRAWLER_ACTIONS, cfg)
    env = np.random.default_rng(1000 + seed)
    x = env.random(2)
    for _ in range(1500):
        a = int(agent.act(Observation(x)).sample[0])
        r = float(a == quadrant(x)) + 0.1 * env.standard_normal()
        x = env.random(2)
        agent.observe(r, Observation(x))
    g = np.linspace(0.0, 1.0, 41)
    grid = np.array([(u, v) for u in g for v in g])
    away = np.all(np.abs(grid - 0.5) > 0.05, axis=1)      # not right on a boundary
    greedy = np.array([agent.greedy_action(p) for p in grid])
    acc = np.mean(greedy[away] == quadrant(grid[away]))
    assert acc >= 0.95, acc
    assert np.mean(greedy == quadrant(grid)) >= 0.9


def test_chain_optimal_policy_is_state_dependent():
    Q = chain_value_iteration()
    assert Q.argmax(axis=1).tolist() == [0, 1, 1, 1, 1, 1]
    assert np.min(np.abs(Q[:, 1] - Q[:, 0])) > 0.07       # clear gaps at every state


@pytest.mark.parametrize("seed", SEEDS)
def test_chain_mdp_learns_optimal_policy(seed):
    Q_star = chain_value_iteration()
    cfg = DQNConfig(gamma=GAMMA, hidden=(32, 32), learning_starts=100, eps_decay_steps=1500,
                    seed=seed)
    agent = DQNAgent(1, [[-1.0], [1.0]], cfg)
    env = np.random.default_rng(2000 + seed)
    s = 0
    for _ in range(3000):
        a = int(agent.act(Observation(np.array([s / (N - 1)]))).sample[0])
        if env.random() < SLIP:
            a = 1 - a
        s, r = chain_move(s, a)
        agent.observe(r, Observation(np.array([s / (N - 1)])))
    feats = [np.array([k / (N - 1)]) for k in range(N)]
    assert [agent.greedy_action(f) for f in feats] == Q_star.argmax(axis=1).tolist()
    Q = np.array([agent.q_values(f) for f in feats])
    assert np.mean(np.abs(Q - Q_star)) < 0.15 * np.mean(np.abs(Q_star))
