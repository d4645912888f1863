"""DQNAgent: targets vs explicit formulas, StepInfo, schedules, config validation,
determinism, save -> load -> continue."""
import copy
import dataclasses
import pickle
import re

import numpy as np
import pytest

from kac_controller.deep_rl import CRAWLER_ACTIONS, DQNAgent, DQNConfig, huber, tunnel_actions
from kac_controller.interface import Action, Controller, Observation, StepInfo
from kac_ros_common.schema import specs_of

from deep_rl_helpers import explicit_q, random_run


def small_cfg(**kw):
    base = dict(hidden=(16, 16), batch_size=8, replay_capacity=200, learning_starts=20,
                eps_decay_steps=100)
    base.update(kw)
    return DQNConfig(**base)


# -- interface -----------------------------------------------------------------------------
def test_implements_controller_protocol_and_action_mapping():
    agent = DQNAgent(3, tunnel_actions(), DQNConfig(seed=3))
    assert isinstance(agent, Controller)
    assert agent.n_actions == 33 and agent.name == "dqn"
    a = agent.act(Observation(np.array([0.2, 0.5, 0.9])))
    assert isinstance(a, Action)
    i = int(a.sample[0])
    np.testing.assert_array_equal(a.applied, [float(i)])            # fan count == index
    info = agent.observe(-0.5, Observation(np.array([0.3, 0.5, 0.9])))
    assert isinstance(info, StepInfo) and info.learning
    assert np.isfinite(info.td_error) and np.isfinite(info.value)

    crawler = DQNAgent(2, CRAWLER_ACTIONS, DQNConfig())
    seen = set()
    for _ in range(50):
        a = crawler.act(Observation(np.array([0.1, 0.9])))
        np.testing.assert_array_equal(a.applied, CRAWLER_ACTIONS[int(a.sample[0])])
        seen.add(int(a.sample[0]))
        crawler.observe(0.0, Observation(np.array([0.1, 0.9])))
    assert seen == {0, 1, 2, 3}                                       # epsilon = 1 at start


def test_tunnel_actions_sets():
    assert tunnel_actions() == tuple((float(i),) for i in range(33))
    assert [a[0] for a in tunnel_actions(32, 4)] == [0, 4, 8, 12, 16, 20, 24, 28, 32]
    assert [a[0] for a in tunnel_actions(32, 5)][-2:] == [30, 32]
    with pytest.raises(ValueError, match="step"):
        tunnel_actions(32, 0)


def test_bad_inputs_raise():
    agent = DQNAgent(2, CRAWLER_ACTIONS)
    with pytest.raises(RuntimeError):
        agent.observe(0.0, Observation(np.zeros(2)))
    with pytest.raises(ValueError, match="state_dim=2"):
        agent.act(Observation(np.zeros(3)))
    with pytest.raises(ValueError, match="finite"):
        agent.act(Observation(np.array([0.1, np.nan])))
    agent.act(Observation(np.zeros(2)))
    with pytest.raises(ValueError, match="reward"):
        agent.observe(float("inf"), Observation(np.zeros(2)))
    assert len(agent.replay) == 0                         # nothing stored from a bad step
    with pytest.raises(ValueError, match="actions"):
        DQNAgent(2, [])
    with pytest.raises(ValueError, match="state_dim"):
        DQNAgent(0, CRAWLER_ACTIONS)


