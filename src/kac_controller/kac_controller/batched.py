"""B kernel actor-critics stepped together: the per-trial learner of kernel_ac.py with a Gibbs
actor, its arrays stacked along a leading trial axis so that one numpy call serves every
trial. Beyond the paper: it changes how fast independent trials run, not what they compute.

Each trial b is the controller ``KernelActorCritic`` would be with the same configuration and
its own seed: its own window, critic fit and theta, and its own RNG (PCG64 seeded with the
trial's seed, one uniform per action, drawn in the same order). The trials share only their
schedule (every trial admits every transition, so the window's slot and row rings, Eq. 24,
advance in step for all of them) and their configuration.

Per step (critic.py's notation; slot order):

* act, all trials at once: phi(s) (RBF features), pi = softmax(theta phi / T), a = inverse
  CDF of one uniform per trial;
* critic (Eq. 24): kernel column b = k(X, s'), the new state enters slot o, the transition row q;
  - main (Eq. 27), stacked over the trials: U = H K and G = U^T D^2 U updated by the oldest
    row's removal, the beta^2 ageing (a lazy scale per trial), the newest row's addition and the
    replaced slot's row/column; A = (eps I + G)^-1 U^T D^2 R by each trial's Cholesky
    factorisation (LAPACK potrf / potrs, as critic.py; a loop over the trials);
  - alternative (Eq. 29): (K + cI)^-1 by the regularised recursion of Eqs. 33-38 (removal of
    the oldest state, Eqs. 33-35; addition of the newest, Eqs. 36-38), Y = (DH)^+ D R (Eq. 32),
    A = (K + cI)^-1 Y, with the residual check of critic.SlidingWindowCritic._alpha_accurate
    and its direct recovery. The recursion amplifies rounding by up to 1/c (a window with
    repeated states makes K + cI nearly singular): stacked numpy products, whose rounding
    differs from BLAS's by an ulp, drifted from the reference by up to 1e-7 in the values over
    20,000 crawler steps. So it runs trial by trial on the stacked arrays with critic.py's
    BLAS calls in critic.py's order, and is equal to it bit for bit;
* TD error (Eq. 44, in-window fit) and the actor step theta += alpha TD grad log pi (Eq. 43),
  all trials at once.

Rebuilds (``rebuild_every``), breakdowns and drift recoveries of the recursion run per trial,
with the per-trial code's formulas. Main's arithmetic is the per-trial critic's up to the order
of floating-point operations (numpy products instead of BLAS ger and dot): its values and TD
errors agree within 5e-12 over 20,000 crawler steps. The actor's products differ from
kernel_ac.py's in rounding only, which moves no sampled action unless a uniform falls within
that rounding of a CDF step (tests/core/test_batched.py and tests/crawler_experiment/test_batched_trials.py
check actions, values and TD errors against KernelActorCritic).

Supported: continuing tasks (no terminal transitions, no bridges), ``critic.method`` main
(``solver`` direct) or alternative, ``fill`` grow, ``td_error`` in_window, ``skip_repeats``
off, a Gibbs actor on RBF features. Anything else is refused (:func:`check_supported`).
"""
from __future__ import annotations

from typing import Sequence

import numpy as np
from scipy.linalg import cho_factor, cho_solve, get_blas_funcs, get_lapack_funcs

from .actors import GibbsActor
from .critic import (INVERSE_TOL, bellman_matrix, discount_weights,
                     min_norm_bellman_solution)
from .kernels import gaussian_kernel_matrix

_potrf, _potrs = get_lapack_funcs(("potrf", "potrs"), (np.zeros((1, 1)),))
_ger = get_blas_funcs("ger", (np.zeros((1, 1)),))


