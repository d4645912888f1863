"""Tests of kac_controller.decision_period against independent truth (scripted inner
controllers and explicit sums), plus exact save/restore with a real kernel actor-critic."""
import numpy as np
import pytest

from kac_controller import factory, runtime_params
from kac_controller.decision_period import (ActionHysteresis, DecisionPeriod,
                                            ExplorationSchedule, wrap_controller,
                                            wrap_from_values)
from kac_controller.interface import Action, Observation, StepInfo


class Scripted:
    """Inner controller that returns action = number of act() calls so far and records what
    observe() receives."""

    name = "scripted"

    def __init__(self):
        self.reset()

    def reset(self, seed=None):
        self.acts, self.observed, self.act_obs = 0, [], []
        self.explore, self.learning = True, True

    def act(self, obs):
        self.act_obs.append(obs)
        a = np.array([float(self.acts)])
        self.acts += 1
        return Action(applied=a, sample=a.copy())

    def observe(self, r, obs):
        self.observed.append((r, obs))
        return StepInfo(td_error=r, window_fill=len(self.observed), window_size=99, learning=True)


def loop(ctl, rewards, states=None):
    """The interface order of inprocess.run_episode: observe (t > 0) then act."""
    obs = [Observation(np.array([float(t)])) for t in range(len(rewards) + 1)]
    applied, infos = [], []
    for t in range(len(rewards) + 1):
        if t > 0:
            infos.append(ctl.observe(rewards[t - 1], obs[t]))
        applied.append(float(ctl.act(obs[t]).applied[0]))
    return obs, applied, infos


