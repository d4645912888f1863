"""Sliding-window kernel critic of the paper (section 2, Eqs. 12-38), plus a windowed kernel
LSTD option.

Notation (paper): at step t the window holds the N + 1 states s_{t-N+1} .. s_{t+1} and the N
rewards r_{t-N+1} .. r_t of the N most recent transitions (s_i, r_i, s_{i+1}); so the transition
of step t is already in the window when the TD error of Eq. 44 is computed (``td_error =
'in_window'``, the paper's indexing; ``'pre_update'`` uses the critic fitted before admitting it).

    D = diag(beta^(N-1), ..., beta^0)                         (Eq. 17, N x N)
    H = [[1, -gamma, 0, ...], ..., [..., 0, 1, -gamma]]       (Eq. 18, N x (N+1))
    K_t = [k(s_i, s_j)]                                       (Eq. 23, (N+1) x (N+1))
    V(s) = sum_i alpha_i k(s_i, s)                            (Eqs. 25/28)

Three solutions for A_t = [alpha_{t-N+1} .. alpha_{t+1}]:

* ``main``        (Eq. 27)  A = (eps I + K H^T D^2 H K)^{-1} K H^T D^2 R, i.e. the minimiser of
  ||D (R - H K A)||^2 + eps ||A||^2 (Eq. 16 with a ridge; a Bellman-residual fit).
* ``alternative`` (Eq. 29)  A = (K + c I)^{-1} (DH)^+ D R, with (K + c I)^{-1} maintained
  recursively (Eqs. 33-38 in the regularised sliding-window form of Van Vaerenbergh et al.
  2006; c -> 0 is the paper's form, which breaks down on repeated states) and the constant
  (DH)^+ D (= H^+, beta drops out) precomputed. The rounding error of the recursion grows like
  1/c, so every step checks the residual of (K + cI) A = Y (O(N^2)); when it bounds the window's
  values to worse than INVERSE_TOL the inverse is recomputed directly (``recoveries_``,
  ``drift_recoveries_``), which makes every c > 0 usable (small c costs O(N^3) steps).
* ``lstd``        (beyond the paper)  A = (Phi^T D^2 H K + eps I)^{-1} Phi^T D^2 R with
  Phi = the first N rows of K: the windowed kernel LSTD fixed point.

Implementation (all O(N^2) per step except the main/LSTD factorisation, O(N^3/3) / O(2N^3/3)):
the states live in a ring of N + 1 *slots* (state number j in slot j mod (N+1)) and the
transitions in a ring of N *rows*; K is stored in slot order, which is the Eq. 24 update (drop
the oldest row/column, add the new one) up to a fixed symmetric permutation. The matrices
U = H K (rows u_i = k(s_i, .) - gamma k(s_{i+1}, .)), G = (HK)^T D^2 (HK) (main) and
L = Phi^T D^2 (HK) (LSTD) are updated incrementally: rank-one removal of the oldest transition,
scaling by beta^2, rank-one addition of the newest, and recomputation of the row/column of the
replaced slot. They are recomputed from the stored states every ``rebuild_every`` slides.
The main critic's Eq. 27 solve is by default that Cholesky factorisation (``solver =
'direct'``); ``solver = 'incremental'`` solves it in O(N^2) per step by conjugate gradients
preconditioned by the last factor plus a Woodbury record of the low-rank changes since, with
an error bound checked at every step (see ``_solve_incremental``).

Window filling (t < N): with ``fill = 'grow'`` the critic solves the same problems on the n < N
transitions it has (D = diag(beta^(n-1)..beta^0), H n x (n+1)); empty slots get alpha = 0.
With ``fill = 'wait'`` it does not solve until the window is full (V = 0, ``ready`` False).

Episodic tasks (beyond the paper, whose tasks are continuing; docs/learning_core.md section 1,
"Episodic tasks"): each transition row i carries a discount g_i and a mask m_i, H generalises to
rows e_i - g_i e_{i+1} and every fit weights the rows by D M, M = diag(m):

* ``push(s, r, s_next, terminated=True)``: a transition into a terminal state has g_i = 0 (no
  bootstrap: its Bellman row is k(s_i, .) and its TD error r - V(s_i));
* ``bridge(s_new)``: an episode boundary (after termination or truncation). The ring of N + 1
  consecutive state slots continues with s_new; the row between the last state and s_new is a
  zero-weight link (m_i = 0, reward 0) that contributes nothing to any fit. The window is not
  emptied, so learning carries across environment episodes.

    main         A = (eps I + K H^T D^2 M H K)^{-1} K H^T D^2 M R               (Eq. 27)
    alternative  A = (K + c I)^{-1} (D M H)^+ D M R                        (Eqs. 29, 32)
    lstd         A = (Phi^T D^2 M H K + eps I)^{-1} Phi^T D^2 M R

For main and LSTD a masked row is stored as a zero row of U = H K (and of Phi), so the
incremental G / L updates skip it for free, and a terminal row is u_i = k(s_i, .). For the
alternative, (D M H)^+ D M R is the minimum-norm solution of the unmasked rows of H Y = R (D
drops out again), an O(N) tridiagonal solve (:func:`masked_bellman_solution`) used while a
masked or g_i = 0 row is in the window; otherwise the precomputed (DH)^+ D is used as before.
With no terminal transition or bridge in the window every method runs exactly the arithmetic of
the continuing case (bit for bit the same floats).
"""
from __future__ import annotations

from time import perf_counter
from typing import Dict

import numpy as np
from scipy.linalg import cho_factor, cho_solve, get_blas_funcs, get_lapack_funcs, solveh_banded

from .config import CriticConfig
from .kernels import gaussian_kernel_matrix

_f64 = np.zeros((1, 1))
_ger = get_blas_funcs("ger", (_f64,))
_trsv, _trsm, _gemv, _symv, _axpy = get_blas_funcs(("trsv", "trsm", "gemv", "symv", "axpy"),
                                                  (_f64,))
_potrf, _potrs = get_lapack_funcs(("potrf", "potrs"), (_f64,))
_getrf, _getrs = get_lapack_funcs(("getrf", "getrs"), (_f64,))
_ptsv, = get_lapack_funcs(("ptsv",), (_f64,))


def bellman_matrix(n: int, gamma: float) -> np.ndarray:
    """H of Eq. 18 (n x (n+1)): row i is e_i - gamma e_{i+1}."""
    H = np.zeros((n, n + 1))
    idx = np.arange(n)
    H[idx, idx] = 1.0
    H[idx, idx + 1] = -gamma
    return H


