"""Terminal transitions and episode boundaries in the sliding-window critic (beyond the paper,
whose tasks are continuing; docs/learning_core.md section 1, "Episodic tasks").

References, independent of the implementation's update formulas: the window's K rebuilt from its
states (Eq. 23), H with rows e_i - g_i e_{i+1} (Eq. 18 with a per-transition discount, g_i = 0
after termination), D (Eq. 17) and M = diag(m_i) (m_i = 0 for a bridge), solved densely:

* main (Eq. 27):        A = (eps I + K H^T D^2 M H K)^{-1} K H^T D^2 M R
* alternative (Eq. 29): A = (K + cI)^{-1} pinv(D M H) D M R
* lstd:                 A = (Phi^T D^2 M H K + eps I)^{-1} Phi^T D^2 M R,  Phi = K[:n]

The window contents (states, rewards, g, m) are recorded by the test from the stream it feeds,
not read back from the critic.
"""
import numpy as np
import pytest

from kac_controller.config import CriticConfig, GaussianActorConfig, KernelACConfig, RBFConfig
from kac_controller.critic import (SlidingWindowCritic, discount_weights,
                                   masked_bellman_solution)
from kac_controller.decision_period import DecisionPeriod
from kac_controller.interface import Observation
from kac_controller.kernel_ac import KernelActorCritic
from kac_controller.kernels import gaussian_kernel_matrix

METHODS = ["main", "alternative", "lstd"]


def _dense(method, X, R, g, m, cfg):
    n = len(R)
    K = gaussian_kernel_matrix(np.asarray(X), sigma=cfg.sigma)
    H = np.zeros((n, n + 1))
    H[np.arange(n), np.arange(n)] = 1.0
    H[np.arange(n), np.arange(n) + 1] = -np.asarray(g)
    D = np.diag(discount_weights(n, cfg.beta))
    M = np.diag(m)
    R = np.asarray(R)
    if method == "main":
        lhs = cfg.epsilon * np.eye(n + 1) + K @ H.T @ D @ D @ M @ H @ K
        return np.linalg.solve(lhs, K @ H.T @ D @ D @ M @ R)
    if method == "alternative":
        Y = np.linalg.pinv(D @ M @ H) @ D @ M @ R
        return np.linalg.solve(K + cfg.inverse_reg * np.eye(n + 1), Y)
    Phi = K[:n]
    return np.linalg.solve(Phi.T @ D @ D @ M @ H @ K + cfg.epsilon * np.eye(n + 1),
                           Phi.T @ D @ D @ M @ R)


def _episodic_events(rng, n_events, d=2, p_repeat=0.2, max_len=7, long_len=40):
    """('push', r, s_next, terminated) and ('bridge', s_new) events: episodes of 0..max_len
    transitions (one in six of long_len, so windows without any boundary occur too), each
    ending by termination or truncation, states with exact repeats."""
    s = rng.random(d)
    events = []
    while len(events) < n_events:
        length = (long_len if rng.random() < 1 / 6 else int(rng.integers(0, max_len + 1)))
        end_terminal = rng.random() < 0.5
        for k in range(length):
            s = s.copy() if rng.random() < p_repeat else rng.random(d)
            events.append(("push", float(rng.normal()), s,
                           end_terminal and k == length - 1))
        s = rng.random(d) if rng.random() < 0.8 else s.copy()
        events.append(("bridge", s))
    return events[:n_events]


class _Record:
    """The test's own record of the stream: states and (r, g, m) per transition."""

    def __init__(self, s0, gamma):
        self.X, self.rows, self.gamma = [np.array(s0)], [], gamma

    def push(self, r, s_next, terminated):
        self.rows.append((r, 0.0 if terminated else self.gamma, 1.0))
        self.X.append(np.array(s_next))

    def bridge(self, s_new):
        self.rows.append((0.0, self.gamma, 0.0))
        self.X.append(np.array(s_new))

    def window(self, N):
        n = min(len(self.rows), N)
        rows = self.rows[len(self.rows) - n:]
        X = np.array(self.X[len(self.X) - n - 1:])
        R, g, m = (np.array(v) for v in zip(*rows))
        return X, R, g, m