@pytest.mark.parametrize("k", [1, 2, 3, 5])
def test_holds_action_exactly_k_steps(k):
    inner = Scripted()
    ctl = DecisionPeriod(inner, period=k)
    T = 23
    obs, applied, infos = loop(ctl, list(range(T)))
    # step t applies the decision made at step k * floor(t / k)
    assert applied == [float(t // k) for t in range(T + 1)]
    # the inner acted at steps 0, k, 2k, ... on exactly those observations
    assert [o.state[0] for o in inner.act_obs] == [float(t) for t in range(0, T + 1, k)]
    assert ctl.decisions_ == len(inner.act_obs)
    # learning steps are reported only at period ends
    assert [i.learning for i in infos] == [((t + 1) % k == 0) for t in range(T)]


@pytest.mark.parametrize("aggregate,g", [("sum", 1.0), ("sum", 0.8), ("mean", 1.0), ("mean", 0.5)])
def test_aggregated_reward_and_next_state(aggregate, g):
    k, T = 4, 18
    rng = np.random.default_rng(0)
    rewards = list(rng.normal(size=T))
    inner = Scripted()
    ctl = DecisionPeriod(inner, period=k, aggregate=aggregate, reward_gamma=g)
    obs, _, _ = loop(ctl, rewards)
    assert len(inner.observed) == T // k
    for m, (R, o) in enumerate(inner.observed):
        expect = sum(g ** j * rewards[m * k + j] for j in range(k))
        if aggregate == "mean":
            expect /= k
        assert R == pytest.approx(expect, rel=1e-12, abs=1e-12)
        assert o is obs[(m + 1) * k]            # the very observation the next act() gets
    assert ctl.macro_gamma == pytest.approx(g ** k)


def test_period_one_is_transparent_for_a_real_learner():
    vals = {"critic.window": 10}
    a = factory.make_controller("kernel_ac_main", "tunnel", vals, seed=3)
    b = DecisionPeriod(factory.make_controller("kernel_ac_main", "tunnel", vals, seed=3), 1)
    for ctl in (a, b):
        ctl.reset(3)
    rng = np.random.default_rng(1)
    s = [Observation(rng.random(2)) for _ in range(60)]
    for t in range(59):
        xa, xb = a.act(s[t]), b.act(s[t])
        assert np.array_equal(xa.sample, xb.sample)
        a.observe(-float(t % 3), s[t + 1]); b.observe(-float(t % 3), s[t + 1])
    assert np.array_equal(a.theta_, b.theta_)


def _run(ctl, states, rewards, start, stop, out):
    for t in range(start, stop):
        if t > 0:
            ctl.observe(rewards[t - 1], states[t])
        out.append(np.array(ctl.act(states[t]).sample, float))


def _stack(vals, seed):
    inner = factory.make_controller("kernel_ac_main", "tunnel", vals, seed=seed)
    return wrap_controller(inner, period=3, aggregate="mean", reward_gamma=0.9,
                           sigma_schedule=(2.5, 0.5, 40), alpha_power=1.0,
                           explore_off_after=70, hysteresis=0.5)


@pytest.mark.parametrize("split", [31, 32, 33, 71])
def test_save_load_continue_is_exact(split):
    """save -> load into a fresh stack -> continue == uninterrupted, for splits at every
    phase of the decision period and after exploration was switched off."""
    vals = {"critic.window": 12}
    rng = np.random.default_rng(5)
    states = [Observation(rng.random(2)) for _ in range(101)]
    rewards = list(-rng.random(100))
    ref = _stack(vals, 7); ref.reset(7)
    want = []
    _run(ref, states, rewards, 0, 101, want)
    a = _stack(vals, 7); a.reset(7)
    got = []
    _run(a, states, rewards, 0, split, got)
    d = a.state_dict()
    b = _stack(vals, 99); b.reset(99)            # different seed: everything must come from d
    b.load_state_dict(d)
    _run(b, states, rewards, split, 101, got)
    assert len(got) == len(want)
    for x, y in zip(got, want):
        assert np.array_equal(x, y)
    assert np.array_equal(b.unwrapped.theta_, ref.unwrapped.theta_)
    assert b.unwrapped.actor.config.sigma_a == ref.unwrapped.actor.config.sigma_a


def test_sigma_schedule_alpha_power_and_explore_off():
    inner = factory.make_controller("kernel_ac_main", "tunnel",
                                    {"actor.alpha": 0.2, "actor.sigma_a": 2.0}, seed=1)
    ctl = ExplorationSchedule(inner, sigma_schedule=(2.0, 0.5, 100), alpha_power=2.0,
                              explore_off_after=150, update_every=1)
    ctl.reset(1)
    rng = np.random.default_rng(2)
    for t in range(200):
        s = Observation(rng.random(2))
        if t > 0:
            ctl.observe(-1.0, s)
        a = ctl.act(s)
        sig = 2.0 + (0.5 - 2.0) * min(1.0, t / 100)
        assert inner.actor.config.sigma_a == pytest.approx(sig)
        assert inner.actor._inv_var == pytest.approx(1 / sig ** 2)
        assert inner.actor.config.alpha == pytest.approx(0.2 * (sig / 2.0) ** 2)
        if t >= 150:           # the mean action, rounded and clipped
            mu = inner.actor.mean(inner.features(s.state))
            assert a.sample[0] == pytest.approx(mu)
            assert inner.explore is False
    # the noise actually drawn has the scheduled std (not only the score's 1/sigma^2)
    noise = []
    ctl2 = ExplorationSchedule(factory.make_controller("kernel_ac_main", "tunnel",
                                                       {"actor.sigma_a": 2.0}, seed=4),
                               sigma_schedule=(2.0, 0.5, 10), update_every=1)
    ctl2.reset(4)
    s = Observation(np.array([0.5, 0.5]))
    ctl2.learning = False
    for t in range(4000):
        if t > 0:
            ctl2.observe(-1.0, s)
        a = ctl2.act(s)
        if t >= 10:
            noise.append(a.sample[0] - ctl2.unwrapped.actor.mean(ctl2.unwrapped.features(s.state)))
    assert np.std(noise) == pytest.approx(0.5, rel=0.05)
    ctl.reset(1)               # reset restores the configured values
    assert inner.actor.config.sigma_a == 2.0 and inner.actor.config.alpha == 0.2


def test_explore_off_sets_dqn_epsilon_to_zero():
    inner = factory.make_controller("dqn", "tunnel", {"dqn.learning_starts": 10**6}, seed=1)
    ctl = ExplorationSchedule(inner, explore_off_after=5, update_every=1)
    ctl.reset(1)
    s = Observation(np.array([0.5, 0.5]))
    for t in range(8):
        if t > 0:
            ctl.observe(-1.0, s)
        ctl.act(s)
        assert (inner.config.eps_end == 0.0) == (t >= 5)


def test_action_hysteresis():
    class Seq(Scripted):
        seq = [10.0, 10.9, 11.6, 12.2, 11.0, 10.9, 9.0]

        def act(self, obs):
            a = np.array([self.seq[self.acts]]); self.acts += 1
            return Action(applied=np.round(a), sample=a)
    ctl = ActionHysteresis(Seq(), band=0.5)
    applied = []
    for t in range(7):
        if t:
            ctl.observe(0.0, Observation(np.zeros(1)))
        applied.append(float(ctl.act(Observation(np.zeros(1))).applied[0]))
    # changes only when |sample - last applied| > 1.0
    assert applied == [10.0, 10.0, 12.0, 12.0, 12.0, 11.0, 9.0]


def test_wrap_from_values_and_errors():
    inner = Scripted()
    assert wrap_from_values(inner, {}) is inner
    c = wrap_from_values(Scripted(), {"decision_period.period": 4,
                                      "decision_period.explore_off_after": 10})
    assert isinstance(c, ExplorationSchedule) and isinstance(c.inner, DecisionPeriod)
    assert c.inner.period == 4 and c.name == "scripted"
    with pytest.raises(ValueError, match=r"'decision_period.nac_rls.period' \(did you mean "
                       r"'decision_period.period'"):
        wrap_from_values(Scripted(), {"decision_period.nac_rls.period": 1})
    with pytest.raises(ValueError, match="decision_period.period"):
        factory.make_controller("kernel_ac_main", "tunnel", {"decision_period.period": 0})
    c.explore = False
    assert c.unwrapped.explore is False
    with pytest.raises(ValueError, match="period"):
        DecisionPeriod(Scripted(), 0)
    with pytest.raises(ValueError, match="aggregate"):
        DecisionPeriod(Scripted(), 2, aggregate="max")
    with pytest.raises(RuntimeError):
        DecisionPeriod(Scripted(), 2).observe(0.0, Observation(np.zeros(1)))


def test_values_the_schedule_owns_refuse_a_runtime_change_and_others_do_not():
    """The tuned kernel AC anneals sigma_a: a runtime sigma_a or alpha would be overwritten by
    the schedule, so they are refused naming it; without the schedule they are taken."""
    from kac_tools.runs.inprocess import params_file_values
    from pathlib import Path
    config = Path(__file__).resolve().parents[2] / "src" / "kac_controller" / "config"
    for name, owned in (("tunnel_tuned.yaml", True), ("tunnel.yaml", False)):
        values = params_file_values(config / name)
        ctl = factory.make_controller("kernel_ac_main", "tunnel", values, seed=1)
        for param in ("actor.sigma_a", "actor.alpha"):
            if owned:
                with pytest.raises(ValueError, match="owned by the exploration schedule"):
                    runtime_params.check_runtime_value(ctl, param, 0.5)
            else:
                runtime_params.check_runtime_value(ctl, param, 0.5)


def test_run_config_refuses_what_the_wrappers_cannot_do():
    # the declared range is the wrapper's: g = 0 would zero every step after the first
    with pytest.raises(ValueError, match=r"'decision_period.reward_gamma' = 0.0 is out of range: valid range \(0, 1\]"):
        factory.run_config("kernel_ac_main", "tunnel",
                           {"decision_period.period": 2, "decision_period.reward_gamma": 0.0})
    # on the crawler's discrete actions an annealed sigma_a or a hysteresis would do nothing
    for name, value in (("decision_period.sigma_start", 2.0), ("decision_period.hysteresis", 0.5)):
        values = {name: value, "decision_period.sigma_end": 1.0}
        with pytest.raises(ValueError, match=f"{name}: task 'crawler' has discrete actions"):
            factory.run_config("kernel_ac_main", "crawler", values)
        factory.build_controller(factory.run_config("kernel_ac_main", "tunnel", values))
    # what does work on discrete actions stays accepted
    factory.build_controller(factory.run_config(
        "kernel_ac_main", "crawler", {"decision_period.period": 2,
                                      "decision_period.explore_off_after": 100}))