# -- targets -------------------------------------------------------------------------------
@pytest.mark.parametrize("double", [True, False])
def test_td_target_matches_explicit_formula_on_fixed_batch(double):
    cfg = small_cfg(double=double, gamma=0.9)
    agent = DQNAgent(3, tunnel_actions(32, 8), cfg)
    rng = np.random.default_rng(7)
    # make online and target differ so Double and plain DQN give different targets
    agent.q_target.params += 0.3 * rng.standard_normal(agent.q.n_params)
    s2 = rng.random((10, 3))
    r = rng.standard_normal(10)
    done = (rng.random(10) < 0.3).astype(float)
    qo = explicit_q(agent.q.W, agent.q.b, s2)
    qt = explicit_q(agent.q_target.W, agent.q_target.b, s2)
    if double:
        boot = qt[np.arange(10), np.argmax(qo, axis=1)]
    else:
        boot = qt.max(axis=1)
    expect = r + 0.9 * (1 - done) * boot
    np.testing.assert_allclose(agent.td_target(r, s2, 0.9 * (1 - done)), expect, rtol=1e-12)
    if double:   # the two targets really differ here
        assert not np.allclose(expect, r + 0.9 * (1 - done) * qt.max(axis=1))


def test_stepinfo_td_error_and_value():
    cfg = small_cfg(learning_starts=5, gamma=0.8, reward_scale=2.0)
    agent = DQNAgent(2, CRAWLER_ACTIONS, cfg)
    random_run(agent, 30)                                  # some updates done
    agent.q_target.params += 0.1                           # online != target
    agent._cache_s = None
    s = np.array([0.3, 0.6])
    s2 = np.array([0.4, 0.1])
    a = int(agent.act(Observation(s)).sample[0])
    qo_s = explicit_q(agent.q.W, agent.q.b, s[None])[0]
    qo_s2 = explicit_q(agent.q.W, agent.q.b, s2[None])[0]
    qt_s2 = explicit_q(agent.q_target.W, agent.q_target.b, s2[None])[0]
    td_expect = 2.0 * 0.7 + 0.8 * qt_s2[np.argmax(qo_s2)] - qo_s[a]
    info = agent.observe(0.7, Observation(s2))
    assert info.td_error == pytest.approx(td_expect, rel=1e-10, abs=1e-12)
    # value is max_a Q(s', a) of the online network after this step's update
    assert info.value == pytest.approx(np.max(explicit_q(agent.q.W, agent.q.b, s2[None])),
                                       rel=1e-12)
    assert info.window_fill == 31 and info.window_size == 200


def test_one_update_equals_explicit_huber_gradient_adam_step():
    cfg = small_cfg(learning_starts=10, huber_delta=0.5, grad_clip_norm=0.0, target_tau=0.25)
    agent = DQNAgent(2, CRAWLER_ACTIONS, cfg)
    random_run(agent, 9)                                   # 9 < learning_starts: no updates
    assert agent.updates == 0
    # replicate the next sample/update by hand
    p0, t0 = agent.q.params.copy(), agent.q_target.params.copy()
    agent.act(Observation(np.array([0.5, 0.5])))
    rng_act = copy.deepcopy(agent.rng)
    agent.observe(1.0, Observation(np.array([0.2, 0.8])))
    assert agent.updates == 1
    # the update drew the batch from the generator right after act's draws
    idx = rng_act.integers(0, 10, size=cfg.batch_size)
    buf = agent.replay
    s, a, r, s2, d = buf.s[idx], buf.a[idx], buf.r[idx], buf.s2[idx], buf.disc[idx]
    net = DQNAgent(2, CRAWLER_ACTIONS, cfg).q                 # a scratch net with p0
    net.params[...] = p0
    tgt = DQNAgent(2, CRAWLER_ACTIONS, cfg).q
    tgt.params[...] = t0
    qo2 = explicit_q(net.W, net.b, s2)
    assert np.all(d == cfg.gamma)                          # one-step, no terminals
    y = r + d * explicit_q(tgt.W, tgt.b, s2)[np.arange(8), qo2.argmax(1)]

    def loss(p):
        net.params[...] = p
        q = explicit_q(net.W, net.b, s)
        return np.mean(huber(q[np.arange(8), a] - y, 0.5)[0])

    h = 1e-6
    g = np.array([(loss(p0 + h * e) - loss(p0 - h * e)) / (2 * h) for e in np.eye(len(p0))])
    # Adam step 1: p -= lr * g / (|g| + eps)
    p1 = p0 - cfg.lr * g / (np.abs(g) + cfg.adam_eps)
    mask = np.abs(g) > 1e-6        # where |g| ~ 0 the sign is ill-conditioned under FD
    np.testing.assert_allclose(agent.q.params[mask], p1[mask], rtol=0, atol=1e-9)
    np.testing.assert_allclose(agent.q_target.params, 0.75 * t0 + 0.25 * agent.q.params,
                               rtol=1e-12)