def check_supported(controller) -> None:
    """ValueError unless ``controller`` (a KernelActorCritic) is a configuration this module
    runs (module docstring)."""
    cfg = controller.config.critic
    why = []
    if cfg.method not in ("main", "alternative"):
        why.append(f"critic.method {cfg.method!r}")
    if cfg.method == "main" and cfg.solver != "direct":
        why.append(f"critic.solver {cfg.solver!r}")
    if cfg.fill != "grow":
        why.append(f"critic.fill {cfg.fill!r}")
    if cfg.td_error != "in_window":
        why.append(f"critic.td_error {cfg.td_error!r}")
    if cfg.skip_repeats:
        why.append("critic.skip_repeats")
    if not isinstance(controller.actor, GibbsActor):
        why.append(f"actor {type(controller.actor).__name__}")
    feats = controller.features
    if not all(hasattr(feats, k) for k in ("_cs", "_hc", "_k", "n_rbf", "bias", "normalize")):
        why.append(f"features {type(feats).__name__}")
    if why:
        raise ValueError("batched kernel AC: not supported: " + ", ".join(why))


class BatchedKernelAC:
    """B kernel actor-critics of one configuration, one per seed (module docstring).

    Built from B freshly reset ``KernelActorCritic`` objects (the per-trial controllers, whose
    configuration, features and seeds it takes; they are not stepped)::

        batch = BatchedKernelAC(controllers, seeds)
        a = batch.act(s0)                  # (B,) action indices; starts every chain at s0
        td, v = batch.observe(r, s1)       # (B,) TD errors (Eq. 44) and V(s1)
        a = batch.act(s1)
    """

    def __init__(self, controllers: Sequence, seeds: Sequence[int]):
        if len(controllers) != len(seeds) or not controllers:
            raise ValueError("BatchedKernelAC: one controller per seed, at least one")
        c0 = controllers[0]
        for c in controllers:
            check_supported(c)
            if c.config.critic != c0.config.critic or c.config.actor != c0.config.actor:
                raise ValueError("BatchedKernelAC: every controller needs the same configuration")
        self.B = B = len(controllers)
        cfg = c0.config.critic
        self.method = cfg.method
        self._alt = cfg.method == "alternative"
        self.N = N = int(cfg.window)
        self.S = N + 1
        self.d = d = int(c0.state_dim)
        self.gamma = float(cfg.gamma)
        self.beta = float(cfg.beta)
        self.beta2 = self.beta * self.beta
        self.sigma = float(cfg.sigma)
        self._inv2s2 = 0.5 / (cfg.sigma * cfg.sigma)
        self._two_inv2s2 = 2.0 * self._inv2s2
        self._eps = float(cfg.epsilon)
        self._c = float(cfg.inverse_reg)
        self._one_plus_c = 1.0 + self._c
        self._half_c = 0.5 * self._c
        self._rebuild_every = int(cfg.rebuild_every)
        self._scale = self.beta != 1.0
        k = np.arange(2 * N)
        self._W2 = self.beta2 ** ((N - 1 - k) % N).astype(float)
        self._w_oldest = self.beta2 ** (N - 1)
        if self._alt:
            P = np.linalg.pinv(discount_weights(N, self.beta)[:, None]
                               * bellman_matrix(N, self.gamma))
            P = P * discount_weights(N, self.beta)[None, :]       # (DH)^+ D  (= H^+)
            self._P2 = np.ascontiguousarray(np.vstack([P, P]))
        # actor (Gibbs on RBF features)
        feats = c0.features
        self._cs, self._hc, self._fk = feats._cs, feats._hc, float(feats._k)
        self._bias, self._normalize = bool(feats.bias), bool(feats.normalize)
        self.n_features = int(feats.n_features)
        actor = c0.actor
        self.actions = actor.actions
        self.n_actions = int(actor.n_actions)
        self._alpha = float(actor.config.alpha)
        self._T = float(actor.config.temperature)
        self.theta = np.stack([np.array(c.actor.theta_, dtype=float) for c in controllers])
        self.rngs = [np.random.Generator(np.random.PCG64(int(s))) for s in seeds]
        self._phi = np.zeros((B, self.n_features))
        self._pi = np.zeros((B, self.n_actions))
        self._a = np.zeros(B, dtype=np.intp)
        self._s = np.zeros((B, d))
        self._ar = np.arange(B)
        self._alloc()

    # ------------------------------------------------------------------ storage
    def _alloc(self) -> None:
        B, N, S, d = self.B, self.N, self.S, self.d
        self.X = np.zeros((B, S, d))
        self._Xs = np.zeros((B, S, d))
        self._hx = np.zeros((B, S))
        self.K = np.zeros((B, S, S))
        self.A = np.zeros((B, S))
        self._R2 = np.zeros((B, 2 * N))
        self._b = np.zeros((B, S + 1))      # kernel column; b[:, S] = 0 is the 'empty' index
        self._from = np.full(N, S, dtype=np.intp)
        self._to = np.full(N, S, dtype=np.intp)
        if self._alt:
            self.Kinv = np.zeros((B, S, S))
        else:
            self._Ut = np.zeros((B, S, N))
            self._G = np.zeros((B, S, S))
            self._work = np.zeros((B, S, S))
        self._gscale = np.ones(B)
        self._slides = np.zeros(B, dtype=np.int64)
        self.n_states = 0
        self.n_transitions = 0
        self._j = 0
        self.recoveries_ = np.zeros(B, dtype=np.int64)
        self.drift_recoveries_ = np.zeros(B, dtype=np.int64)
        self.solve_failed_ = np.zeros(B, dtype=bool)
        self.last_value_ = np.full(B, np.nan)
        self.last_td_ = np.full(B, np.nan)

    def _start(self, s0: np.ndarray) -> None:
        """Every trial begins a chain at its s0 (KernelActorCritic.act on an empty window)."""
        self._alloc()
        self.X[:, 0] = s0
        self._Xs[:, 0] = s0 * self._two_inv2s2
        self._hx[:, 0] = self._inv2s2 * np.einsum("bi,bi->b", s0, s0)
        self.K[:, 0, 0] = 1.0
        if self._alt:
            self.Kinv[:, 0, 0] = 1.0 / self._one_plus_c
        self.n_states = 1
        self._j = 1

    def _time_slots(self) -> np.ndarray:
        return np.arange(self._j - self.n_states, self._j) % self.S

    def window(self, b: int) -> np.ndarray:
        """Trial b's window states, oldest first (copy; KernelActorCritic.window_)."""
        return self.X[b, self._time_slots()].copy()

    # ------------------------------------------------------------------ actor
    def act(self, s: np.ndarray) -> np.ndarray:
        """Each trial's action index for its state s[b] (Gibbs policy, one uniform per trial
        from its RNG); the first call starts every trial's window at s."""
        s = np.array(s, dtype=float).reshape(self.B, self.d)
        n_rbf = self._cs.shape[0]
        phi = self._phi
        rbf = s @ self._cs.T
        rbf += self._hc
        rbf -= (self._fk * np.einsum("bi,bi->b", s, s))[:, None]
        np.exp(rbf, out=rbf)
        if self._normalize:
            tot = rbf.sum(axis=1)
            pos = tot > 0
            rbf[pos] /= tot[pos, None]
        phi[:, :n_rbf] = rbf
        if self._bias:
            phi[:, n_rbf] = 1.0
        z = np.einsum("baf,bf->ba", self.theta, phi)
        if self._T != 1.0:
            z /= self._T
        z -= z.max(axis=1, keepdims=True)
        np.exp(z, out=z)
        z /= z.sum(axis=1, keepdims=True)
        self._pi = z
        u = np.array([g.random() for g in self.rngs])
        cdf = np.cumsum(z, axis=1)
        a = np.minimum((cdf <= u[:, None]).sum(axis=1), self.n_actions - 1)
        self._a = a
        self._s = s
        if self.n_states == 0:
            self._start(s)
        return a

    def _actor_step(self, td: np.ndarray) -> None:
        """Eq. 43 with the Gibbs score (1[a = b] - pi(b|s)) phi(s) / T, at theta_t."""
        g = -self._pi
        g[self._ar, self._a] += 1.0
        if self._T != 1.0:
            g /= self._T
        score = g[:, :, None] * self._phi[:, None, :]
        step = self._alpha * np.where(td == td, td, 0.0)
        score *= step[:, None, None]
        self.theta += score

    # ------------------------------------------------------------------ critic
    def observe(self, r: np.ndarray, s_next: np.ndarray):
        """Admit every trial's transition (s_t, r[b], s_next[b]) (Eq. 24), refit (Eq. 27 or
        29), return (TD errors (Eq. 44), V(s_next)), then the actor step (Eq. 43)."""
        r = np.asarray(r, dtype=float).reshape(self.B)
        s_next = np.array(s_next, dtype=float).reshape(self.B, self.d)
        S, N, j = self.S, self.N, self._j
        p = (j - 1) % S
        o = j % S
        q = (j - 1) % N
        full_states = self.n_states == S
        self.solve_failed_[:] = False
        A_prev = self.A
        if self._alt:
            hs = self._kernel_column_each(s_next, full_states)
            self._push_alternative(s_next, hs, r, o, q, full_states)
            A, K = self.A, self.K
            v_next = np.empty(self.B)
            td = np.empty(self.B)
            for b in range(self.B):         # critic.push's TD error (Eq. 44), trial by trial
                v_next[b] = float(K[b, o].dot(A[b]))
                td[b] = r[b] + self.gamma * v_next[b] - float(K[b, p].dot(A[b]))
        else:
            hs = self._kernel_column_stacked(s_next, full_states)
            self._push_main(s_next, hs, r, o, q, p, full_states)
            A, K = self.A, self.K
            v_next = np.einsum("bs,bs->b", K[:, o], A)
            td = r + self.gamma * v_next - np.einsum("bs,bs->b", K[:, p], A)
        bad = ~(np.isfinite(td) & (np.abs(td) < 1e300))
        if bad.any():       # non-finite: keep the last good fit (critic.push)
            # (a trial whose solve failed kept A_prev as its fit: it falls back to 0)
            prev = np.where(self.solve_failed_[:, None], 0.0, A_prev)
            self.solve_failed_ |= bad
            self.A = A = np.where(bad[:, None], prev, A)
            v_next = np.einsum("bs,bs->b", K[:, o], A)
            td = np.where(bad, r + self.gamma * v_next - np.einsum("bs,bs->b", K[:, p], A), td)
        self.last_td_, self.last_value_ = td, v_next
        self._actor_step(td)
        return td, v_next

    def _kernel_column_stacked(self, s_next, full_states) -> np.ndarray:
        """b = k(slot states, s') for every trial at once (critic._kernel_column; slot o still
        holds the oldest state); returns |s'|^2 / (2 sigma^2) per trial."""
        bs = self._b[:, :self.S]
        np.einsum("bsi,bi->bs", self._Xs, s_next, out=bs)
        bs -= self._hx
        hs = self._inv2s2 * np.einsum("bi,bi->b", s_next, s_next)
        bs -= hs[:, None]
        np.exp(bs, out=bs)
        if not full_states:
            bs[:, self.n_states:] = 0.0
        return hs

    def _kernel_column_each(self, s_next, full_states) -> np.ndarray:
        """The same, trial by trial with critic._kernel_column's calls (bit for bit)."""
        hs = np.empty(self.B)
        S = self.S
        for b in range(self.B):
            bs = self._b[b, :S]
            self._Xs[b].dot(s_next[b], out=bs)
            bs -= self._hx[b]
            hs[b] = h = self._inv2s2 * float(s_next[b].dot(s_next[b]))
            bs -= h
            np.exp(bs, out=bs)
            if not full_states:
                bs[self.n_states:] = 0.0
        return hs

    def _admit_common(self, s_next, hs, r, o, q, full_states) -> None:
        b = self._b[:, :self.S]
        self.X[:, o] = s_next
        self._Xs[:, o] = s_next * self._two_inv2s2
        self._hx[:, o] = hs
        b[:, o] = 1.0
        self.K[:, o, :] = b
        self.K[:, :, o] = b
        self._R2[:, q] = r
        self._R2[:, q + self.N] = r
        if not full_states:
            self.n_states += 1
        if self.n_transitions < self.N:
            self.n_transitions += 1
        self._j += 1
        self._slides += 1

    def _row_weights(self) -> np.ndarray:
        s0 = (self.N - 1 - (self._j - 2)) % self.N
        return self._W2[s0: s0 + self.N]

    def _push_main(self, s_next, hs, r, o, q, p, full_states) -> None:
        gamma, Ut, G = self.gamma, self._Ut, self._G
        sc_old = self._gscale
        sc = sc_old * self.beta2 if self._scale else sc_old
        tiny = sc < 1e-150
        remove = self.n_transitions == self.N
        u = Ut[:, :, q].copy() if remove else None
        if remove and tiny.any():   # a new scale frame: the removal first, then the rescale
            G += (u * (-self._w_oldest / sc_old)[:, None])[:, :, None] * u[:, None, :]
            remove = False
        if tiny.any():
            G[tiny] *= sc[tiny, None, None]
            sc[tiny] = 1.0
        self._gscale = sc
        inv = 1.0 / sc
        self._admit_common(s_next, hs, r, o, q, full_states)
        b, K = self._b, self.K
        fr, to = self._from, self._to
        fr[q] = self.S
        to[q] = self.S
        urow = b[:, to] * -gamma
        urow += b[:, fr]
        Ut[:, o, :] = urow
        unew = K[:, o] * -gamma
        unew += K[:, p]
        Ut[:, :, q] = unew
        fr[q] = p
        to[q] = o
        w = self._row_weights()
        wu = Ut[:, o, :] * w            # row o of U^T, its entry q the new transition's
        # G += -beta^(2(N-1)) u u^T (the oldest row, before ageing) + unew unew^T, scaled frame
        if remove:
            V = np.stack([u, unew], axis=2)
            Vc = V * np.stack([-self._w_oldest / sc_old, inv], axis=1)[:, None, :]
            G += np.matmul(Vc, V.transpose(0, 2, 1))
        else:
            G += (unew * inv[:, None])[:, :, None] * unew[:, None, :]
        col = np.matmul(Ut, wu[:, :, None])[:, :, 0]
        col *= inv[:, None]
        G[:, o, :] = col
        G[:, :, o] = col
        if self._rebuild_every:
            for bb in np.flatnonzero(self._slides >= self._rebuild_every):
                self._rebuild(bb)
            sc = self._gscale
        wr = self._R2[:, :self.N] * w
        wr *= (1.0 / sc)[:, None]
        rhs = np.matmul(Ut, wr[:, :, None])[:, :, 0]
        # (sc G + eps I) A = rhs per trial: Cholesky (LAPACK potrf / potrs, as critic.py)
        M = self._work
        np.copyto(M, G)
        M.reshape(self.B, -1)[:, :: self.S + 1] += (self._eps / sc)[:, None]
        A = np.empty_like(self.A)
        for bb in range(self.B):
            c, info = _potrf(M[bb].T, lower=1, overwrite_a=1, clean=0)
            if info == 0:
                x, info = _potrs(c, rhs[bb], lower=1)
            if info != 0:
                self.solve_failed_[bb] = True   # the trial keeps its last fit
                x = self.A[bb]
            A[bb] = x
        self.A = A

    def _push_alternative(self, s_next, hs, r, o, q, full_states) -> None:
        # The recursion runs trial by trial with critic.py's BLAS calls: its rounding is
        # amplified up to 1/c (a window with repeated states makes K + cI nearly singular), so
        # only the same operations in the same order keep the trials equal to the reference.
        S, B = self.S, self.B
        breakdown = np.zeros(B, dtype=bool)
        f = np.empty(S)
        for b in range(B):
            Kinv = self.Kinv[b]
            bs = self._b[b, :S]
            if full_states:
                # Eqs. 33-35: remove the oldest state (slot o): B^-1 = F - f f^T / e
                np.copyto(f, Kinv[o])
                _ger(-1.0 / f[o], f, f, a=Kinv.T, overwrite_a=1)
            # Eqs. 36-38 (regularised): q = B^-1 k, g = 1 / (1 + c - k^T q)
            bs[o] = 0.0
            qv = Kinv.dot(bs)
            denom = self._one_plus_c - float(bs.dot(qv))
            if not denom >= self._half_c:        # lost accuracy: recomputed directly below
                breakdown[b] = True
                continue
            g = 1.0 / denom
            _ger(g, qv, qv, a=Kinv.T, overwrite_a=1)
            np.multiply(qv, -g, out=Kinv[o])
            Kinv[:, o] = Kinv[o]
            Kinv[o, o] = g
        self._admit_common(s_next, hs, r, o, q, full_states)
        due = breakdown | (self._slides >= self._rebuild_every if self._rebuild_every
                           else np.zeros(B, dtype=bool))
        for b in np.flatnonzero(due):
            self._rebuild(b)
        self.recoveries_ += breakdown
        # Y = (DH)^+ D R (Eq. 32) in slot order, then A = (K + cI)^-1 Y (Eq. 29)
        n = self.n_transitions
        Y = np.zeros((B, S))
        if n == self.N:
            j0 = self._j % S
            s0 = (self._j - 1 - self.N) % self.N
            P = self._P2[S - j0: 2 * S - j0]
            for b in range(B):
                P.dot(self._R2[b, s0: s0 + self.N], out=Y[b])
        else:
            for b in range(B):
                Y[b, : n + 1] = min_norm_bellman_solution(self._R2[b, :n], self.gamma)
        A = np.empty((B, S))
        res = np.empty(S)
        bound = 0.5 * INVERSE_TOL
        for b in range(B):
            self.Kinv[b].dot(Y[b], out=A[b])
            # critic._alpha_accurate: ||(K + cI) A - Y|| <= INVERSE_TOL ||Y|| / 2
            self.K[b].dot(A[b], out=res)
            res += self._c * A[b]
            res -= Y[b]
            if float(res.dot(res)) <= bound * bound * float(Y[b].dot(Y[b])):
                continue
            # the recursion has drifted: recompute the inverse directly and solve again
            self._rebuild(b)
            self.recoveries_[b] += 1
            self.drift_recoveries_[b] += 1
            sl = self._time_slots()
            A[b] = 0.0
            A[b, sl] = cho_solve(cho_factor(self.K[b][np.ix_(sl, sl)]
                                            + self._c * np.eye(len(sl))), Y[b, sl])
            self.K[b].dot(A[b], out=res)
            res += self._c * A[b]
            res -= Y[b]
            if float(res.dot(res)) > bound * bound * float(Y[b].dot(Y[b])):
                self.solve_failed_[b] = True
        self.A = A

    def _rebuild(self, b: int) -> None:
        """Trial b's K, U, G or (K + cI)^-1 recomputed from its stored states
        (critic.SlidingWindowCritic.rebuild)."""
        self._slides[b] = 0
        S = self.S
        sl = self._time_slots()
        K = np.zeros((S, S))
        K[np.ix_(sl, sl)] = gaussian_kernel_matrix(self.X[b, sl], sigma=self.sigma)
        self.K[b] = K
        if self._alt:
            Kinv = np.zeros((S, S))
            Kinv[np.ix_(sl, sl)] = np.linalg.inv(K[np.ix_(sl, sl)] + self._c * np.eye(len(sl)))
            self.Kinv[b] = 0.5 * (Kinv + Kinv.T)
            return
        Kz = np.vstack([K, np.zeros((1, S))])
        U = Kz[self._from] - self.gamma * Kz[self._to]
        self._Ut[b] = U.T
        w = self._row_weights()
        self._gscale[b] = 1.0
        G = U.T @ (w[:, None] * U)
        self._G[b] = 0.5 * (G + G.T)
