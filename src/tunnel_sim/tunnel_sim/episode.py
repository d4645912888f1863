"""In-process episode runner (no ROS): plant + controller + observation/reward functions."""
from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import numpy as np

from .plant import TunnelPlant, TunnelStepResult, result_signals


def default_observation(r: TunnelStepResult):
    """Observation with an empty state vector and the raw signals (enough for baselines)."""
    from kac_controller.interface import Observation   # optional dependency
    return Observation(state=np.zeros(0), signals=result_signals(r))


def default_reward(r: TunnelStepResult, co_ref: float = 25.0, k: float = 0.045) -> float:
    """Paper Eq. 47 with E_JF = fans_running / fans_installed (one reading; the task profile
    owns the real choice)."""
    e = r.fans_running / r.fans_installed
    return -((r.co_peak_ppm - co_ref) + k * e) if r.co_peak_ppm > co_ref else -e


@dataclass
class EpisodeLog:
    co_peak: np.ndarray          # ppm, per step 1..steps
    fans_commanded: np.ndarray
    fans_running: np.ndarray
    fans_started: np.ndarray
    energy_kwh: np.ndarray
    air_velocity: np.ndarray     # m/s
    source_total: np.ndarray     # ppm/s, sum over cells
    reward: np.ndarray

    def summary(self, last: int = 500) -> dict:
        """Table 1 statistics over the last ``last`` steps."""
        w = slice(-last, None)
        co = self.co_peak[w]
        return {"co_mean": float(co.mean()), "co_std": float(co.std()),
                "co_max": float(co.max()), "co_min": float(co.min()),
                "energy_kwh": float(self.energy_kwh[w].sum()),
                "fans_mean": float(self.fans_running[w].mean()),
                "starts": int(self.fans_started[w].sum()),
                "frac_over_25": float((co > 25.0).mean())}


def run_episode(plant: TunnelPlant, controller, steps: int = 5000, seed: int | None = None,
                observe: Callable = default_observation,
                reward: Callable = default_reward) -> EpisodeLog:
    """reset(seed), then ``steps`` x (act, plant.step, observe) in the interface's order."""
    r = plant.reset(seed)
    controller.reset(seed)
    obs = observe(r)
    cols = {k: np.empty(steps) for k in EpisodeLog.__dataclass_fields__}
    for k in range(steps):
        a = controller.act(obs)
        r = plant.step(int(round(float(a.applied[0]))))
        rew = reward(r)
        obs = observe(r)
        controller.observe(rew, obs)
        cols["co_peak"][k] = r.co_peak_ppm
        cols["fans_commanded"][k] = r.fans_commanded
        cols["fans_running"][k] = r.fans_running
        cols["fans_started"][k] = r.fans_started
        cols["energy_kwh"][k] = r.energy_kwh
        cols["air_velocity"][k] = r.air_velocity_m_s
        cols["source_total"][k] = r.pollutant_source_ppm_s.sum()
        cols["reward"][k] = rew
    return EpisodeLog(**cols)
