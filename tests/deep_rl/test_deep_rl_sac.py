"""Discrete soft actor-critic: gradients and targets vs explicit formulas, temperature step,
persistence, learning on the same tasks as DQN (bandit 1,500 steps, chain 2,000 steps; 8 of 8
seeds passed when these budgets were chosen; 2 run here)."""
import pickle

import numpy as np
import pytest

from kac_controller.deep_rl import (CRAWLER_ACTIONS, SACDiscreteAgent, SACDiscreteConfig,
                                    huber, tunnel_actions)
from kac_controller.interface import Controller, Observation

import deep_rl_helpers as tasks
from deep_rl_helpers import explicit_q, random_run


def small_cfg(**kw):
    base = dict(hidden=(16, 16), batch_size=8, replay_capacity=200, learning_starts=20)
    base.update(kw)
    return SACDiscreteConfig(**base)


def explicit_pi(agent, x):
    z = explicit_q(agent.actor.W, agent.actor.b, x)
    z = z - z.max(axis=1, keepdims=True)
    p = np.exp(z)
    return p / p.sum(axis=1, keepdims=True)


def perturb(agent, seed=0, scale=0.3):
    rng = np.random.default_rng(seed)
    for net in (agent.actor, agent.critic, agent.critic_target):
        net.params += scale * rng.standard_normal(net.n_params)


def member(net, k):
    """Weights of ensemble member k as plain lists (for explicit_q)."""
    return [W[k] for W in net.W], [b[k, 0] for b in net.b]


def explicit_qmin(critic, x):
    return np.minimum(explicit_q(*member(critic, 0), x), explicit_q(*member(critic, 1), x))


def test_protocol_and_sampling_follows_policy():
    agent = SACDiscreteAgent(2, CRAWLER_ACTIONS, small_cfg(seed=1))
    assert isinstance(agent, Controller) and agent.name == "sac_discrete"
    perturb(agent, scale=1.0)
    s = np.array([0.2, 0.7])
    p = agent.policy(s)
    counts = np.zeros(4)
    for _ in range(4000):
        a = agent.act(Observation(s))
        np.testing.assert_array_equal(a.applied, CRAWLER_ACTIONS[int(a.sample[0])])
        counts[int(a.sample[0])] += 1
        agent._pending_s = None
    np.testing.assert_allclose(counts / 4000, p, atol=0.03)
    agent.eval()
    assert int(agent.act(Observation(s)).sample[0]) == int(np.argmax(p))


def test_actor_gradient_matches_finite_differences():
    agent = SACDiscreteAgent(3, tunnel_actions(32, 8), small_cfg(init_alpha=0.3))
    perturb(agent, 1)
    rng = np.random.default_rng(2)
    s = rng.random((7, 3))
    qmin = rng.standard_normal((7, agent.n_actions))
    alpha = agent.alpha

    def loss(params):
        agent.actor.params[...] = params
        p = explicit_pi(agent, s)
        return np.mean(np.sum(p * (alpha * np.log(p) - qmin), axis=1))

    p0 = agent.actor.params.copy()
    L, g, H = agent.actor_loss_grad(s, qmin)
    g = g.copy()
    assert L == pytest.approx(loss(p0), rel=1e-12)
    pi = explicit_pi(agent, s)
    assert H == pytest.approx(-np.mean(np.sum(pi * np.log(pi), axis=1)), rel=1e-12)
    h = 1e-6
    fd = np.array([(loss(p0 + h * e) - loss(p0 - h * e)) / (2 * h) for e in np.eye(len(p0))])
    np.testing.assert_allclose(g, fd, rtol=1e-5, atol=1e-8)


def test_td_target_stepinfo_match_explicit_formulas():
    agent = SACDiscreteAgent(2, CRAWLER_ACTIONS, small_cfg(gamma=0.8, init_alpha=0.2,
                                                           reward_scale=3.0))
    perturb(agent, 3)
    rng = np.random.default_rng(4)
    s2 = rng.random((6, 2))
    r = rng.standard_normal(6)
    disc = np.array([0.8, 0.8, 0.0, 0.8, 0.512, 0.8])

    def soft_v(x, critic):
        p = explicit_pi(agent, x)
        return np.sum(p * (explicit_qmin(critic, x) - 0.2 * np.log(p)), axis=1)

    expect = r + disc * soft_v(s2, agent.critic_target)
    np.testing.assert_allclose(agent.td_target(r, s2, disc), expect, rtol=1e-10)

    s, s_next = np.array([0.1, 0.4]), np.array([0.6, 0.3])
    a = int(agent.act(Observation(s)).sample[0])
    qmin_s = explicit_qmin(agent.critic, s[None])[0]
    td = 3.0 * 0.5 + 0.8 * soft_v(s_next[None], agent.critic_target)[0] - qmin_s[a]
    info = agent.observe(0.5, Observation(s_next))            # step 1 < learning_starts
    assert info.td_error == pytest.approx(td, rel=1e-10)
    assert info.value == pytest.approx(soft_v(s_next[None], agent.critic)[0], rel=1e-10)


