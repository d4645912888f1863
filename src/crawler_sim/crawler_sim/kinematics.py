"""Quasi-static kinematics and contact of the two-link crawler (no masses, no rclpy).

Body frame (origin at the heel H, the rear-bottom corner of the body; x forward, z up)::

    tip(q) = S + l1 (cos q1, sin q1) + l2 (cos(q1 + q2), sin(q1 + q2)),   S = (L, h)

with L = body_length, h = body_height (shoulder at the front-top corner), l1 = arm_length,
l2 = hand_length, q1 the arm angle from the body x axis and q2 the hand angle relative to the
arm. Write tip(q) = (p_x, p_z).

Contact rule (the CS188 crawler's rule, made exact):

- The heel always rests on the ground (z = 0); the body can only pitch nose-up about it and
  slide along the ground.
- The tip is *grounded* iff p_z(q) <= 0, i.e. iff it would be at or below the ground with the
  body flat. Then the body pitches about the heel by phi(q) = atan2(-p_z, p_x) so that the tip
  lies exactly on the ground, at a distance d(q) = |tip(q)| = sqrt(p_x^2 + p_z^2) in front of
  the heel. Otherwise the body lies flat (phi = 0) and the tip is in the air at height p_z.
- A grounded tip does not slip: its world x, heel_x + d(q), is constant while it stays
  grounded, so the heel (and the body with it) moves by -delta d. A tip in the air exerts
  nothing on the ground, so the body does not move.

Within a control step both joints move at constant rate from q0 to q0 + delta (delta clamped
at the joint limits), q(s) = q0 + s delta for s in [0, 1]. The body's displacement over the
step is therefore

    dx = sum over the grounded sub-intervals [a_k, b_k] of  d(q(a_k)) - d(q(b_k)),

exact once the touch-down / lift-off points (roots of f(s) = p_z(q(s))) are known. They are
found by certified subdivision: f'' is bounded by M = l1 delta1^2 + l2 (delta1 + delta2)^2, so
an interval of width w whose end values share a sign and exceed M w^2 / 8 in magnitude has no
root, and an interval with a sign change and |f'(mid)| > M w / 2 has exactly one (found by
Brent's method to ~1e-15). Nothing is missed, however tangential the touch.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import List, Tuple

import numpy as np
from scipy.optimize import brentq

from .config import CrawlerConfig

__all__ = ["Geometry", "SegmentResult", "tip_in_body", "pose", "segment", "trace_segment"]


@dataclass(frozen=True)
class Geometry:
    """The four lengths the kinematics need [m]."""

    body_length: float
    body_height: float
    arm_length: float
    hand_length: float

    @classmethod
    def from_config(cls, config: CrawlerConfig) -> "Geometry":
        return cls(config.body_length, config.body_height, config.arm_length, config.hand_length)


def tip_in_body(geom: Geometry, q1, q2):
    """Tip position (p_x, p_z) in the body frame [m]; q1, q2 scalars or arrays [rad]."""
    px = geom.body_length + geom.arm_length * np.cos(q1) + geom.hand_length * np.cos(q1 + q2)
    pz = geom.body_height + geom.arm_length * np.sin(q1) + geom.hand_length * np.sin(q1 + q2)
    return px, pz


def pose(geom: Geometry, q1, q2):
    """(contact, pitch phi [rad], tip distance ahead of the heel [m], tip height [m]).

    contact: p_z <= 0; phi = atan2(-p_z, p_x) when in contact else 0; tip distance ahead of the
    heel along the ground: d = |tip| in contact, p_x in the air; tip height: 0 in contact,
    p_z in the air. Vectorised over q1, q2.
    """
    px, pz = tip_in_body(geom, q1, q2)
    contact = pz <= 0.0
    phi = np.where(contact, np.arctan2(-pz, px), 0.0)
    ahead = np.where(contact, np.hypot(px, pz), px)
    height = np.where(contact, 0.0, pz)
    return contact, phi, ahead, height


@dataclass(frozen=True)
class SegmentResult:
    """Outcome of moving the joints linearly from q0 to q1 (one control step)."""

    displacement: float               # body (heel) displacement along the ground [m]
    intervals: Tuple[Tuple[float, float], ...]  # grounded sub-intervals [a, b] of s in [0, 1]
    events: Tuple[float, ...]         # touch-down / lift-off points s in (0, 1)
    contact_end: bool                 # tip grounded at s = 1


def _pz_along(geom: Geometry, q0, dq):
    l1, l2, h = geom.arm_length, geom.hand_length, geom.body_height
    a0, b0 = float(q0[0]), float(q0[0] + q0[1])
    da, db = float(dq[0]), float(dq[0] + dq[1])

    def f(s: float) -> float:
        return h + l1 * math.sin(a0 + s * da) + l2 * math.sin(b0 + s * db)

    def df(s: float) -> float:
        return l1 * da * math.cos(a0 + s * da) + l2 * db * math.cos(b0 + s * db)

    curvature = l1 * da * da + l2 * db * db
    return f, df, curvature


def _roots(f, df, m: float, n_initial: int) -> List[float]:
    """All roots of f in (0, 1) (certified subdivision, see module docstring)."""
    roots: List[float] = []
    grid = np.linspace(0.0, 1.0, n_initial + 1)
    vals = [f(float(s)) for s in grid]
    stack = [(float(grid[k]), float(grid[k + 1]), vals[k], vals[k + 1])
             for k in range(n_initial - 1, -1, -1)]
    while stack:
        a, b, fa, fb = stack.pop()
        w = b - a
        if fa == 0.0 and 0.0 < a:
            roots.append(a)
        if (fa > 0.0 and fb > 0.0) or (fa < 0.0 and fb < 0.0):
            if min(abs(fa), abs(fb)) > m * w * w / 8.0:
                continue                                   # certified root-free
        elif fa != 0.0 and fb != 0.0 and abs(df(0.5 * (a + b))) > m * w / 2.0:
            roots.append(brentq(f, a, b, xtol=1e-15, rtol=4 * np.finfo(float).eps))
            continue                                       # certified single root
        if w < 1e-12:
            if fa * fb < 0.0:
                roots.append(0.5 * (a + b))                # tangential crossing, resolved to 1e-12
            continue
        mid = 0.5 * (a + b)
        fm = f(mid)
        stack.append((mid, b, fm, fb))
        stack.append((a, mid, fa, fm))
    roots = sorted(r for r in roots if 0.0 < r < 1.0)
    # drop duplicates (a root exactly on a grid point can be reported twice)
    out: List[float] = []
    for r in roots:
        if not out or r - out[-1] > 1e-13:
            out.append(r)
    return out


def segment(geom: Geometry, q0, q1, n_initial: int = 8) -> SegmentResult:
    """Resolve one step: joints move linearly from q0 to q1 [rad]; see the module docstring."""
    q0 = np.asarray(q0, dtype=float)
    dq = np.asarray(q1, dtype=float) - q0
    f, df, m = _pz_along(geom, q0, dq)
    events = _roots(f, df, m, max(1, int(n_initial)))
    cuts = [0.0] + events + [1.0]
    intervals = []
    disp = 0.0

    def dist(s: float) -> float:
        q = q0 + s * dq
        px, pz = tip_in_body(geom, q[0], q[1])
        return math.hypot(float(px), float(pz)) if pz <= 0.0 else float(px)

    for a, b in zip(cuts[:-1], cuts[1:]):
        if b <= a:
            continue
        if f(0.5 * (a + b)) <= 0.0:            # grounded on (a, b)
            intervals.append((a, b))
            disp += dist(a) - dist(b)
    return SegmentResult(displacement=disp, intervals=tuple(intervals), events=tuple(events),
                         contact_end=bool(f(1.0) <= 0.0))


def trace_segment(geom: Geometry, q0, q1, n_points: int = 201, n_initial: int = 8):
    """Dense trace of one step for checking and plotting (world frame, heel starts at x = 0).

    Returns a dict of arrays over s = linspace(0, 1, n_points): ``s``, ``q`` (n, 2),
    ``heel_x`` (body displacement so far, from the exact grounded intervals), ``pitch``,
    ``contact``. The world tip position is heel + R(pitch) tip_in_body(q) with R the rotation
    by +pitch (nose up) about the y axis, which the caller may compute independently.
    """
    q0 = np.asarray(q0, dtype=float)
    dq = np.asarray(q1, dtype=float) - q0
    res = segment(geom, q0, q1, n_initial)
    s = np.linspace(0.0, 1.0, n_points)
    q = q0[None, :] + s[:, None] * dq[None, :]
    contact, phi, ahead, _ = pose(geom, q[:, 0], q[:, 1])
    heel = np.zeros_like(s)
    for k, sk in enumerate(s):
        x = 0.0
        for a, b in res.intervals:
            if sk <= a:
                break
            e = min(sk, b)
            qa, qe = q0 + a * dq, q0 + e * dq
            _, _, da, _ = pose(geom, qa[0], qa[1])
            _, _, de, _ = pose(geom, qe[0], qe[1])
            x += float(da) - float(de)
        heel[k] = x
    return {"s": s, "q": q, "heel_x": heel, "pitch": phi, "contact": contact,
            "displacement": res.displacement}
