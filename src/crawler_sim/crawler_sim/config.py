"""Configuration of the two-link crawling robot plant (a frozen, validated dataclass).

Every field is declared with ``kac_ros_common.schema.setting``: description, unit, the closed
range it must lie in (validated here, and the range a ROS node puts into its
ParameterDescriptor), and ``runtime=True`` for the fields that may change between steps
(sensor noise, step duration); the structural ones (geometry, limits, lattice) are read-only
in a running node.

``CrawlerConfig()`` is the default model documented in docs/crawler.md: the UC Berkeley CS188
crawler's proportions (body 80 x 40, arm 60, hand 40 pixels) scaled to SI units at
2.5 mm per pixel, the CS188 joint ranges (arm [-pi/6, pi/6], hand [-5 pi/6, 0]) with the hand
angle measured *relative to the arm*, and the 9 x 13 joint lattice of CS188's discretisation.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from kac_ros_common.schema import Validated, setting

__all__ = ["CrawlerConfig"]

# Relative tolerance for "this angle is a lattice point".
_LATTICE_TOL = 1e-9


@dataclass(frozen=True)
class CrawlerConfig(Validated):
    """Geometry, joint limits, joint lattice, sensor noise and timing of the crawler.

    Frames (docs/crawler.md): body frame origin at the heel (rear-bottom corner of the body,
    which always rests on the ground), x forward along the body's underside, z up. The arm's
    shoulder joint sits at the front-top corner (body_length, body_height). The arm angle q1 is
    measured from the body x axis, the hand angle q2 from the arm (relative), both positive
    counter-clockwise seen with x to the right and z up (i.e. positive = tip up).
    """

    body_length: float = setting(0.20, "body length, heel to front edge", unit="m", min=0.01,
                                 max=5.0)
    body_height: float = setting(0.10, "body height, underside to shoulder joint", unit="m",
                                 min=0.005, max=5.0)
    arm_length: float = setting(0.15, "arm link length, shoulder to elbow", unit="m", min=0.005,
                                max=5.0)
    hand_length: float = setting(0.10, "hand link length, elbow to tip", unit="m", min=0.005,
                                 max=5.0)
    arm_angle_min: float = setting(-math.pi / 6, "lower arm joint limit, from the body x axis",
                                   unit="rad", min=-math.pi / 2, max=math.pi / 2)
    arm_angle_max: float = setting(math.pi / 6, "upper arm joint limit, from the body x axis",
                                   unit="rad", min=-math.pi / 2, max=math.pi / 2)
    hand_angle_min: float = setting(-5 * math.pi / 6, "lower hand joint limit, relative to the "
                                    "arm", unit="rad", min=-math.pi, max=math.pi)
    hand_angle_max: float = setting(0.0, "upper hand joint limit, relative to the arm", unit="rad",
                                    min=-math.pi, max=math.pi)
    arm_levels: int = setting(9, "arm joint lattice positions, limits included (increment = "
                              "range/(levels-1))", min=2, max=361)
    hand_levels: int = setting(13, "hand joint lattice positions, limits included", min=2, max=361)
    initial_arm_angle: float = setting(0.0, "arm angle after reset (a lattice point)", unit="rad",
                                       min=-math.pi / 2, max=math.pi / 2)
    initial_hand_angle: float = setting(0.0, "hand angle after reset (a lattice point)",
                                        unit="rad", min=-math.pi, max=math.pi)
    substeps: int = setting(8, "initial uniform sub-steps per step for contact-event search",
                            min=1, max=10000)
    angle_noise_std: float = setting(0.0, "std of Gaussian noise on the reported joint angles",
                                     unit="rad", min=0.0, max=1.0, runtime=True)
    step_duration: float = setting(1.0, "plant time of one control step", unit="s", min=1e-3,
                                   max=3600.0, runtime=True)

    def _extra_checks(self) -> None:
        """The cross-field rules (type and range are checked by ``schema.validate``)."""
        self._check_pair("arm_angle_min", "arm_angle_max")
        self._check_pair("hand_angle_min", "hand_angle_max")
        self._check_on_lattice("initial_arm_angle", self.arm_angle_min, self.arm_angle_max,
                               self.arm_levels)
        self._check_on_lattice("initial_hand_angle", self.hand_angle_min, self.hand_angle_max,
                               self.hand_levels)
        self._check_geometry()

    # -- cross-field checks -------------------------------------------------------------------
    def _check_pair(self, lo_name: str, hi_name: str) -> None:
        lo, hi = getattr(self, lo_name), getattr(self, hi_name)
        if not lo < hi:
            raise ValueError(f"CrawlerConfig.{lo_name} = {lo!r} must be < {hi_name} = {hi!r}")

    def _check_on_lattice(self, name: str, lo: float, hi: float, levels: int) -> None:
        value = getattr(self, name)
        if not lo <= value <= hi:
            raise ValueError(f"CrawlerConfig.{name} = {value!r}: outside the joint range "
                             f"[{lo!r}, {hi!r}]")
        k = (value - lo) / (hi - lo) * (levels - 1)
        if abs(k - round(k)) > _LATTICE_TOL * max(1.0, levels):
            raise ValueError(f"CrawlerConfig.{name} = {value!r}: not a lattice point of "
                             f"[{lo!r}, {hi!r}] with {levels} levels (index {k:.6g})")

    def _check_geometry(self) -> None:
        """The model's assumptions must hold over the whole joint box (dense grid check).

        1. The tip stays in front of the heel (tip x > 0 in the body frame), so a grounded tip
           pitches the body nose-up about the heel and the pitch is well defined.
        2. With the body pitched so that the tip is on the ground, the elbow stays above the
           ground (only the tip and the heel touch it).
        3. Statically stable: the body's centre (body_length/2, body_height/2) stays in front of
           the heel at the largest pitch, so the body's weight keeps the heel down.
        """
        n = 181
        q1 = np.linspace(self.arm_angle_min, self.arm_angle_max, n)[:, None]
        q2 = np.linspace(self.hand_angle_min, self.hand_angle_max, n)[None, :]
        ex = self.body_length + self.arm_length * np.cos(q1)
        ez = self.body_height + self.arm_length * np.sin(q1)
        px = ex + self.hand_length * np.cos(q1 + q2)
        pz = ez + self.hand_length * np.sin(q1 + q2)
        if np.min(px) <= 0.0:
            raise ValueError(
                "CrawlerConfig: the tip can reach behind the heel (tip x <= 0 in the body frame) "
                f"with body_length={self.body_length}, arm_length={self.arm_length}, "
                f"hand_length={self.hand_length} and the joint ranges; shorten the hand or "
                "narrow the ranges")
        pitch = np.where(pz < 0.0, np.arctan2(-pz, px), 0.0)
        elbow_z = np.sin(pitch) * ex + np.cos(pitch) * np.broadcast_to(ez, pitch.shape)
        if np.min(elbow_z) < 0.0:
            raise ValueError(
                "CrawlerConfig: the elbow can go below the ground while the tip is grounded "
                f"(arm_length={self.arm_length}, body_height={self.body_height}, "
                f"arm_angle_min={self.arm_angle_min}); shorten the arm or raise arm_angle_min")
        phi = float(np.max(pitch))
        com_x = 0.5 * self.body_length * math.cos(phi) - 0.5 * self.body_height * math.sin(phi)
        if com_x <= 0.0:
            raise ValueError(
                f"CrawlerConfig: at the largest pitch ({phi:.3f} rad) the body's centre is behind "
                "the heel (statically unstable); reduce hand_length/arm_length or body_height")

    # -- derived quantities -------------------------------------------------------------------
    @property
    def arm_increment(self) -> float:
        """Arm joint increment per step [rad]."""
        return (self.arm_angle_max - self.arm_angle_min) / (self.arm_levels - 1)

    @property
    def hand_increment(self) -> float:
        """Hand joint increment per step [rad]."""
        return (self.hand_angle_max - self.hand_angle_min) / (self.hand_levels - 1)

    @property
    def n_states(self) -> int:
        """Number of joint lattice states (arm_levels * hand_levels)."""
        return self.arm_levels * self.hand_levels

    @property
    def initial_index(self) -> tuple:
        """Lattice indices (i_arm, j_hand) of the reset state."""
        i = round((self.initial_arm_angle - self.arm_angle_min) / self.arm_increment)
        j = round((self.initial_hand_angle - self.hand_angle_min) / self.hand_increment)
        return int(i), int(j)