def test_one_update_critic_actor_temperature_and_targets():
    cfg = small_cfg(learning_starts=10, grad_clip_norm=0.0, huber_delta=0.7, target_tau=0.2,
                    init_alpha=0.5, alpha_lr=0.01)
    agent = SACDiscreteAgent(2, CRAWLER_ACTIONS, cfg)
    random_run(agent, 9)
    assert agent.updates == 0
    before = {k: getattr(agent, k).params.copy() for k in agent._NETS}
    la0 = agent.log_alpha[0]
    agent.act(Observation(np.array([0.5, 0.5])))
    rng = pickle.loads(pickle.dumps(agent.rng))
    agent.observe(1.0, Observation(np.array([0.2, 0.8])))
    assert agent.updates == 1
    idx = rng.integers(0, 10, size=cfg.batch_size)
    buf = agent.replay
    s, a, r, s2, d = buf.s[idx], buf.a[idx], buf.r[idx], buf.s2[idx], buf.disc[idx]
    rows = np.arange(cfg.batch_size)
    scratch = SACDiscreteAgent(2, CRAWLER_ACTIONS, cfg)
    for k in agent._NETS:
        getattr(scratch, k).params[...] = before[k]
    y = scratch.td_target(r, s2, d)
    crit = scratch.critic
    p0 = before["critic"]

    def loss(p):     # sum over the two critics of each one's batch-mean Huber loss
        crit.params[...] = p
        return sum(np.mean(huber(explicit_q(*member(crit, k), s)[rows, a] - y, 0.7)[0])
                   for k in (0, 1))

    h = 1e-6
    g = np.array([(loss(p0 + h * e) - loss(p0 - h * e)) / (2 * h) for e in np.eye(len(p0))])
    p1 = p0 - cfg.critic_lr * g / (np.abs(g) + cfg.adam_eps)          # Adam step 1
    m = np.abs(g) > 1e-6
    assert m.sum() > 0.3 * len(p0)
    np.testing.assert_allclose(agent.critic.params[m], p1[m], atol=1e-9)
    crit.params[...] = p0
    np.testing.assert_allclose(agent.critic_target.params,
                               0.8 * before["critic"] + 0.2 * agent.critic.params, rtol=1e-12)
    # actor: Adam step 1 along the gradient at the pre-update critics
    _, g, H = scratch.actor_loss_grad(s, explicit_qmin(scratch.critic, s))
    p1 = before["actor"] - cfg.actor_lr * g / (np.abs(g) + cfg.adam_eps)
    np.testing.assert_allclose(agent.actor.params, p1, atol=1e-12)
    # temperature: log alpha moves by alpha_lr against sign(H - H_target)
    assert agent.target_entropy == pytest.approx(0.5 * np.log(4))
    step = agent.log_alpha[0] - la0
    assert step == pytest.approx(-0.01 * np.sign(H - agent.target_entropy), rel=1e-6)


def test_fixed_alpha_when_not_autotuned():
    agent = SACDiscreteAgent(2, CRAWLER_ACTIONS, small_cfg(autotune_alpha=False, init_alpha=0.3))
    random_run(agent, 60)
    assert agent.updates > 0 and agent.alpha == pytest.approx(0.3)