def discount_weights(n: int, beta: float) -> np.ndarray:
    """Diagonal of D (Eq. 17): beta^(n-1), ..., beta^0 (oldest first)."""
    return beta ** np.arange(n - 1, -1, -1, dtype=float)


def min_norm_bellman_solution(R: np.ndarray, gamma: float) -> np.ndarray:
    """Y = H^+ R = (DH)^+ D R for H of Eq. 18 sized by len(R), in O(n):
    Y = H^T z with (H H^T) z = R, H H^T tridiagonal (1 + gamma^2 on, -gamma off the diagonal).
    """
    n = len(R)
    R = np.asarray(R, float)
    if n == 1:
        z = R / (1.0 + gamma * gamma)
        return np.array([z[0], -gamma * z[0]])
    ab = np.empty((2, n))
    ab[0, 0] = 0.0
    ab[0, 1:] = -gamma
    ab[1, :] = 1.0 + gamma * gamma
    z = solveh_banded(ab, R)
    Y = np.empty(n + 1)
    Y[:n] = z
    Y[n] = 0.0
    Y[1:] -= gamma * z
    return Y


def masked_bellman_solution(R: np.ndarray, g: np.ndarray, m: np.ndarray) -> np.ndarray:
    """Y = (D M H_g)^+ D M R of an episodic window (Eq. 32, terminal rows and bridges), O(n).

    H_g (n x (n+1)) has rows e_i - g_i e_{i+1} (g_i = gamma, or 0 for a transition into a
    terminal state), M = diag(m) with m_i = 0 for a bridge row (an episode boundary) and 1
    otherwise; R, g, m are in time order (oldest first). For any positive diagonal D the
    result is the minimum-norm solution of the unmasked rows of H_g Y = R (those rows have full
    row rank: each has its own leading 1), so D drops out: Y = H_m^T z with (H_m H_m^T) z = R_m.
    H_g H_g^T is tridiagonal (1 + g_i^2 on, -g_i off the diagonal); a masked row is given the
    decoupled equation z_i = 0, so one tridiagonal solve of size n (LAPACK ptsv) covers every
    segment.
    """
    R = np.asarray(R, float)
    g = np.asarray(g, float)
    m = np.asarray(m, float)            # 0 / 1
    n = len(R)
    d = g * g
    d *= m
    d += 1.0                            # 1 + g_i^2, or 1 for a masked row
    e = m[:-1] * m[1:]
    e *= g[:-1]
    np.negative(e, out=e)               # -g_i between rows i and i + 1, 0 next to a bridge
    if n == 1:
        z, info = R * m / d, 0
    else:
        _, _, z, info = _ptsv(d, e, R * m, overwrite_d=1, overwrite_e=1, overwrite_b=1)
    if info != 0:                       # cannot happen for m in {0, 1}: SPD, diagonal >= 1
        raise np.linalg.LinAlgError(f"masked_bellman_solution: ptsv info {info}")
    z *= m
    Y = np.empty(n + 1)
    Y[:n] = z
    Y[n] = 0.0
    Y[1:] -= g * z
    return Y


#: Relative accuracy (to ||Y||_2) the alternative's values at the window states must keep (see
#: SlidingWindowCritic._alpha_accurate); a step whose recursively updated (K + cI)^-1 misses it
#: recomputes the inverse directly.
INVERSE_TOL = 1e-6

_SCRATCH = ("_xw", "_work", "_work_diag", "_tmpS", "_tmpS2", "_tmpN", "_tmpN2", "_rhs",
            "_W2", "_P2", "_bS", "_A_buf", "_A_buf2", "_ix", "_ir", "_iz", "_ip", "_iq")