def test_periodic_hard_target_update():
    cfg = small_cfg(learning_starts=10, target_tau=1.0, target_period=5)
    agent = DQNAgent(2, CRAWLER_ACTIONS, cfg)
    init = agent.q_target.params.copy()
    random_run(agent, 13)                                  # updates at steps 10..13 -> 4
    assert agent.updates == 4
    np.testing.assert_array_equal(agent.q_target.params, init)
    random_run(agent, 1, seed=9)
    assert agent.updates == 5
    np.testing.assert_array_equal(agent.q_target.params, agent.q.params)


def test_gradient_clipping_bounds_update_norm():
    cfg = small_cfg(learning_starts=8, grad_clip_norm=1e-3, lr=1e-2, adam_beta1=0.0,
                    adam_beta2=0.0, adam_eps=1.0)
    # with beta1 = beta2 = 0, eps = 1: step = lr * g / (|g| + 1) ~ lr * g for tiny g
    agent = DQNAgent(2, CRAWLER_ACTIONS, cfg)
    random_run(agent, 7)
    p0 = agent.q.params.copy()
    random_run(agent, 1, seed=5)
    assert agent.updates == 1 and agent.last_grad_norm > 1e-3
    step = np.linalg.norm(agent.q.params - p0)
    assert step <= 1e-2 * 1e-3 * 1.0001


def test_epsilon_schedule_and_eval_mode():
    cfg = small_cfg(eps_start=1.0, eps_end=0.1, eps_decay_steps=100, eps_eval=0.0)
    agent = DQNAgent(2, CRAWLER_ACTIONS, cfg)
    assert agent.epsilon == 1.0
    random_run(agent, 50)
    assert agent.epsilon == pytest.approx(0.55)
    random_run(agent, 100)
    assert agent.epsilon == pytest.approx(0.1)
    agent.eval()
    assert agent.epsilon == 0.0
    p = agent.q.params.copy()
    _, infos = random_run(agent, 20)
    np.testing.assert_array_equal(agent.q.params, p)      # no learning in eval mode
    assert not infos[-1].learning
    s = np.array([0.3, 0.3])
    assert int(agent.act(Observation(s)).sample[0]) == agent.greedy_action(s)


# -- config --------------------------------------------------------------------------------
@pytest.mark.parametrize("name,value,rng_text", [
    ("gamma", 1.5, "is out of range: valid range [0, 0.9999]"),
    ("gamma", -0.1, "is out of range: valid range [0, 0.9999]"),
    ("lr", 0.0, "is out of range: valid range [1e-07, 1]"),
    ("lr", 2.0, "is out of range: valid range [1e-07, 1]"),
    ("lr", float("inf"), "is out of range: valid range [1e-07, 1]"),
    ("batch_size", 0, "is out of range: valid range [1, 4096]"),
    ("batch_size", 32.5, "is not an integer: valid range [1, 4096]"),
    ("replay_capacity", "big", "is not an integer: valid range [1, 1e+07]"),
    ("eps_start", 2.0, "is out of range: valid range [0, 1]"),
    ("target_tau", float("nan"), "is out of range: valid range [1e-06, 1]"),
    ("target_period", 0, "is out of range: valid range [1, 1e+06]"),
    ("updates_per_step", True, "is not an integer: valid range [0, 64]"),
    ("seed", -1, "is out of range: valid range [0, "),
    ("hidden", (64, 0), "is out of range: valid range [1, 1024]"),
    ("hidden", (64, 2000), "is out of range: valid range [1, 1024]"),
    ("hidden", (), "must be 1..8 integer widths, each in [1, 1024]"),
    ("hidden", (8,) * 9, "must be 1..8 integer widths, each in [1, 1024]"),
    ("hidden", (64.0, 64), "must be 1..8 integer widths, each in [1, 1024]"),
    ("hidden", 64, "must be 1..8 integer widths, each in [1, 1024]"),
    ("activation", "sigmoid", "is invalid: must be one of ('relu', 'tanh')"),
    ("double", "yes", "is not true or false"),
])
def test_config_errors_name_field_value_and_range(name, value, rng_text):
    with pytest.raises(ValueError) as e:
        DQNConfig(**{name: value})
    msg = str(e.value)
    assert re.search(rf"\bDQNConfig\.{name}'? = {re.escape(repr(value))} ", msg), msg
    assert rng_text in msg, msg
    description = next(f.metadata["description"] for f in dataclasses.fields(DQNConfig)
                       if f.name == name)
    assert msg.endswith(f"({description})"), msg