def test_config_errors_and_determinism():
    with pytest.raises(ValueError, match=r"SACDiscreteConfig\.target_entropy_ratio = 1.5 is "
                                         r"out of range: valid range \[0, 1\]"):
        SACDiscreteConfig(target_entropy_ratio=1.5)
    with pytest.raises(ValueError, match=r"SACDiscreteConfig\.init_alpha = 0.0 is out of "
                                         r"range: valid range \[1e-06, 100\]"):
        SACDiscreteConfig(init_alpha=0.0)
    with pytest.raises(ValueError, match=r"SACDiscreteConfig\.autotune_alpha = 1 is not true or "
                                         r"false"):
        SACDiscreteConfig(autotune_alpha=1)
    with pytest.raises(ValueError, match=r"SACDiscreteConfig\.batch_size = 64 is out of range: "
                                         r"valid range \[1, replay_capacity = 10\]"):
        SACDiscreteConfig(batch_size=64, replay_capacity=10)
    a1, i1 = random_run(SACDiscreteAgent(2, CRAWLER_ACTIONS, small_cfg(seed=3)), 150)
    a2, i2 = random_run(SACDiscreteAgent(2, CRAWLER_ACTIONS, small_cfg(seed=3)), 150)
    assert a1 == a2 and [i.value for i in i1] == [i.value for i in i2]


@pytest.mark.parametrize("split_after_act", [False, True])
def test_save_load_continue_equals_not_stopping(split_after_act):
    cfg = small_cfg(seed=6, replay_capacity=64, n_step=2)
    acts = tunnel_actions(32, 4)
    env = np.random.default_rng(5)
    states, rewards = env.random((301, 3)), env.standard_normal(300)

    def run(agent, t0, t1, log, first_act=True):
        for t in range(t0, t1):
            if first_act or t > t0:
                log.append(int(agent.act(Observation(states[t])).sample[0]))
            info = agent.observe(rewards[t], Observation(states[t + 1]))
            log.append((info.td_error, info.value))

    ref, log_ref = SACDiscreteAgent(3, acts, cfg), []
    run(ref, 0, 300, log_ref)
    a, log_a = SACDiscreteAgent(3, acts, cfg), []
    run(a, 0, 120, log_a)
    if split_after_act:
        log_a.append(int(a.act(Observation(states[120])).sample[0]))
    d = pickle.loads(pickle.dumps(a.state_dict()))
    b = SACDiscreteAgent(3, acts, cfg)
    b.load_state_dict(d)
    run(b, 120, 300, log_a, first_act=not split_after_act)
    assert log_a == log_ref
    for k in b._NETS:
        np.testing.assert_array_equal(getattr(b, k).params, getattr(ref, k).params)
    assert b.log_alpha[0] == ref.log_alpha[0]
    from kac_controller.deep_rl import DQNAgent, DQNConfig
    with pytest.raises(ValueError, match="sac_discrete"):
        DQNAgent(3, acts, DQNConfig()).load_state_dict(d)


@pytest.mark.parametrize("seed", [0, 1])
def test_sac_contextual_bandit(seed):
    cfg = SACDiscreteConfig(gamma=0.0, hidden=(32, 32), learning_starts=100, seed=seed)
    agent = SACDiscreteAgent(2, CRAWLER_ACTIONS, cfg)
    env = np.random.default_rng(1000 + seed)
    x = env.random(2)
    for _ in range(1500):
        a = int(agent.act(Observation(x)).sample[0])
        r = float(a == tasks.quadrant(x)) + 0.1 * env.standard_normal()
        x = env.random(2)
        agent.observe(r, Observation(x))
    g = np.linspace(0.0, 1.0, 41)
    grid = np.array([(u, v) for u in g for v in g])
    away = np.all(np.abs(grid - 0.5) > 0.05, axis=1)
    greedy = np.array([agent.greedy_action(p) for p in grid])
    assert np.mean(greedy[away] == tasks.quadrant(grid[away])) >= 0.95


@pytest.mark.parametrize("seed", [0, 1])
def test_sac_chain_optimal_policy(seed):
    Q_star = tasks.chain_value_iteration()
    cfg = SACDiscreteConfig(gamma=tasks.GAMMA, hidden=(32, 32), learning_starts=100, seed=seed)
    agent = SACDiscreteAgent(1, [[-1.0], [1.0]], cfg)
    env = np.random.default_rng(2000 + seed)
    s, n = 0, tasks.N
    for _ in range(2000):
        a = int(agent.act(Observation(np.array([s / (n - 1)]))).sample[0])
        if env.random() < tasks.SLIP:
            a = 1 - a
        s, r = tasks.chain_move(s, a)
        agent.observe(r, Observation(np.array([s / (n - 1)])))
    pol = [agent.greedy_action(np.array([k / (n - 1)])) for k in range(n)]
    assert pol == Q_star.argmax(axis=1).tolist()
