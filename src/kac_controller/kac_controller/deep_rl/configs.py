"""Hyper-parameters of the deep RL agents: frozen dataclasses declared with the project's
parameter vocabulary (:mod:`kac_ros_common.schema`).

Every field is a :func:`~kac_ros_common.schema.setting` with its description, unit, range or
choices, and ``runtime=True`` where a running agent may change it (``DQNConfig.lr`` and
``DQNConfig.eps_end``). :class:`~kac_ros_common.schema.Validated` checks types, ranges and
choices on construction; each class's ``_extra_checks`` adds what the schema does not cover:
``hidden`` has 1..8 integer widths, and the cross-field rules
(``batch_size <= replay_capacity``, ``eps_end <= eps_start``).
``kac_ros_common.schema.specs_of(DQNConfig, "dqn")`` lists the declared parameters.
"""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass

from kac_ros_common.schema import Validated, setting

#: Length range of ``hidden`` (number of hidden layers); each width is in the field's range.
HIDDEN_LAYERS = (1, 8)


class _AgentConfig(Validated):
    """Construction and the rules the schema does not cover."""

    def __post_init__(self) -> None:
        # a list for ``hidden`` is stored as a tuple so the config stays hashable / comparable
        if isinstance(self.hidden, list):
            object.__setattr__(self, "hidden", tuple(self.hidden))
        super().__post_init__()

    def _meta(self, name: str):
        return next(f.metadata for f in dataclasses.fields(self) if f.name == name)

    def _fail(self, name: str, problem: str) -> ValueError:
        """ValueError in the schema's format: ``Class.name = value <problem> (description)``."""
        return ValueError(f"{type(self).__name__}.{name} = {getattr(self, name)!r} {problem} "
                          f"({self._meta(name)['description']})")

    def _extra_checks(self) -> None:
        lo, hi = HIDDEN_LAYERS
        if (not isinstance(self.hidden, tuple) or not lo <= len(self.hidden) <= hi
                or any(isinstance(h, bool) or not isinstance(h, int) for h in self.hidden)):
            width = self._meta("hidden")
            raise self._fail("hidden", f"is invalid: must be {lo}..{hi} integer widths, each "
                                       f"in [{width['min']}, {width['max']}]")
        if self.batch_size > self.replay_capacity:
            raise self._fail("batch_size", "is out of range: valid range [1, replay_capacity = "
                                           f"{self.replay_capacity}]")


@dataclass(frozen=True)
class DQNConfig(_AgentConfig):
    """Hyper-parameters of :class:`~kac_controller.deep_rl.dqn.DQNAgent` (validated on
    construction).

    Defaults are chosen for a 5,000-step online budget (see docs/deep_rl.md).
    """

    hidden: tuple[int, ...] = setting((64, 64), "hidden layer widths of the Q-network",
                                      unit="neurons", min=1, max=1024)
    activation: str = setting("relu", "hidden-layer activation", choices=("relu", "tanh"))
    gamma: float = setting(0.95, "discount factor", min=0.0, max=0.9999)
    lr: float = setting(1e-3, "Adam learning rate", min=1e-7, max=1.0, runtime=True)
    adam_beta1: float = setting(0.9, "Adam first-moment decay", min=0.0, max=0.9999)
    adam_beta2: float = setting(0.999, "Adam second-moment decay", min=0.0, max=0.999999)
    adam_eps: float = setting(1e-8, "Adam denominator epsilon", min=1e-12, max=1.0)
    batch_size: int = setting(32, "minibatch size per update",
                              unit="transitions", min=1, max=4096)
    replay_capacity: int = setting(5000, "replay ring-buffer capacity", unit="transitions",
                                   min=1, max=10_000_000)
    learning_starts: int = setting(250, "warm-up: online steps stored before the first update "
                                   "(also >= batch_size transitions are needed)", unit="steps",
                                   min=0, max=10_000_000)
    updates_per_step: int = setting(1, "gradient updates per online step once learning",
                                    unit="updates", min=0, max=64)
    target_tau: float = setting(0.01, "target update weight: target <- (1-tau) target + tau "
                                "online; 1 = hard copy", min=1e-6, max=1.0)
    target_period: int = setting(1, "apply the target update every this many gradient updates "
                                 "(soft: tau 0.01, period 1; periodic hard: tau 1, period e.g. "
                                 "250)", unit="updates", min=1, max=1_000_000)
    n_step: int = setting(1, "n-step return length of the stored transitions (1 = standard "
                          "one-step DQN; 3-5 helps with the tunnel's lagged CO response)",
                          unit="steps", min=1, max=50)
    double: bool = setting(True, "Double DQN target (online argmax, target evaluation); "
                           "False = plain DQN")
    huber_delta: float = setting(1.0, "Huber loss threshold (on the scaled reward's TD error)",
                                 unit="scaled reward", min=1e-6, max=1e6)
    grad_clip_norm: float = setting(10.0, "global L2 gradient-norm clip; 0 disables",
                                    min=0.0, max=1e9)
    eps_start: float = setting(1.0, "epsilon-greedy: initial exploration rate", min=0.0,
                               max=1.0)
    eps_end: float = setting(0.05, "epsilon-greedy: final exploration rate (<= eps_start)",
                             min=0.0, max=1.0, runtime=True)
    eps_decay_steps: int = setting(2500, "online steps over which epsilon decays linearly "
                                   "from eps_start to eps_end", unit="steps", min=0,
                                   max=10_000_000)
    eps_eval: float = setting(0.0, "exploration rate when not training (evaluation mode)",
                              min=0.0, max=1.0)
    reward_scale: float = setting(1.0, "rewards are multiplied by this before learning",
                                  min=1e-9, max=1e9)
    out_init_scale: float = setting(0.1, "scale of the output-layer init (small initial Q)",
                                    min=1e-6, max=10.0)
    seed: int = setting(0, "seed of the agent's random generator", min=0, max=2**63 - 1)

    def _extra_checks(self) -> None:
        super()._extra_checks()
        if self.eps_end > self.eps_start:
            raise self._fail("eps_end", "is out of range: valid range [0, eps_start = "
                                        f"{self.eps_start!r}]")

