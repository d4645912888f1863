"""Controller 1 of Table 1: the RLS-based natural actor-critic (Chu, Park, Hong 2010; Park,
Kim, Kang 2005). Their full texts were not available; this is the standard natural
actor-critic with LSTD-Q(lambda) (Peters & Schaal, Neurocomputing 71, 2008) in recursive
least-squares form with forgetting:

    phi_hat_t   = [phi_c(s_t); grad_theta log pi(a_t|s_t)]        (critic + compatible features)
    phi_tilde_t = [phi_c(s_{t+1}); 0]
    d_t = phi_hat_t - gamma phi_tilde_t,    z_t = lambda z_{t-1} + phi_hat_t
    k = P z / (mu + d^T P z);  w_all += k (r_t - d^T w_all);  P <- (P - k d^T P) / mu
    w_all = [v; w]:  V(s) = phi_c(s)^T v,  w = the natural gradient;  theta <- theta + alpha w

Equivalently P_t^{-1} = mu P_{t-1}^{-1} + z_t d_t^T, P_0 = p0 I, and w_all solves the batch
LSTD-Q(lambda) system (mu^t / p0 I + sum_i mu^(t-i) z_i d_i^T) w_all = sum_i mu^(t-i) z_i r_i.
theta is updated every ``update_every`` steps after ``warmup`` steps.
"""
from __future__ import annotations

from typing import Dict, Optional

import numpy as np
from scipy.linalg import get_blas_funcs

from .actors import make_actor
from .config import NACConfig
from .controller_base import PolicyControllerBase, fast_step_info
from .features import FeatureMap, RBFFeatures
from .interface import Action, Observation, StepInfo

_ger = get_blas_funcs("ger", (np.zeros((1, 1)),))


class RLSNaturalActorCritic(PolicyControllerBase):
    """RLS natural actor-critic (controller 1) behind the Controller interface.

    Args:
        config:           NACConfig.
        features:         actor feature map (default RBFFeatures.from_config(config.features)).
        critic_features:  critic feature map phi_c (default from config.critic_features).
    """

    name = "nac_rls"

    def __init__(self, config: NACConfig = NACConfig(),
                 features: Optional[FeatureMap] = None,
                 critic_features: Optional[FeatureMap] = None):
        self.config = config
        self._features_arg = features
        self._cfeatures_arg = critic_features
        self._build(config.seed)

    def _build(self, seed: Optional[int]) -> None:
        cfg = self.config
        features = self._features_arg or RBFFeatures.from_config(cfg.features)
        self.critic_features = (self._cfeatures_arg
                                or RBFFeatures.from_config(cfg.critic_features))
        self._init_policy(make_actor(cfg.actor, features.n_features), features, seed)
        self.n_v = self.critic_features.n_features
        self.n_w = self.actor.n_params
        n = self.n_v + self.n_w
        self.w_all_ = np.zeros(n)
        self.P_ = np.eye(n) * cfg.p0
        self.z_ = np.zeros(n)
        self._phi_hat = np.zeros(n)
        self._d = np.zeros(n)
        self._phic_next = np.zeros(self.n_v)

    @property
    def natural_gradient_(self) -> np.ndarray:
        """w: the compatible-feature weights = natural policy gradient estimate (view)."""
        return self.w_all_[self.n_v:]

    @property
    def v_(self) -> np.ndarray:
        """Critic weights v: V(s) = phi_c(s)^T v (view)."""
        return self.w_all_[: self.n_v]

    def value(self, state: np.ndarray) -> float:
        return float(self.critic_features(np.asarray(state, float)) @ self.v_)

    def act(self, observation: Observation) -> Action:
        return self._policy_act(observation)

    def observe(self, reward: float, next_observation: Observation) -> StepInfo:
        self._require_pending()
        self._pending = False
        cfg = self.config
        r = float(reward)
        s_next = np.asarray(next_observation.state, dtype=float).reshape(-1)
        nv = self.n_v
        ph, d = self._phi_hat, self._d
        ph[:nv] = self.critic_features(self._s_t)
        ph[nv:] = self.actor.score(self._phi_t, self._a_t).reshape(-1)
        phc1 = self.critic_features(s_next)
        v_next = float(phc1 @ self.v_)
        td = r + cfg.gamma * v_next - float(ph[:nv] @ self.v_)
        self.steps_ += 1
        if not self.learning:
            return StepInfo(td_error=td, value=v_next, learning=False)
        np.copyto(d, ph)
        d[:nv] -= cfg.gamma * phc1
        z = self.z_
        z *= cfg.lam
        z += ph
        P = self.P_
        Pz = P @ z
        denom = cfg.mu + float(d @ Pz)
        failed = not (abs(denom) > 1e-300 and np.isfinite(denom))
        if not failed:
            k = Pz / denom
            self.w_all_ += k * (r - float(d @ self.w_all_))
            dP = P.T @ d                       # d^T P
            _ger(-1.0, dP, k, a=P.T, overwrite_a=1)   # P -= k (d^T P)
            if cfg.mu != 1.0:
                P /= cfg.mu
        learning = self.steps_ > cfg.warmup
        if learning and not failed and self.steps_ % cfg.update_every == 0:
            self.actor.theta_ += cfg.alpha * self.natural_gradient_.reshape(
                self.actor.theta_.shape)
        return fast_step_info(td_error=td, value=v_next, solve_failed=failed, learning=learning)

    def runtime_holder(self, group: str):
        """``nac.*`` changes this controller's NACConfig, ``actor.*`` the actor's."""
        return self if group == "nac" else super().runtime_holder(group)

    def set_config(self, config: NACConfig) -> None:
        """Swap the configuration (a runtime change of ``alpha``); read at every step."""
        self.config = config

    def reset(self, seed: Optional[int] = None) -> None:
        """Forget everything learned; reseed if given, otherwise the RNG stream continues."""
        rng = self.rng
        self._build(self.seed if seed is None else seed)
        if seed is None:
            self.rng = rng

    def state_dict(self) -> Dict[str, object]:
        d = self._base_state()
        d["kind"] = self.name
        d["w_all"] = self.w_all_.copy()
        d["P"] = self.P_.copy()
        d["z"] = self.z_.copy()
        return d

    def load_state_dict(self, d: Dict[str, object]) -> None:
        if str(d["kind"]) != self.name:
            raise ValueError(f"state_dict is for {d['kind']!r}, this controller is {self.name!r}")
        for key, arr in (("w_all", self.w_all_), ("P", self.P_), ("z", self.z_)):
            val = np.asarray(d[key])
            if val.shape != arr.shape:
                raise ValueError(f"state_dict[{key!r}] has shape {val.shape}, expected "
                                 f"{arr.shape}")
            arr[...] = val
        self._load_base_state(d)