def test_config_cross_field_checks():
    with pytest.raises(ValueError, match=re.escape(
            "DQNConfig.eps_end = 0.5 is out of range: valid range [0, eps_start = 0.2]")):
        DQNConfig(eps_start=0.2, eps_end=0.5)
    with pytest.raises(ValueError, match=re.escape(
            "DQNConfig.batch_size = 64 is out of range: valid range [1, replay_capacity = 10]")):
        DQNConfig(batch_size=64, replay_capacity=10)
    DQNConfig(eps_start=0.2, eps_end=0.2, batch_size=10, replay_capacity=10)   # bounds valid


@pytest.mark.parametrize("cls,runtime", [(DQNConfig, {"dqn.lr", "dqn.eps_end"})])
def test_every_field_is_declared_with_range_and_defaults_validate(cls, runtime):
    specs = specs_of(cls, "dqn")
    assert [s.name for s in specs] == [f"dqn.{f.name}" for f in dataclasses.fields(cls)]
    for spec, f in zip(specs, dataclasses.fields(cls)):
        assert spec.description and spec.default == f.default, f.name
        if f.type in ("int", "float", "tuple[int, ...]"):
            assert spec.min is not None and spec.max is not None, f.name
            for v in (f.default if isinstance(f.default, tuple) else (f.default,)):
                assert spec.min <= v <= spec.max, f.name
        if f.type == "int" or f.name == "hidden":
            assert f.name == "seed" or spec.unit, f.name     # counts say what they count
    assert {s.name for s in specs if s.runtime} == runtime
    cls()                                                 # defaults are valid
    assert cls(hidden=[32, 32]).hidden == (32, 32)        # list accepted, stored as tuple
    with pytest.raises(dataclasses.FrozenInstanceError):
        cls().gamma = 0.5


# -- determinism and persistence -----------------------------------------------------------
def test_deterministic_for_a_seed():
    a1, i1 = random_run(DQNAgent(3, tunnel_actions(32, 4), small_cfg(seed=11)), 200)
    a2, i2 = random_run(DQNAgent(3, tunnel_actions(32, 4), small_cfg(seed=11)), 200)
    a3, _ = random_run(DQNAgent(3, tunnel_actions(32, 4), small_cfg(seed=12)), 200)
    assert a1 == a2
    assert [i.td_error for i in i1] == [i.td_error for i in i2]
    assert a1 != a3


def test_reset_with_seed_equals_fresh_agent():
    agent = DQNAgent(2, CRAWLER_ACTIONS, small_cfg(seed=1))
    random_run(agent, 100)
    agent.reset(seed=4)
    assert agent.steps == 0 and len(agent.replay) == 0
    fresh = DQNAgent(2, CRAWLER_ACTIONS, small_cfg(seed=4))
    np.testing.assert_array_equal(agent.q.params, fresh.q.params)
    assert random_run(agent, 80)[0] == random_run(fresh, 80)[0]
    agent.reset()                                          # no seed: a new random init
    assert not np.array_equal(agent.q.params, fresh.q.params)