CASES = [  # (window, fill, beta, rebuild_every, td_error)
    (5, "grow", 0.95, 0, "in_window"),
    (12, "grow", 0.9, 7, "in_window"),
    (30, "grow", 1.0, 0, "pre_update"),
    (8, "wait", 0.97, 0, "in_window"),
]


@pytest.mark.parametrize("case", CASES, ids=lambda c: f"N{c[0]}-{c[1]}-b{c[2]}-rb{c[3]}-{c[4]}")
@pytest.mark.parametrize("method", METHODS)
def test_episodic_window_matches_dense_reference_step_by_step(method, case):
    N, fill, beta, rebuild_every, td_mode = case
    cfg = CriticConfig(method=method, window=N, gamma=0.8, beta=beta, sigma=0.3,
                       epsilon=1e-2, inverse_reg=1e-2, fill=fill, rebuild_every=rebuild_every,
                       td_error=td_mode)
    rng = np.random.default_rng(100 + N)
    events = _episodic_events(rng, 260)
    c = SlidingWindowCritic(cfg, 2)
    s0 = rng.random(2)
    c.start(s0)
    rec = _Record(s0, cfg.gamma)
    worst = 0.0
    n_special_seen = n_plain_seen = 0
    for ev in events:
        s_prev = rec.X[-1]
        if ev[0] == "push":
            _, r, s_next, term = ev
            v_old = (c.value(s_prev), c.value(s_next))
            td = c.push(s_prev, r, s_next, terminated=term)
            rec.push(r, s_next, term)
        else:
            c.bridge(ev[1])
            rec.bridge(ev[1])
        X, R, g, m = rec.window(N)
        assert np.array_equal(c.window_, X)
        assert np.array_equal(c.rewards_, R)
        assert np.array_equal(c.discounts_, g) and np.array_equal(c.mask_, m)
        assert c.n_transitions == len(R)
        special = bool(np.any(m == 0.0) or np.any(g == 0.0))
        n_special_seen += special
        n_plain_seen += not special
        if fill == "wait" and len(R) < N:
            assert np.all(c.alpha_ == 0.0)
            continue
        A = _dense(method, X, R, g, m, cfg)
        worst = max(worst, np.abs(c.alpha_ - A).max() / max(1.0, np.abs(A).max()))
        if ev[0] == "push":
            # Eq. 44: no bootstrap after termination; in-window or pre-update fit
            if td_mode == "pre_update":
                v_s, v_next = v_old
            else:
                v_s, v_next = c.value(s_prev), c.value(s_next)
            expected = r - v_s if term else r + cfg.gamma * v_next - v_s
            assert abs(td - expected) < 1e-9 * (1.0 + abs(expected))
            if term:
                assert c.last_value_ == 0.0
            else:
                assert abs(c.last_value_ - c.value(s_next)) < 1e-9
    assert worst < 1e-9
    assert n_special_seen > 50     # terminal rows and bridges were inside the window
    assert n_plain_seen > 20       # ... and slid out again (the continuing path came back)


def test_masked_bellman_solution_is_the_min_norm_solution_of_the_unmasked_rows():
    rng = np.random.default_rng(3)
    for n in (1, 2, 3, 9, 40):
        for _ in range(5):
            R = rng.normal(size=n)
            g = np.where(rng.random(n) < 0.3, 0.0, 0.7)
            m = np.where(rng.random(n) < 0.3, 0.0, 1.0)
            H = np.zeros((n, n + 1))
            H[np.arange(n), np.arange(n)] = 1.0
            H[np.arange(n), np.arange(n) + 1] = -g
            D = np.diag(discount_weights(n, 0.9))
            M = np.diag(m)
            Y = masked_bellman_solution(R, g, m)
            assert np.allclose(Y, np.linalg.pinv(D @ M @ H) @ D @ M @ R, atol=1e-12)
            keep = m == 1.0
            assert np.allclose((H @ Y)[keep], R[keep], atol=1e-12)


