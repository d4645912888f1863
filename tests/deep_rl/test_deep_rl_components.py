"""Building blocks against independent truth: finite differences, hand-computed Adam, Huber
formula, ring-buffer order."""
import math

import numpy as np
import pytest

from kac_controller.deep_rl import MLP, Adam, ReplayBuffer, huber


def _loss(net, x, c):
    return float(np.sum(c * net.forward(x)))


@pytest.mark.parametrize("activation", ["relu", "tanh"])
@pytest.mark.parametrize("sizes", [(3, 5, 4), (2, 7, 6, 3), (4, 1)])
def test_mlp_backprop_matches_central_differences(activation, sizes):
    rng = np.random.default_rng(0)
    net = MLP(sizes, activation, rng)
    net.params += 0.1 * rng.standard_normal(net.n_params)   # non-zero biases too
    x = rng.standard_normal((6, sizes[0]))
    c = rng.standard_normal((6, sizes[-1]))                  # loss = sum(c * out)
    _, cache = net.forward(x, keep=True)
    g = net.backward(cache, c).copy()
    h = 1e-6
    fd = np.empty(net.n_params)
    for i in range(net.n_params):
        old = net.params[i]
        net.params[i] = old + h
        lp = _loss(net, x, c)
        net.params[i] = old - h
        lm = _loss(net, x, c)
        net.params[i] = old
        fd[i] = (lp - lm) / (2 * h)
    np.testing.assert_allclose(g, fd, rtol=1e-5, atol=1e-7)


def test_mlp_forward_matches_explicit_formula_and_views_share_storage():
    rng = np.random.default_rng(1)
    net = MLP((3, 4, 2), "tanh", rng)
    net.params += 0.2 * rng.standard_normal(net.n_params)
    x = rng.standard_normal((5, 3))
    W1, b1, W2, b2 = net.W[0], net.b[0], net.W[1], net.b[1]
    expect = np.tanh(x @ W1 + b1) @ W2 + b2
    np.testing.assert_allclose(net.forward(x), expect, rtol=1e-12)
    assert np.shares_memory(net.W[1], net.params)
    assert net.n_params == 3 * 4 + 4 + 4 * 2 + 2


def test_mlp_init_scales_and_seed():
    a = MLP((50, 400, 400, 3), "relu", np.random.default_rng(5))
    b = MLP((50, 400, 400, 3), "relu", np.random.default_rng(5))
    np.testing.assert_array_equal(a.params, b.params)
    assert abs(a.W[0].std() - math.sqrt(2 / 50)) < 0.05 * math.sqrt(2 / 50)      # He
    assert abs(a.W[1].std() - math.sqrt(2 / 400)) < 0.05 * math.sqrt(2 / 400)
    t = MLP((50, 400, 3), "tanh", np.random.default_rng(5))
    lim = math.sqrt(6 / 450)                                                      # Glorot
    assert t.W[0].max() <= lim and t.W[0].min() >= -lim
    assert abs(t.W[0].std() - lim / math.sqrt(3)) < 0.05 * lim
    assert np.all(a.b[0] == 0)


def test_adam_two_steps_match_hand_computation():
    lr, b1, b2, eps = 0.1, 0.9, 0.999, 1e-8
    opt = Adam(2, lr, b1, b2, eps)
    p = np.array([1.0, -1.0])
    g1 = np.array([0.5, -2.0])
    opt.step(p, g1)
    # step 1: m = 0.1 g, v = 0.001 g^2, mhat = g, vhat = g^2 -> p -= lr * g / (|g| + eps)
    p1 = np.array([1.0 - lr * 0.5 / (0.5 + eps), -1.0 - lr * (-2.0) / (2.0 + eps)])
    np.testing.assert_allclose(p, p1, rtol=1e-14)
    g2 = np.array([-1.0, 3.0])
    opt.step(p, g2)
    m = np.array([0.9 * 0.05 + 0.1 * -1.0, 0.9 * -0.2 + 0.1 * 3.0])              # [-0.055, 0.12]
    v = np.array([0.999 * 0.00025 + 0.001 * 1.0, 0.999 * 0.004 + 0.001 * 9.0])   # [0.00124975, 0.012996]
    mhat = m / (1 - 0.9 ** 2)
    vhat = v / (1 - 0.999 ** 2)
    np.testing.assert_allclose(p, p1 - lr * mhat / (np.sqrt(vhat) + eps), rtol=1e-13)
    np.testing.assert_allclose(opt.m, [-0.055, 0.12], rtol=1e-13)
    np.testing.assert_allclose(opt.v, [0.00124975, 0.012996], rtol=1e-13)
    assert opt.t == 2


def test_adam_minimises_a_quadratic():
    opt = Adam(3, lr=0.05)
    p = np.array([3.0, -2.0, 0.5])
    target = np.array([1.0, 2.0, -1.0])
    for _ in range(2000):
        opt.step(p, 2 * (p - target))
    np.testing.assert_allclose(p, target, atol=1e-3)


def test_huber_value_and_gradient():
    delta = 1.5
    x = np.array([-4.0, -1.5, -0.3, 0.0, 0.7, 1.5, 2.2])
    loss, grad = huber(x, delta)
    expect = [delta * (4.0 - delta / 2), 0.5 * 1.5 ** 2, 0.5 * 0.09, 0.0, 0.5 * 0.49,
              0.5 * 1.5 ** 2, delta * (2.2 - delta / 2)]
    np.testing.assert_allclose(loss, expect, rtol=1e-14)
    h = 1e-6
    xs = np.array([-4.0, -0.3, 0.7, 2.2, 1.2])   # away from the kinks at +-delta
    fd = (huber(xs + h, delta)[0] - huber(xs - h, delta)[0]) / (2 * h)
    np.testing.assert_allclose(huber(xs, delta)[1], fd, rtol=1e-6)
    np.testing.assert_allclose(grad, np.clip(x, -delta, delta))


def test_replay_ring_buffer_overwrites_oldest_first():
    buf = ReplayBuffer(4, 2)
    for i in range(6):
        buf.add([i, -i], i % 3, float(i), [i + 1, -i - 1], 0.0 if i == 5 else 0.9)
    assert len(buf) == 4 and buf.pos == 2
    # slots: 0 <- 4, 1 <- 5, 2 <- 2, 3 <- 3
    np.testing.assert_array_equal(buf.r, [4.0, 5.0, 2.0, 3.0])
    order = buf.ordered_indices()
    np.testing.assert_array_equal(buf.r[order], [2.0, 3.0, 4.0, 5.0])
    np.testing.assert_array_equal(buf.s[order][:, 0], [2, 3, 4, 5])
    np.testing.assert_array_equal(buf.s2[order][:, 1], [-3, -4, -5, -6])
    np.testing.assert_array_equal(buf.a[order], [2, 0, 1, 2])
    np.testing.assert_array_equal(buf.disc[order], [0.9, 0.9, 0.9, 0.0])
    buf.add([9, 9], 0, 9.0, [9, 9], 0.9)
    np.testing.assert_array_equal(buf.r[buf.ordered_indices()], [3.0, 4.0, 5.0, 9.0])


def test_replay_samples_only_stored_transitions():
    buf = ReplayBuffer(100, 1)
    for i in range(7):
        buf.add([i], 0, float(i), [i], 0.9)
    rng = np.random.default_rng(0)
    s, a, r, s2, d = buf.sample(rng, 1000)
    assert set(r.tolist()) == set(float(i) for i in range(7))
    np.testing.assert_array_equal(s[:, 0], r)
    with pytest.raises(ValueError):
        ReplayBuffer(10, 1).sample(rng, 2)