@pytest.mark.parametrize("split_after_act", [False, True])
@pytest.mark.parametrize("roundtrip", ["direct", "pickle"])
def test_save_load_continue_equals_not_stopping(split_after_act, roundtrip):
    cfg = small_cfg(seed=5, replay_capacity=64)          # buffer wraps within the run
    rng_env = np.random.default_rng(99)
    states = rng_env.random((401, 3))
    rewards = rng_env.standard_normal(400)
    acts = tunnel_actions(32, 4)

    def run(agent, t0, t1, log, first_act=True):
        for t in range(t0, t1):
            if first_act or t > t0:
                log.append(int(agent.act(Observation(states[t])).sample[0]))
            info = agent.observe(rewards[t], Observation(states[t + 1]))
            log.append((info.td_error, info.value))

    ref, log_ref = DQNAgent(3, acts, cfg), []
    run(ref, 0, 400, log_ref)

    a, log_a = DQNAgent(3, acts, cfg), []
    run(a, 0, 150, log_a)
    if split_after_act:                                 # save between act and observe
        log_a.append(int(a.act(Observation(states[150])).sample[0]))
    d = a.state_dict()
    if roundtrip == "pickle":
        d = pickle.loads(pickle.dumps(d))
    random_run(a, 30)                                   # the old agent moves on: no aliasing
    b = DQNAgent(3, acts, cfg)
    b.load_state_dict(d)
    run(b, 150, 400, log_a, first_act=not split_after_act)
    assert log_a == log_ref
    np.testing.assert_array_equal(b.q.params, ref.q.params)
    np.testing.assert_array_equal(b.q_target.params, ref.q_target.params)
    np.testing.assert_array_equal(b.opt.v, ref.opt.v)
    assert b.rng.bit_generator.state == ref.rng.bit_generator.state


def test_load_state_dict_rejects_structural_mismatch_adopts_the_rest():
    d = DQNAgent(2, CRAWLER_ACTIONS, small_cfg()).state_dict()
    with pytest.raises(ValueError, match=r"hidden=\(16, 16\).*hidden=\(8, 8\)"):
        DQNAgent(2, CRAWLER_ACTIONS, small_cfg(hidden=(8, 8))).load_state_dict(d)
    with pytest.raises(ValueError, match="replay_capacity"):
        DQNAgent(2, CRAWLER_ACTIONS, small_cfg(replay_capacity=300)).load_state_dict(d)
    with pytest.raises(ValueError, match="actions"):
        DQNAgent(2, CRAWLER_ACTIONS[::-1], small_cfg()).load_state_dict(d)
    with pytest.raises(ValueError, match="state_dim=3"):
        DQNAgent(3, CRAWLER_ACTIONS, small_cfg()).load_state_dict(d)
    other = DQNAgent(2, CRAWLER_ACTIONS, small_cfg(gamma=0.5, lr=0.01))
    other.load_state_dict(d)                     # e.g. lr changed at run time before the save
    assert other.config == small_cfg()


def test_runtime_config_replacement_takes_effect():
    """A ROS node may swap in dataclasses.replace(agent.config, lr=...) while running."""
    a = DQNAgent(2, CRAWLER_ACTIONS, small_cfg(learning_starts=8, seed=1))
    b = DQNAgent(2, CRAWLER_ACTIONS, small_cfg(learning_starts=8, seed=1, lr=0.05))
    a.config = dataclasses.replace(a.config, lr=0.05)
    random_run(a, 30)
    random_run(b, 30)
    np.testing.assert_array_equal(a.q.params, b.q.params)


# -- n-step returns and terminals ----------------------------------------------------------
def _feed(agent, states, rewards, terminal_at=None):
    for t, r in enumerate(rewards):
        agent.act(Observation(states[t]))
        agent.observe(r, Observation(states[t + 1]), terminal=(t == terminal_at))