@pytest.mark.parametrize("method", METHODS)
def test_skip_repeats_never_skips_terminal_transitions_or_across_a_bridge(method):
    cfg = CriticConfig(method=method, window=6, skip_repeats=True)
    s = np.array([0.2])
    c = SlidingWindowCritic(cfg, 1)
    c.start(s)
    c.push(s, 0.0, s)
    c.push(s, 0.0, s)
    assert not c.admitted_                          # the corner-trap remedy as before
    c.push(s, 0.0, s, terminated=True)
    assert c.admitted_ and c.discounts_[-1] == 0.0  # a terminal repeat is a new transition
    c.bridge(s)
    c.push(s, 0.0, s)
    assert c.admitted_                              # the last row was a bridge, not a repeat


# ----------------------------------------------------------------------- known values
CHAIN = np.array([[0.0], [0.5], [1.0]])   # s0 -> s1 -> s2 -> terminal (observed at 1.5)
TERMINAL = np.array([1.5])
CHAIN_R = (1.0, 2.0, 3.0)
GAMMA = 0.9
CHAIN_V = np.array([1.0 + GAMMA * (2.0 + GAMMA * 3.0), 2.0 + GAMMA * 3.0, 3.0])  # 5.23, 4.7, 3


def _run_terminating_chain(method, episodes, flags=True, window=20):
    c = SlidingWindowCritic(CriticConfig(method=method, window=window, gamma=GAMMA, beta=1.0,
                                         sigma=0.1, epsilon=1e-7, inverse_reg=1e-7), 1)
    c.start(CHAIN[0])
    path = list(CHAIN) + [TERMINAL]
    for ep in range(episodes):
        if ep and flags:
            c.bridge(CHAIN[0])
        elif ep:                # the boundary taken as an ordinary transition (wrong)
            c.push(TERMINAL, 0.0, CHAIN[0])
        for i in range(3):
            c.push(path[i], CHAIN_R[i], path[i + 1], terminated=flags and i == 2)
    return c


@pytest.mark.parametrize("method", METHODS)
def test_terminating_chain_values_approach_the_closed_form(method):
    """Deterministic 3-state chain that terminates, gamma 0.9: V = (5.23, 4.7, 3), checked at
    the end of an episode. Each episode's rows fix the values exactly (the alternative too: its
    min-norm Y is unique on a complete terminating segment, 0 at the terminal state); the bridge
    to the next episode carries nothing. (The alternative interpolates Y per window position,
    so right after a bridge the new, not yet constrained copy of s0 has Y = 0 and pulls V(s0)
    down until its episode's rows arrive; main and LSTD do not have that dip.)"""
    c = _run_terminating_chain(method, episodes=30)
    V = c.values(CHAIN)
    assert np.abs(V - CHAIN_V).max() < 1e-3 * CHAIN_V.max()
    assert abs(c.value(TERMINAL)) < 1e-3 * CHAIN_V.max()   # no row bootstraps from it
    # the same chain without the flags (termination and reset as ordinary transitions) is
    # a different, continuing problem: its values are far from the episodic truth
    wrong = _run_terminating_chain(method, episodes=30, flags=False).values(CHAIN)
    assert np.abs(wrong - CHAIN_V).max() > 0.5


@pytest.mark.parametrize("method", ["main", "lstd"])
def test_truncated_cycle_keeps_the_continuing_values(method):
    """A continuing 3-cycle (rewards 1, 2, 3) cut by a time limit every 2..6 steps and reset to
    a random state: truncation bootstraps, the bridge carries nothing, so V stays the
    continuing (I - gamma P)^-1 r (main and LSTD are exact on deterministic chains)."""
    P = np.roll(np.eye(3), 1, axis=1)
    V_true = np.linalg.solve(np.eye(3) - GAMMA * P, np.array(CHAIN_R))
    rng = np.random.default_rng(4)
    c = SlidingWindowCritic(CriticConfig(method=method, window=25, gamma=GAMMA, beta=1.0,
                                         sigma=0.1, epsilon=1e-7), 1)
    i = 0
    c.start(CHAIN[i])
    for _ in range(40):
        for _ in range(int(rng.integers(2, 7))):
            c.push(CHAIN[i], CHAIN_R[i], CHAIN[(i + 1) % 3])
            i = (i + 1) % 3
        i = int(rng.integers(3))
        c.bridge(CHAIN[i])
    assert np.abs(c.values(CHAIN) - V_true).max() < 1e-3 * V_true.max()