class SlidingWindowCritic:
    """The sliding-window kernel critic (one of 'main', 'alternative', 'lstd').

    Usage::

        critic = SlidingWindowCritic(CriticConfig(method="main", window=60), state_dim=3)
        critic.start(s0)
        td = critic.push(s0, r0, s1)   # admits (s0, r0, s1), refits, returns TD_0 (Eq. 44)
        critic.value(s)                # V(s), Eq. 28

    ``push`` must be called with consecutive transitions (its ``s`` is the previous
    ``s_next``); :meth:`start` begins a new chain and empties the window. Episodic tasks:
    ``push(s, r, s_next, terminated=True)`` for a transition into a terminal state (no
    bootstrap) and :meth:`bridge` at an episode boundary (the window continues across it).
    """

    def __init__(self, config: CriticConfig, state_dim: int):
        self.config = config
        self.state_dim = int(state_dim)
        c = config
        self.method = c.method
        self.N = N = c.window
        self.S = N + 1
        self.gamma = float(c.gamma)
        self.beta = float(c.beta)
        self.beta2 = self.beta * self.beta
        self._inv2s2 = 0.5 / (c.sigma * c.sigma)
        self._neg_inv2s2 = -self._inv2s2
        self._two_inv2s2 = 2.0 * self._inv2s2
        self._hs_next = 0.0
        # hot-path flags
        self._alt = self.method == "alternative"
        self._lstd = self.method == "lstd"
        self._pre_update = c.td_error == "pre_update"
        self._wait = c.fill == "wait"
        self._skip_repeats = bool(c.skip_repeats)
        self._rebuild_every = int(c.rebuild_every)
        self._eps = float(c.epsilon)
        self._one_plus_c = 1.0 + float(c.inverse_reg)
        self._half_c = 0.5 * float(c.inverse_reg)
        self._c = float(c.inverse_reg)
        self._check_inverse = self._alt
        # incremental Eq. 27 solver (main only): PCG on the updated last Cholesky factor
        self._inc = self.method == "main" and c.solver == "incremental"
        self._inc_tol = float(c.solver_tol)
        self._inc_every = int(c.refactor_every)
        self._inc_max_iter = int(c.solver_max_iter)
        self._scale = self.beta != 1.0
        # W2[k] = beta^(2((N-1-k) mod N)); the row weights beta^(2 age) are a view of it.
        k = np.arange(2 * N)
        self._W2 = self.beta2 ** ((N - 1 - k) % N).astype(float)
        self._w_oldest = self.beta2 ** (N - 1)
        if self.method == "alternative":
            P = np.linalg.pinv(discount_weights(N, self.beta)[:, None]
                               * bellman_matrix(N, self.gamma))   # (DH)^+, (N+1) x N
            P = P * discount_weights(N, self.beta)[None, :]       # (DH)^+ D  (= H^+)
            self._P2 = np.ascontiguousarray(np.vstack([P, P]))    # rotations are views
        self._alloc()

    # ------------------------------------------------------------------ storage
    def _alloc(self) -> None:
        N, S, d = self.N, self.S, self.state_dim
        self._X = np.zeros((S, d))          # slot states
        self._Xs = np.zeros((S, d))         # X / sigma^2
        self._hx = np.zeros(S)              # |x|^2 / (2 sigma^2)
        self._K = np.zeros((S, S))          # slot kernel matrix (0 for empty slots)
        self._A = np.zeros(S)               # alpha in slot order
        self._R2 = np.zeros(2 * N)          # rewards: row r at r and r + N (time-order views)
        self._b = np.zeros(S + 1)           # kernel column; b[S] = 0 is the 'empty' index
        self._bS = self._b[:S]
        self._xw = np.zeros((S, d))
        self._from = np.full(N, S, dtype=np.intp)   # slot of s_i for each transition row
        self._to = np.full(N, S, dtype=np.intp)     # slot of s_{i+1}
        # episodic rows: discount g_i (gamma, 0 after termination) and mask m_i (0 = bridge);
        # _nspecial counts the window's rows with g_i != gamma or m_i = 0 (0: continuing path)
        self._g = np.full(N, self.gamma)
        self._m = np.ones(N)
        self._nspecial = 0
        self._work = np.zeros((S, S))
        self._rhs = np.zeros(S)
        self._tmpS = np.zeros(S)
        self._tmpS2 = np.zeros(S)
        self._tmpN = np.zeros(N)
        self._tmpN2 = np.zeros(N)
        self._work_diag = self._work.reshape(-1)[:: S + 1]
        self._A_buf = self._A
        self._A_buf2 = np.zeros(S)
        if self.method in ("main", "lstd"):
            self._Ut = np.zeros((S, N))     # U^T, U = H K in slot/row order
            if self.method == "main":
                self._G = np.zeros((S, S))
                if self._inc:
                    self._alloc_incremental()
            else:
                self._Phit = np.zeros((S, N))  # Phi^T: column i = k(s_i, .)
                self._L = np.zeros((S, S))
        else:
            self._Kinv = np.zeros((S, S))
        self.n_states = 0       # states in the window (<= N + 1)
        self.n_transitions = 0  # transitions in the window (<= N)
        self._j = 0             # number of states admitted since start()
        self._slides = 0        # slides since the last rebuild
        self.last_td_ = float("nan")
        self.last_value_ = float("nan")
        self.solve_failed_ = False
        self.admitted_ = False
        self.steps_ = 0
        self._solve_time = 0.0
        self.recoveries_ = 0    # alternative: direct re-inversions (breakdown or drift)
        self.drift_recoveries_ = 0  # ... of them, those the accuracy check of A triggered
        self._gscale = 1.0      # main/LSTD: the true G (L) is _gscale * _G (_L)
        # incremental solver (main, solver='incremental'): see _solve_incremental
        self._inc_have = 0      # 1: _ichol + the low-rank record represent c0 I + G/sc
        self._inc_rank = 0      # columns of _iV/_iZ in use
        self._inc_pending = 0   # ... of them, those whose _iZ column is not computed yet
        self._inc_since = 0     # solves since the last factorisation
        self._inc_c0 = 0.0      # ridge of the factorised matrix (scaled frame)
        self.solver_iterations_ = 0   # CG iterations of the last incremental solve
        self.refactorizations_ = 0    # incremental: Cholesky factorisations so far
        self.solver_bound_ = 0.0      # incremental: the last solve's error bound / ||A||

    # ------------------------------------------------------------------ inspection
    @property
    def solve_time_s(self) -> float:
        """Wall time of the last critic update (the window solve) [s]."""
        return self._solve_time

    @property
    def full(self) -> bool:
        return self.n_transitions == self.N

    @property
    def ready(self) -> bool:
        """Whether the critic has a fitted value function to learn from."""
        if self.config.fill == "wait":
            return self.full
        return self.n_transitions >= 1

    def _time_slots(self) -> np.ndarray:
        j0 = self._j - self.n_states
        return (np.arange(j0, self._j)) % self.S

    @property
    def window_(self) -> np.ndarray:
        """States s_{t-N+1} .. s_{t+1} of the window, oldest first (copy)."""
        return self._X[self._time_slots()].copy()

    @property
    def rewards_(self) -> np.ndarray:
        """Rewards r_{t-N+1} .. r_t of the window, oldest first (copy)."""
        n = self.n_transitions
        i_last = self._j - 2
        rows = np.arange(i_last - n + 1, i_last + 1) % self.N
        return self._R2[rows].copy()

    def _time_rows(self) -> np.ndarray:
        n = self.n_transitions
        i_last = self._j - 2
        return np.arange(i_last - n + 1, i_last + 1) % self.N

    @property
    def discounts_(self) -> np.ndarray:
        """Per-transition discounts g_i of the window, oldest first (gamma; 0 for a transition
        into a terminal state), copy."""
        return self._g[self._time_rows()].copy()

    @property
    def mask_(self) -> np.ndarray:
        """Per-transition weights m_i of the window, oldest first (1; 0 for a bridge across an
        episode boundary), copy."""
        return self._m[self._time_rows()].copy()

    @property
    def alpha_(self) -> np.ndarray:
        """A_t = [alpha_{t-N+1} .. alpha_{t+1}] (Eq. 20), oldest first (copy)."""
        return self._A[self._time_slots()].copy()

    def kernel_matrix(self) -> np.ndarray:
        """K_t of Eq. 23 in time order (copy of the incrementally maintained matrix)."""
        sl = self._time_slots()
        return self._K[np.ix_(sl, sl)].copy()

    # ------------------------------------------------------------------ evaluation
    def kernel_vector(self, s: np.ndarray) -> np.ndarray:
        """[k(s_i, s)] over the window slots (slot order, zeros on empty slots)."""
        out = np.empty(self.S)
        np.subtract(self._X, s, out=self._xw)
        np.multiply(self._xw, self._xw, out=self._xw)
        self._xw.sum(axis=1, out=out)
        out *= -self._inv2s2
        np.exp(out, out=out)
        if self.n_states < self.S:
            out[self._empty_mask()] = 0.0
        return out

    def _empty_mask(self) -> np.ndarray:
        m = np.ones(self.S, bool)
        m[self._time_slots()] = False
        return m

    def value(self, s: np.ndarray) -> float:
        """V(s) = sum_i alpha_i k(s_i, s), Eq. 28 (0 before the first fit)."""
        if self.n_states == 0:
            return 0.0
        return float(self.kernel_vector(np.asarray(s, float)) @ self._A)

    def values(self, states: np.ndarray) -> np.ndarray:
        """V at each row of ``states`` (Eq. 28)."""
        states = np.atleast_2d(np.asarray(states, float))
        if self.n_states == 0:
            return np.zeros(len(states))
        sl = self._time_slots()
        Kq = gaussian_kernel_matrix(states, self._X[sl], self.config.sigma)
        return Kq @ self._A[sl]

    def td_error(self, s: np.ndarray, r: float, s_next: np.ndarray,
                 terminated: bool = False) -> float:
        """TD = r + gamma V(s') - V(s) with the current fit (Eq. 44); r - V(s) if the
        transition ended in a terminal state."""
        if terminated:
            return float(r - self.value(s))
        return float(r + self.gamma * self.value(s_next) - self.value(s))

    # ------------------------------------------------------------------ updates
    def start(self, s0: np.ndarray) -> None:
        """Begin a new chain at state s0: empty the window, alpha = 0."""
        self._alloc()
        s0 = np.asarray(s0, float).reshape(self.state_dim)
        self._X[0] = s0
        self._Xs[0] = s0 * (2.0 * self._inv2s2)
        self._hx[0] = self._inv2s2 * float(s0 @ s0)
        self._K[0, 0] = 1.0
        if self.method == "alternative":
            self._Kinv[0, 0] = 1.0 / (1.0 + self.config.inverse_reg)
        self.n_states = 1
        self._j = 1

    @property
    def last_state(self) -> np.ndarray:
        return self._X[(self._j - 1) % self.S]

    def _is_repeat(self, s: np.ndarray, r: float, s_next: np.ndarray) -> bool:
        if self.n_transitions < 1 or self.n_states < 2:
            return False
        tol = self.config.repeat_tol
        prev = self._X[(self._j - 2) % self.S]
        r_last = self._R2[(self._j - 2) % self.N]
        if self._nspecial:
            row = (self._j - 2) % self.N
            if self._m[row] == 0.0 or self._g[row] != self.gamma:
                return False        # the last row is a bridge or a terminal transition
        return (abs(r - r_last) <= tol and np.max(np.abs(s_next - s)) <= tol
                and np.max(np.abs(s - prev)) <= tol)

    def push(self, s: np.ndarray, r: float, s_next: np.ndarray,
             terminated: bool = False) -> float:
        """Admit the transition (s, r, s_next), refit (Eqs. 24, 27/29/LSTD), return TD_t.

        ``s`` must equal the last state of the window (the previous ``s_next``; only the
        corner-trap check reads it). ``terminated``: s_next is a terminal state (Gymnasium's
        ``terminated``): the transition's Bellman row has discount g = 0 (no bootstrap) and its
        TD error (Eq. 44) is r - V(s); ``last_value_`` is then 0, the terminal state's value by
        definition. A time limit (truncation) is an ordinary transition: pass False and call
        :meth:`bridge` with the next episode's first state. Sets ``last_td_``, ``last_value_``
        (V(s_next)), ``solve_failed_``, ``admitted_``.
        """
        self.steps_ += 1
        if s_next.__class__ is not np.ndarray or s_next.dtype != np.float64:
            s_next = np.asarray(s_next, dtype=float)
        r = float(r)
        if self.n_states == 0:
            self.start(s)
        S = self.S
        j = self._j
        p = (j - 1) % S                # slot of s (= s_t)
        self.solve_failed_ = False
        if self._skip_repeats and not terminated and self._is_repeat(s, r, s_next):
            self.admitted_ = False
            v_next = float(self._K[p] @ self._A)   # s_next == s within repeat_tol
            td = r + (self.gamma - 1.0) * v_next
            self.last_td_, self.last_value_ = td, v_next
            self._solve_time = 0.0
            return td
        self.admitted_ = True
        o = j % S                      # slot for s_next (holds the oldest state if full)
        q = (j - 1) % self.N           # row for the new transition (holds the oldest if full)
        full_states = self.n_states == S
        self._kernel_column(s_next, full_states)
        bs = self._bS
        pre = self._pre_update
        if pre:
            v_old_next = float(bs.dot(self._A))
            v_old_cur = float(self._K[p].dot(self._A))
        g_new = 0.0 if terminated else self.gamma
        t0 = perf_counter()
        A_prev = self._A
        if self._alt:
            self._push_alternative(s_next, r, o, q, full_states, g_new, 1.0)
        else:
            self._push_kernel_ls(s_next, r, o, q, p, full_states, g_new, False)
        self._solve_time = perf_counter() - t0
        # TD error, Eq. 44 (no bootstrap after termination)
        A = self._A
        K = self._K
        if terminated:
            v_next = 0.0
            td = r - (v_old_cur if pre else float(K[p].dot(A)))
        else:
            v_next = float(K[o].dot(A))
            if pre:
                td = r + self.gamma * v_old_next - v_old_cur
            else:
                td = r + self.gamma * v_next - float(K[p].dot(A))
        if not (td == td and abs(td) < 1e300):        # non-finite: keep the last good fit
            self.solve_failed_ = True
            self._A = A_prev if A_prev is not A else np.zeros(S)
            v_next = 0.0 if terminated else float(K[o] @ self._A)
            td = r + g_new * v_next - float(K[p] @ self._A)
        self.last_td_, self.last_value_ = td, v_next
        return td

    def bridge(self, s_new: np.ndarray) -> None:
        """Continue the window across an episode boundary to s_new (beyond the paper).

        Called with the first state of a new environment episode (after termination or
        truncation; no transition leads into s_new). s_new takes the next state slot as a push
        would, and the row between the window's last state and s_new becomes a zero-weight
        link: mask m = 0, reward 0, so it contributes nothing to the fits of Eqs. 27 / 29 /
        LSTD (rows of D M H, M = diag(m)); the oldest transition slides out as usual. The
        critic is refitted on the resulting window, so V is current for the next TD error.
        With an empty window this is :meth:`start`. No TD error (``last_td_`` is unchanged);
        ``last_value_`` = V(s_new).
        """
        s_new = np.asarray(s_new, dtype=float).reshape(self.state_dim)
        if self.n_states == 0:
            self.start(s_new)
            return
        S = self.S
        j = self._j
        p = (j - 1) % S
        o = j % S
        q = (j - 1) % self.N
        full_states = self.n_states == S
        self.solve_failed_ = False
        self.admitted_ = True
        self._kernel_column(s_new, full_states)
        t0 = perf_counter()
        A_prev = self._A
        if self._alt:
            self._push_alternative(s_new, 0.0, o, q, full_states, self.gamma, 0.0)
        else:
            self._push_kernel_ls(s_new, 0.0, o, q, p, full_states, self.gamma, True)
        self._solve_time = perf_counter() - t0
        if not np.all(np.isfinite(self._A)):
            self.solve_failed_ = True
            self._A = A_prev if A_prev is not self._A else np.zeros(S)
        self.last_value_ = float(self._K[o].dot(self._A))

    def _kernel_column(self, s_next: np.ndarray, full_states: bool) -> None:
        """b = k(slot states, s_next) into ``_bS`` (Eq. 24); slot o still holds the oldest
        state."""
        # -||x - s'||^2/(2 sigma^2) = x.s'/sigma^2 - |x|^2/(2 sigma^2) - |s'|^2/(2 sigma^2)
        # (rounding can give k = 1 + 1e-16 for a repeated state; K[o, o] is set to exactly 1)
        bs = self._bS
        self._Xs.dot(s_next, out=bs)
        bs -= self._hx
        hs = self._inv2s2 * float(s_next.dot(s_next))
        self._hs_next = hs
        bs -= hs
        np.exp(bs, out=bs)
        if not full_states:
            bs[self.n_states:] = 0.0    # during filling the used slots are 0..n_states-1

    def _admit_common(self, s_next, r, o, q, full_states, g_new, m_new) -> None:
        """Slot/row bookkeeping shared by all methods (Eq. 24 in slot order); row q gets the
        discount g_new and mask m_new."""
        special = m_new == 0.0 or g_new != self.gamma
        if special or self._nspecial:
            # (with _nspecial = 0 every row, row q included, already holds gamma and 1)
            if self.n_transitions == self.N and (self._m[q] == 0.0
                                                 or self._g[q] != self.gamma):
                self._nspecial -= 1     # the oldest (replaced) row was special
            self._g[q] = g_new
            self._m[q] = m_new
            self._nspecial += int(special)
        b = self._bS
        self._X[o] = s_next
        np.multiply(s_next, self._two_inv2s2, out=self._Xs[o])
        self._hx[o] = self._hs_next
        b[o] = 1.0
        K = self._K
        K[o] = b
        K[:, o] = b
        R2 = self._R2
        R2[q] = r
        R2[q + self.N] = r
        if not full_states:
            self.n_states += 1
        if self.n_transitions < self.N:
            self.n_transitions += 1
        self._j += 1
        self._slides += 1

    def _row_weights(self) -> np.ndarray:
        """beta^(2 age) per transition row (a view; the newest row has weight 1)."""
        s0 = (self.N - 1 - (self._j - 2)) % self.N
        return self._W2[s0: s0 + self.N]

    def _time_rewards(self) -> np.ndarray:
        """R_t (Eq. 21) oldest first, as a view (window full)."""
        s0 = (self._j - 1 - self.N) % self.N
        return self._R2[s0: s0 + self.N]

    def _push_kernel_ls(self, s_next, r, o, q, p, full_states, g_new, bridge) -> None:
        # bridge rows are zero rows of U (and Phi): fr = to = the empty index S; a terminal
        # row (g_new = 0) is u = k(s_t, .)
        gamma = self.gamma
        Ut = self._Ut                    # U^T: column i = u_i = k(s_i, .) - gamma k(s_{i+1}, .)
        lstd = self._lstd
        M = self._L if lstd else self._G
        # M is stored with a lazy scale: the true G (or L) is sc * M, so the beta^2 ageing of
        # all transitions is one scalar multiply instead of an O(N^2) pass
        sc = self._gscale
        if self.n_transitions == self.N:
            # remove the oldest transition (row q) with weight beta^(2(N-1)), before ageing
            if lstd:
                _ger(-self._w_oldest / sc, Ut[:, q], self._Phit[:, q], a=M.T, overwrite_a=1)
            else:
                u = self._tmpS
                np.copyto(u, Ut[:, q])
                _ger(-self._w_oldest / sc, u, u, a=M.T, overwrite_a=1)
                if self._inc_have and self._m[q] != 0.0:     # (a bridge row is u = 0)
                    self._inc_record1(u, -self._w_oldest / sc)
        if self._scale:
            sc *= self.beta2
            if sc < 1e-150:
                M *= sc
                sc = 1.0
                self._inc_have = 0      # new scale frame: the incremental solver refactorises
            self._gscale = sc
        inv = 1.0 / sc
        self._admit_common(s_next, r, o, q, full_states, g_new, 0.0 if bridge else 1.0)
        b = self._b
        K = self._K
        # new row o of U^T for the existing transitions: k(s_i, s') - gamma k(s_{i+1}, s')
        fr, to = self._from, self._to
        fr[q] = self.S                   # the replaced transition is rebuilt below
        to[q] = self.S
        urow = Ut[o]
        b.take(to, out=urow)
        ft = self._tmpN
        if self._nspecial:              # per-row discounts g_i (episodic window)
            urow *= self._g
            b.take(fr, out=ft)
            np.subtract(ft, urow, out=urow)
        else:
            urow *= -gamma
            b.take(fr, out=ft)
            urow += ft
        # the new transition s_t -> s_{t+1} (row q): u = K[p] - g K[o]
        unew = self._tmpS
        if bridge:
            unew.fill(0.0)
        elif g_new == 0.0:
            np.copyto(unew, K[p])
        else:
            np.multiply(K[o], -g_new, out=unew)
            unew += K[p]
        Ut[:, q] = unew
        if not bridge:
            fr[q] = p
            to[q] = o
        w = self._row_weights()
        wu = self._tmpN2
        np.multiply(w, urow, out=wu)
        if lstd:
            Phit = self._Phit
            Phit[o] = ft
            if bridge:
                Phit[:, q] = 0.0
            else:
                Phit[o, q] = K[p, o]
                Phit[:, q] = K[p]
                _ger(inv, unew, K[p], a=M.T, overwrite_a=1)
            col = Phit.dot(wu, out=self._tmpS2)
            col *= inv
            M[:, o] = col
            np.multiply(w, Phit[o], out=ft)
            row = Ut.dot(ft, out=M[o])
            row *= inv
        else:
            if not bridge:
                _ger(inv, unew, unew, a=M.T, overwrite_a=1)
                if self._inc_have:
                    self._inc_record1(unew, inv)
            col = Ut.dot(wu, out=self._tmpS)
            col *= inv
            if self._inc_have:
                self._inc_record_slot(col, M[o], o)
            M[o] = col
            M[:, o] = col
        if self._rebuild_every and self._slides >= self._rebuild_every:
            self.rebuild()
            sc = self._gscale  # rebuild() restored the true scale of M
        if self._wait and self.n_transitions < self.N:
            return
        # rhs = K H^T D^2 R (main) or Phi^T D^2 R (LSTD), then solve
        # (sc M + eps I) x = rhs  <=>  (M + eps/sc I) x = rhs / sc
        wr = np.multiply(w, self._R2[: self.N], out=self._tmpN)
        if sc != 1.0:
            wr *= 1.0 / sc
        rhs = (self._Phit if lstd else Ut).dot(wr, out=self._rhs)
        if self._inc:
            self._solve_incremental(M, sc, rhs)
            return
        work = self._work
        np.copyto(work, M)
        self._work_diag += self._eps / sc
        if lstd:
            lu, piv, info = _getrf(work.T, overwrite_a=1)
            if info == 0:
                x, info = _getrs(lu, piv, rhs, trans=1)
        else:
            c, info = _potrf(work.T, lower=1, overwrite_a=1, clean=0)
            if info == 0:
                x, info = _potrs(c, rhs, lower=1)
        if info != 0:
            self.solve_failed_ = True
            return
        self._A = x

    # ------------------------------------------------------------------ incremental Eq. 27
    # solver='incremental' (main only). In the scaled frame of _G (true G = sc * _G) Eq. 27 is
    # M x = rhs with M = c I + _G, c = eps / sc (and A = x). c grows by beta^-2 per step (the
    # ageing of G against the fixed ridge eps I), so no exact low-rank update of a factor of M
    # exists for beta < 1. Instead: at a refactorisation, P0 = c0 I + _G = L L^T (potrf). Every
    # later change of _G is low rank (the oldest transition's removal, the newest's addition, the
    # replaced slot's row/column: rank <= 4 per step) and is recorded exactly, _G - _G0 = V C V^T,
    # so that P = c0 I + _G = P0 + V C V^T is applied by Woodbury,
    #     P^-1 y = P0^-1 y - Z Cap^-1 Z^T y,   Z = P0^-1 V,   Cap = C^-1 + V^T Z,
    # and differs from M only by the ridge: M = P + delta I, delta = c - c0 >= 0. P and M
    # commute and P <= M, so for any x with residual r = rhs - M x the error obeys
    #     ||x - x*|| = ||M^-1 r|| <= ||P^-1 r||                      (exact arithmetic)
    # and P^-1 M = I + delta P^-1 has its spectrum in [1, 1 + delta / c0]: conjugate gradients
    # preconditioned by P converge in a few iterations. Each iteration is O(N^2) (two triangular
    # solves, one symmetric mat-vec, two N x rank mat-vecs). The solve stops when the bound
    # ||P^-1 r|| (r the CG residual: explicit at the start, then recursive) proves
    # ||A - A*|| <= solver_tol ||A*||; it refactorises (O(N^3)) after refactor_every solves,
    # when the iterations exceed solver_max_iter, and when _G changes scale frame or is rebuilt.
    # In floating point the Woodbury P is accurate to about 1e-9..1e-8 (Cap holds downdates):
    # that slows the iteration, whose fixed point stays the solution for the maintained M.
    def _alloc_incremental(self) -> None:
        S = self.S
        rmax = 4 * self._inc_every + 4
        self._ichol = np.zeros((S, S))          # L of P0 (lower triangle of _ichol.T)
        self._iV = np.zeros((S, rmax), order="F")
        self._iZ = np.zeros((S, rmax), order="F")
        self._icap = np.zeros((rmax, rmax))     # Cap = C^-1 + V^T Z
        self._icap_lu = np.zeros(rmax * rmax)   # LU (getrf) of Cap[:r, :r], r x r F-order
        self._ipiv = np.zeros(rmax, dtype=np.int32)
        self._ix = np.zeros(S)
        self._ir = np.zeros(S)
        self._iz = np.zeros(S)
        self._ip = np.zeros(S)
        self._iq = np.zeros(S)

    def _inc_room(self, m: int) -> bool:
        if self._inc_rank + m > self._iV.shape[1]:
            self._inc_have = 0                  # no room: refactorise at the next solve
            return False
        return True

    def _inc_record1(self, v: np.ndarray, a: float) -> None:
        """_G changed by a v v^T: V gets v, C^-1 gets 1/a."""
        if not self._inc_room(1):
            return
        r = self._inc_rank
        self._iV[:, r] = v
        cap = self._icap
        base = r - self._inc_pending          # C^-1 is block diagonal: clear the new block
        cap[r, base: r] = 0.0
        cap[base: r, r] = 0.0
        cap[r, r] = 1.0 / a
        self._inc_rank = r + 1
        self._inc_pending += 1

    def _inc_record_slot(self, col: np.ndarray, old: np.ndarray, o: int) -> None:
        """Row/column o of _G replaced by col (old: the previous row o): the change
        e_o d^T + d e_o^T - d_o e_o e_o^T, d = col - old, is V = [e_o, d],
        C = [[-d_o, 1], [1, 0]], C^-1 = [[0, 1], [1, d_o]]."""
        if not self._inc_room(2):
            return
        r = self._inc_rank
        V = self._iV
        V[:, r] = 0.0
        V[o, r] = 1.0
        d = V[:, r + 1]
        np.subtract(col, old, out=d)
        cap = self._icap
        base = r - self._inc_pending
        cap[r: r + 2, base: r] = 0.0
        cap[base: r, r: r + 2] = 0.0
        cap[r, r] = 0.0
        cap[r, r + 1] = cap[r + 1, r] = 1.0
        cap[r + 1, r + 1] = d[o]
        self._inc_rank = r + 2
        self._inc_pending += 2

    def _inc_pinv(self, y: np.ndarray, out: np.ndarray) -> np.ndarray:
        """out = P^-1 y (Woodbury on the factor of P0)."""
        L = self._ichol.T
        np.copyto(out, y)
        _trsv(L, out, lower=1, trans=0, overwrite_x=1)
        _trsv(L, out, lower=1, trans=1, overwrite_x=1)
        r = self._inc_rank
        if r:
            Z = self._iZ[:, :r]
            w = _gemv(1.0, Z, y, trans=1)
            w, _ = _getrs(self._icap_lu[: r * r].reshape((r, r), order="F"), self._ipiv[:r],
                          w, overwrite_b=1)
            _gemv(-1.0, Z, w, beta=1.0, y=out, overwrite_y=1)
        return out

    def _inc_refactor(self, M: np.ndarray, c: float, rhs: np.ndarray) -> None:
        """P0 = c I + _G = L L^T, A = P0^-1 rhs (the direct solution; the record is emptied)."""
        ch = self._ichol
        np.copyto(ch, M)
        ch.reshape(-1)[:: self.S + 1] += c
        _, info = _potrf(ch.T, lower=1, overwrite_a=1, clean=0)
        self.refactorizations_ += 1
        self._inc_rank = self._inc_pending = self._inc_since = 0
        self.solver_iterations_ = 0
        self.solver_bound_ = 0.0
        if info != 0:
            self._inc_have = 0
            self.solve_failed_ = True
            return
        self._inc_have = 1
        self._inc_c0 = c
        x = self._A_buf if self._A is not self._A_buf else self._A_buf2
        self._A = self._inc_pinv(rhs, x)

    def _solve_incremental(self, M: np.ndarray, sc: float, rhs: np.ndarray) -> None:
        """Eq. 27, (c I + _G) A = rhs with c = eps / sc, by preconditioned CG (see above)."""
        c = self._eps / sc
        if not self._inc_have or self._inc_since >= self._inc_every:
            self._inc_refactor(M, c, rhs)
            return
        r = self._inc_rank
        pend = self._inc_pending
        y0 = None                       # P0^-1 rhs, if solved with the new columns of V
        if pend:
            # Z for the new columns of V (two triangular solves; P0^-1 rhs rides along in the
            # spare column r when there is one), then Cap's new rows/columns
            Lt = self._ichol.T
            ride = r < self._iZ.shape[1]
            Zb = self._iZ[:, r - pend: r + 1] if ride else self._iZ[:, r - pend: r]
            Zb[:, :pend] = self._iV[:, r - pend: r]
            if ride:
                Zb[:, pend] = rhs
            _trsm(1.0, Lt, Zb, side=0, lower=1, trans_a=0, overwrite_b=1)
            _trsm(1.0, Lt, Zb, side=0, lower=1, trans_a=1, overwrite_b=1)
            if ride:
                y0 = Zb[:, pend]
            Zn = Zb[:, :pend]
            cap = self._icap
            blk = self._iV[:, :r].T.dot(Zn)             # (r x pend): V^T Z_new
            blk[r - pend:] += cap[r - pend: r, r - pend: r]   # C^-1 of the new block
            cap[:r, r - pend: r] = blk
            cap[r - pend: r, :r - pend] = blk[:r - pend].T
            self._inc_pending = 0
        if r:
            lu = self._icap_lu[: r * r].reshape((r, r), order="F")
            np.copyto(lu, self._icap[:r, :r])
            _, piv, info = _getrf(lu, overwrite_a=1)
            if info != 0:
                self._inc_refactor(M, c, rhs)
                return
            self._ipiv[:r] = piv
        self._inc_since += 1
        # M = P + (c - c0) I with c >= c0 (the ridge only grows between factorisations)
        tol = self._inc_tol / (1.0 + self._inc_tol)
        tol2 = tol * tol
        # preconditioned conjugate gradients on M x = rhs from x0 = P^-1 rhs (exact when
        # c = c0, e.g. beta = 1), the first residual computed explicitly; the stopping test
        # ||P^-1 r|| <= tol ||x|| with tol' = tol / (1 + tol) gives ||x - x*|| <= tol ||x*||
        if y0 is None:
            x = self._inc_pinv(rhs, self._ix)
        else:                           # the Woodbury correction of P0^-1 rhs
            x = self._ix
            np.copyto(x, y0)
            if r:
                Z = self._iZ[:, :r]
                w = _gemv(1.0, Z, rhs, trans=1)
                w, _ = _getrs(self._icap_lu[: r * r].reshape((r, r), order="F"),
                              self._ipiv[:r], w, overwrite_b=1)
                _gemv(-1.0, Z, w, beta=1.0, y=x, overwrite_y=1)
        Mt = M.T
        rr = self._ir
        np.copyto(rr, x)
        _symv(-1.0, Mt, x, beta=-c, y=rr, lower=1, overwrite_y=1)   # -(G x + c x)
        rr += rhs
        z = self._inc_pinv(rr, self._iz)
        zz = float(z.dot(z))
        it = 0
        if zz > tol2 * float(x.dot(x)):
            p, q = self._ip, self._iq
            np.copyto(p, z)
            rz = float(rr.dot(z))
            while True:
                it += 1
                if it > self._inc_max_iter:
                    self._inc_refactor(M, c, rhs)
                    return
                np.copyto(q, p)
                _symv(1.0, Mt, p, beta=c, y=q, lower=1, overwrite_y=1)   # q = M p
                alpha = rz / float(p.dot(q))
                _axpy(p, x, a=alpha)
                _axpy(q, rr, a=-alpha)
                self._inc_pinv(rr, z)
                zz = float(z.dot(z))
                if zz <= tol2 * float(x.dot(x)):
                    break
                rz_new = float(rr.dot(z))
                p *= rz_new / rz
                p += z
                rz = rz_new
        xx = float(x.dot(x))
        self.solver_iterations_ = it
        self.solver_bound_ = (zz / xx) ** 0.5 if xx > 0.0 else 0.0
        A = self._A_buf if self._A is not self._A_buf else self._A_buf2
        np.copyto(A, x)
        self._A = A

    def _push_alternative(self, s_next, r, o, q, full_states, g_new, m_new) -> None:
        Kinv = self._Kinv
        bs = self._bS
        if full_states:
            # Eqs. 33-35: remove the oldest state (slot o): B^-1 = F - f f^T / e
            f = self._tmpS2
            np.copyto(f, Kinv[o])
            _ger(-1.0 / f[o], f, f, a=Kinv.T, overwrite_a=1)
            # row/column o are now ~0; they are overwritten below and b[o] = 0 ignores them
        # Eqs. 36-38 (regularised): q = B^-1 k, g = 1 / (1 + c - k^T q)
        bs[o] = 0.0
        qv = Kinv.dot(bs, out=self._tmpS)
        denom = self._one_plus_c - float(bs.dot(qv))
        # For SPD K + cI the Schur complement is >= c; below c/2 the recursion has lost
        # accuracy (tiny c with repeated states): recompute the inverse directly instead.
        breakdown = not denom >= self._half_c
        if not breakdown:
            g = 1.0 / denom
            _ger(g, qv, qv, a=Kinv.T, overwrite_a=1)
            np.multiply(qv, -g, out=Kinv[o])
            Kinv[:, o] = Kinv[o]
            Kinv[o, o] = g
        self._admit_common(s_next, r, o, q, full_states, g_new, m_new)
        if breakdown or (self._rebuild_every and self._slides >= self._rebuild_every):
            self.rebuild()
            self.recoveries_ += int(breakdown)
        if self._wait and self.n_transitions < self.N:
            return
        # Y = (DH)^+ D R (Eq. 32) in slot order, then A = (K + cI)^-1 Y (Eq. 29)
        if self._nspecial:
            # episodic window: Y = (D M H_g)^+ D M R for this window's rows, O(N)
            rows = self._time_rows()
            Y = self._rhs
            Y[:] = 0.0
            Y[self._time_slots()] = masked_bellman_solution(self._R2[rows], self._g[rows],
                                                            self._m[rows])
        elif self.n_transitions == self.N:
            j0 = self._j % self.S         # slot of the oldest state
            Y = self._P2[self.S - j0: 2 * self.S - j0].dot(self._time_rewards(), out=self._rhs)
        else:
            n = self.n_transitions
            Y = self._rhs
            Y[:] = 0.0
            Y[: n + 1] = min_norm_bellman_solution(self.rewards_, self.gamma)
        A = self._A_buf if self._A is not self._A_buf else self._A_buf2
        Kinv.dot(Y, out=A)
        if self._check_inverse and not self._alpha_accurate(A, Y):
            # the recursion has drifted (rounding grows like 1/c): recompute the inverse
            # directly and solve again
            self.rebuild()
            self.recoveries_ += 1
            self.drift_recoveries_ += 1
            # a backward-stable solve for this step's A (the product with a computed inverse
            # is not); the recursion continues from the directly computed inverse
            sl = self._time_slots()
            A[:] = 0.0
            A[sl] = cho_solve(cho_factor(self._K[np.ix_(sl, sl)] + self._c * np.eye(len(sl))),
                              Y[sl])
            if not self._alpha_accurate(A, Y):      # c too small even for a direct solve
                self.solve_failed_ = True
        self._A = A

    def _alpha_accurate(self, A: np.ndarray, Y: np.ndarray) -> bool:
        """Whether A = (K + cI)^-1 Y (Eq. 29) gives the window's values to INVERSE_TOL.

        With res = (K + cI) A - Y and e = A - A* the error of A, (K + cI) e = res and
        ||(K + cI)^-1||_2 <= 1/c (K is positive semi-definite), so the error of the values at
        the window states, K e = res - c e, is at most 2 ||res||_2. The test
        ||res||_2 <= INVERSE_TOL ||Y||_2 / 2 therefore bounds ||V - V*||_2 on the window by
        INVERSE_TOL ||Y||_2 without knowing A*. O(N^2).
        """
        res = self._K.dot(A, out=self._tmpS2)
        res += self._c * A
        res -= Y
        bound = 0.5 * INVERSE_TOL
        return float(res.dot(res)) <= bound * bound * float(Y.dot(Y))

    def rebuild(self) -> None:
        """Recompute K, U, G/L and (K + cI)^-1 from the stored states (removes drift)."""
        self._slides = 0
        self._inc_have = 0      # G is recomputed: the incremental solver refactorises
        S = self.S
        sl = self._time_slots()
        K = np.zeros((S, S))
        K[np.ix_(sl, sl)] = gaussian_kernel_matrix(self._X[sl], sigma=self.config.sigma)
        self._K[:] = K
        if self.method == "alternative":
            Kinv = np.zeros((S, S))
            Kinv[np.ix_(sl, sl)] = np.linalg.inv(K[np.ix_(sl, sl)]
                                                 + self.config.inverse_reg * np.eye(len(sl)))
            self._Kinv[:] = 0.5 * (Kinv + Kinv.T)
            return
        Kz = np.vstack([K, np.zeros((1, S))])
        if self._nspecial:
            U = Kz[self._from] - self._g[:, None] * Kz[self._to]
        else:
            U = Kz[self._from] - self.gamma * Kz[self._to]
        self._Ut[:] = U.T
        w = self._row_weights()
        self._gscale = 1.0
        if self.method == "main":
            G = U.T @ (w[:, None] * U)
            self._G[:] = 0.5 * (G + G.T)
        else:
            Phi = Kz[self._from]
            self._Phit[:] = Phi.T
            self._L[:] = Phi.T @ (w[:, None] * U)

    # ------------------------------------------------------------------ persistence
    _SCALARS = ("n_states", "n_transitions", "_j", "_slides", "steps_", "recoveries_",
                "drift_recoveries_", "_nspecial")
    _FLOATS = ("_gscale",)
    # the incremental solver's state (its factor and record are arrays, saved with the rest)
    _INC_SCALARS = ("_inc_have", "_inc_rank", "_inc_pending", "_inc_since",
                    "refactorizations_")
    _INC_FLOATS = ("_inc_c0",)
    _INC_ARRAYS = ("_ichol", "_iV", "_iZ", "_icap", "_icap_lu", "_ipiv")

    def state_dict(self) -> Dict[str, object]:
        d: Dict[str, object] = {}
        for name, val in vars(self).items():
            if isinstance(val, np.ndarray) and name not in _SCRATCH:
                d[name] = val.copy()
        for name in self._SCALARS:
            d[name] = int(getattr(self, name))
        for name in self._FLOATS:
            d[name] = float(getattr(self, name))
        if self._inc:
            for name in self._INC_SCALARS:
                d[name] = int(getattr(self, name))
            for name in self._INC_FLOATS:
                d[name] = float(getattr(self, name))
        d["method"] = self.method
        return d

    def load_state_dict(self, d: Dict[str, object]) -> None:
        if str(d["method"]) != self.method:
            raise ValueError(f"state_dict is for critic method {d['method']!r}, "
                             f"this critic is {self.method!r}")
        # state files from before the episodic rows have no _g / _m / _nspecial: every row
        # is then an ordinary continuing transition
        self._g[:] = self.gamma
        self._m[:] = 1.0
        self._nspecial = 0
        # a state without the incremental solver's record (saved with solver 'direct', or
        # before the option existed): the next solve refactorises
        self._inc_have = self._inc_rank = self._inc_pending = self._inc_since = 0
        for name, val in d.items():
            if name == "method":
                continue
            if not self._inc and (name in self._INC_ARRAYS or name in self._INC_SCALARS
                                  or name in self._INC_FLOATS):
                continue        # saved by an incremental critic, loaded into a direct one
            if name in self._SCALARS or name in self._INC_SCALARS:
                setattr(self, name, int(val))
                continue
            if name in self._FLOATS or name in self._INC_FLOATS:
                setattr(self, name, float(val))
                continue
            cur = getattr(self, name)
            val = np.asarray(val)
            if cur.shape != val.shape:
                raise ValueError(f"state_dict[{name!r}] has shape {val.shape}, expected "
                                 f"{cur.shape} (different window or state_dim?)")
            cur[...] = val