def test_one_step_transitions_stored_verbatim():
    agent = DQNAgent(1, [[0.0], [1.0]], small_cfg(gamma=0.8, reward_scale=0.5))
    states = np.arange(6.0)[:, None] / 10
    _feed(agent, states, [1.0, 2.0, 3.0, 4.0, 5.0], terminal_at=2)
    buf = agent.replay
    np.testing.assert_allclose(buf.r[:5], [0.5, 1.0, 1.5, 2.0, 2.5])
    np.testing.assert_allclose(buf.s2[:5, 0], states[1:, 0])
    np.testing.assert_allclose(buf.disc[:5], [0.8, 0.8, 0.0, 0.8, 0.8])


def test_n_step_returns_match_explicit_sums():
    g, n = 0.9, 3
    agent = DQNAgent(1, [[0.0], [1.0]], small_cfg(gamma=g, n_step=n))
    states = np.arange(10.0)[:, None] / 10
    rewards = [1.0, -2.0, 0.5, 3.0, 0.0, 1.5, -1.0]       # terminal after t = 5; t = 6 starts anew
    _feed(agent, states, rewards[:6], terminal_at=5)
    buf = agent.replay
    # t=0..3 get full 3-step returns; t=3's ends in the terminal s_6 and t=4, 5 are flushed
    # by it: those three have disc 0
    R = [sum(g ** k * rewards[t + k] for k in range(n)) for t in range(4)]
    R += [rewards[4] + g * rewards[5], rewards[5]]
    assert len(buf) == 6
    np.testing.assert_allclose(buf.r[:6], R, rtol=1e-12)
    np.testing.assert_allclose(buf.s[:6, 0], states[:6, 0])
    np.testing.assert_allclose(buf.s2[:6, 0], [states[3, 0], states[4, 0], states[5, 0],
                                               states[6, 0], states[6, 0], states[6, 0]])
    np.testing.assert_allclose(buf.disc[:6], [g ** 3] * 3 + [0.0, 0.0, 0.0])
    assert agent._nq == []
    _feed(agent, states[6:], [1.0, 1.0])                  # only queued, not yet n steps
    assert len(buf) == 6 and len(agent._nq) == 2


def test_n_step_state_dict_roundtrip_keeps_queue():
    cfg = small_cfg(n_step=4, seed=2)
    a, b = DQNAgent(2, CRAWLER_ACTIONS, cfg), DQNAgent(2, CRAWLER_ACTIONS, cfg)
    random_run(a, 42)
    b.load_state_dict(pickle.loads(pickle.dumps(a.state_dict())))
    assert len(b._nq) == 3
    assert random_run(a, 60, seed=8)[0] == random_run(b, 60, seed=8)[0]
    np.testing.assert_array_equal(a.replay.r, b.replay.r)


@pytest.mark.parametrize("n_step", [1, 3])
def test_npz_persistence_without_pickle(n_step, tmp_path):
    """The project's .npz persistence (no pickle) restores the agent exactly, n-step queue too."""
    from kac_controller import persistence
    make = lambda: DQNAgent(2, CRAWLER_ACTIONS, small_cfg(seed=4, n_step=n_step))  # noqa: E731
    ref, a = make(), make()
    random_run(ref, 50)
    random_run(a, 50)
    persistence.save_controller_state(a, tmp_path / "agent.npz")
    b = make()
    persistence.load_controller_state(b, tmp_path / "agent.npz")
    assert len(b._nq) == n_step - 1
    (a_ref, i_ref), (a_b, i_b) = random_run(ref, 50, seed=7), random_run(b, 50, seed=7)
    assert a_ref == a_b
    assert [(i.td_error, i.value) for i in i_ref] == [(i.td_error, i.value) for i in i_b]
    np.testing.assert_array_equal(ref.replay.r, b.replay.r)