# ----------------------------------------------------------------------- persistence
@pytest.mark.parametrize("method", METHODS)
def test_state_dict_keeps_discounts_and_masks_and_old_files_load_as_continuing(method):
    rng = np.random.default_rng(5)
    cfg = CriticConfig(method=method, window=9)
    events = _episodic_events(rng, 120)
    a = SlidingWindowCritic(cfg, 2)
    a.start(rng.random(2))
    last = a.last_state.copy()

    def feed(c, ev, s_prev):
        if ev[0] == "push":
            return c.push(s_prev, ev[1], ev[2], terminated=ev[3]), ev[2]
        c.bridge(ev[1])
        return None, ev[1]

    for ev in events[:60]:
        _, last = feed(a, ev, last)
    assert np.any(a.mask_ == 0.0) or np.any(a.discounts_ == 0.0)
    b = SlidingWindowCritic(cfg, 2)
    b.load_state_dict(a.state_dict())
    s_a = s_b = last
    for ev in events[60:]:
        td_a, s_a = feed(a, ev, s_a)
        td_b, s_b = feed(b, ev, s_b)
        assert td_a == td_b or (td_a is None and td_b is None)
        assert np.array_equal(a.alpha_, b.alpha_)

    # a state file from before the episodic rows (no _g / _m / _nspecial) loads as a window
    # of continuing transitions, even into a critic that held bridges
    plain = SlidingWindowCritic(cfg, 2)
    states = [rng.random(2) for _ in range(30)]
    plain.start(states[0])
    for t in range(20):
        plain.push(states[t], float(t), states[t + 1])
    old = {k: v for k, v in plain.state_dict().items() if k not in ("_g", "_m", "_nspecial")}
    b.load_state_dict(old)
    assert np.all(b.discounts_ == cfg.gamma) and np.all(b.mask_ == 1.0) and b._nspecial == 0
    for t in range(20, 29):
        assert b.push(states[t], float(t), states[t + 1]) == \
            plain.push(states[t], float(t), states[t + 1])
    assert np.array_equal(b.alpha_, plain.alpha_)


# ----------------------------------------------------------------------- the controller
FEATS = RBFConfig(state_dim=1, per_dim=4, width=0.3)


def _controller(method, seed=3, window=6):
    return KernelActorCritic(KernelACConfig(
        critic=CriticConfig(method=method, window=window, gamma=0.9),
        actor=GaussianActorConfig(alpha=0.05, sigma_a=1.0, offset=0.0, low=-5.0, high=5.0,
                                  integer=False),
        features=FEATS, seed=seed))


@pytest.mark.parametrize("method", METHODS)
def test_controller_terminates_and_bridges_from_the_observation_flags(method):
    ctl = _controller(method)
    c = ctl.critic
    a = ctl.act(Observation(state=np.array([0.1]), episode_start=True))
    assert c.n_states == 1 and c.n_transitions == 0     # empty window: a new chain
    info = ctl.observe(1.0, Observation(state=np.array([0.3])))
    ctl.act(Observation(state=np.array([0.3])))
    theta_before = ctl.theta_.copy()
    info = ctl.observe(2.0, Observation(state=np.array([0.6]), terminated=True))
    assert c.discounts_[-1] == 0.0 and c.mask_[-1] == 1.0
    assert info.value == 0.0
    assert abs(info.td_error - (2.0 - ctl.value(np.array([0.3])))) < 1e-12   # no bootstrap
    assert not np.array_equal(ctl.theta_, theta_before)   # the actor learned from it
    theta_before = ctl.theta_.copy()
    a = ctl.act(Observation(state=np.array([0.9]), episode_start=True))
    assert np.array_equal(ctl.theta_, theta_before)       # no actor update at a bridge
    assert c.n_transitions == 3 and c.mask_[-1] == 0.0    # bridged, the window is kept
    assert np.array_equal(c.window_[:, 0], [0.1, 0.3, 0.6, 0.9])
    info = ctl.observe(0.5, Observation(state=np.array([0.8])))
    assert c.n_transitions == 4 and np.array_equal(c.mask_, [1.0, 1.0, 0.0, 1.0])
    assert np.array_equal(c.discounts_, [0.9, 0.0, 0.9, 0.9])
    assert a is not None and info.learning


def test_controller_without_flags_follows_the_continuing_path():
    """Flags left False: no special row ever, the same floats as plain Observations, and (for a
    fixed 60-step run) the values the continuing code gave before the episodic rows existed
    (recorded from that code; regenerate only after a deliberate change of the continuing
    path or of the actor)."""
    golden = {"main": 0.3031145797285053, "alternative": -8.198788417022179,
              "lstd": 1.3153120134583098}
    for method in METHODS:
        sums = []
        for explicit in (False, True):
            ctl = _controller(method, seed=7)
            s = np.array([0.5])
            obs = Observation(state=s)
            total = 0.0
            for t in range(60):
                a = ctl.act(obs)
                s = np.clip(s + 0.1 * np.tanh(a.applied) + 0.01 * np.sin(t), 0.0, 1.0)
                obs = (Observation(state=s.copy(), terminated=False, episode_start=False)
                       if explicit else Observation(state=s.copy()))
                info = ctl.observe(float(-(s[0] - 0.7) ** 2), obs)
                total += info.td_error
            assert ctl.critic._nspecial == 0
            sums.append(total)
        assert sums[0] == sums[1]
        assert abs(sums[0] - golden[method]) < 1e-9 * max(1.0, abs(golden[method])), \
            (method, sums[0])


class _Spy:
    """An inner controller that records what DecisionPeriod forwards."""

    name = "spy"

    def __init__(self):
        self.calls = []

    def act(self, obs):
        self.calls.append(("act", obs))
        from kac_controller.interface import Action
        return Action(applied=np.array([0.0]), sample=np.array([0.0]))

    def observe(self, r, obs):
        self.calls.append(("observe", r, obs))
        from kac_controller.interface import StepInfo
        return StepInfo(learning=True)

    def reset(self, seed=None):
        pass


def test_decision_period_forwards_terminal_and_episode_start_mid_period():
    spy = _Spy()
    dp = DecisionPeriod(spy, period=3)
    o = [Observation(state=np.array([float(i)])) for i in range(10)]
    dp.act(o[0])
    dp.observe(1.0, o[1])
    dp.act(o[1])
    term = Observation(state=np.array([2.0]), terminated=True)
    dp.observe(2.0, term)                        # terminal after 2 of 3 steps: flushed
    assert spy.calls[-1] == ("observe", 3.0, term)
    start = Observation(state=np.array([5.0]), episode_start=True)
    dp.act(start)
    assert spy.calls[-1] == ("act", start)       # a new decision at the episode start
    dp.observe(1.0, o[6])
    dp.act(o[6])                                 # held (mid-period)
    assert spy.calls[-1] == ("act", start)
    start2 = Observation(state=np.array([7.0]), episode_start=True)
    dp.observe(1.0, o[7])                        # 2 of 3 steps, then truncated by the loop
    dp.act(start2)
    assert spy.calls[-1] == ("act", start2)      # the cut period was dropped, not forwarded
    assert sum(1 for call in spy.calls if call[0] == "observe") == 1
    for k in range(3):
        dp.observe(1.0, o[8])
        dp.act(o[8])
    assert spy.calls[-2][0] == "observe" and spy.calls[-2][1] == 3.0   # a full period again


@pytest.mark.parametrize("method", METHODS)
def test_decision_period_with_kernel_ac_bridges_the_inner_window(method):
    ctl = _controller(method)
    dp = DecisionPeriod(ctl, period=2)
    dp.act(Observation(state=np.array([0.1])))
    dp.observe(1.0, Observation(state=np.array([0.2])))
    dp.act(Observation(state=np.array([0.2])))
    dp.observe(1.0, Observation(state=np.array([0.3])))   # one macro transition 0.1 -> 0.3
    dp.act(Observation(state=np.array([0.3])))
    dp.observe(1.0, Observation(state=np.array([0.4]), terminated=True))   # cut at 1 step
    dp.act(Observation(state=np.array([0.8]), episode_start=True))
    c = ctl.critic
    assert np.array_equal(c.window_[:, 0], [0.1, 0.3, 0.4, 0.8])
    assert np.array_equal(c.discounts_, [0.9, 0.0, 0.9])
    assert np.array_equal(c.mask_, [1.0, 1.0, 0.0])
