"""Jet-fan allocator: the controller sets the count, the allocator chooses the fans.

Rules (applied at the start of every control step, before the step's physics):

* The requested count is clipped to ``[0, n_fans]``.
* More fans requested: start the idle fans that may start (idle for at least
  ``min_off_s``) with the fewest run-hours (ties: lowest index).
* Fewer fans requested: stop the running fans that may stop (running for at least
  ``min_on_s``) with the most run-hours (ties: lowest index).
* **Conflict policy: minimum on/off times are hard constraints and win over the command.** If
  not enough fans may start (stop), the allocator starts (stops) as many as it may and the
  running count differs from the command (``fans_running`` vs ``fans_commanded`` in the step
  result). The shortfall is not carried over: every step takes its command afresh, so a
  persistent command is met as soon as the locks expire (within ``max(min_on_s, min_off_s)``).
  Because a fan is only started when more fans are asked for and only stopped when fewer are
  asked for, fans never start and stop on their own except by rotation.
* Rotation (even use): checked every ``rotation_check_steps`` steps when the count is unchanged:
  if the running fan with the most run-hours (that may stop) has more than
  ``rotation_threshold_h`` more run-hours than the idle fan with the fewest (that may start), the
  two are swapped (one swap per check). A swap is a start and pays the start-up surcharge.
  ``rotation_threshold_h = 0`` disables rotation.

Right after ``reset`` every fan is unlocked (as if it had been in its state for a long time)
and has zero run-hours. Time is kept lazily (per-fan time of the last switch), so a step without
switching costs almost nothing.
"""
from __future__ import annotations

import numpy as np


class JetFanAllocator:
    def __init__(self, n_fans: int, min_on_s: float, min_off_s: float, step_s: float,
                 rotation_threshold_h: float = 0.0, rotation_check_steps: int = 10):
        self.n = int(n_fans)
        self.min_on_s = float(min_on_s)
        self.min_off_s = float(min_off_s)
        self.step_s = float(step_s)
        self.step_h = self.step_s / 3600.0
        self.rotation_threshold_h = float(rotation_threshold_h)
        self.rotation_check_steps = max(1, int(rotation_check_steps))
        self.running = np.zeros(self.n, bool)
        self._switch_k = np.zeros(self.n)      # step count at the last switch
        self._offset_s = np.zeros(self.n)      # extra time in state (1e12 until first switch)
        self._hours_base = np.zeros(self.n)    # run-hours up to the last switch
        self.starts = np.zeros(self.n, np.int64)
        self.stops = np.zeros(self.n, np.int64)
        self.n_running = 0
        self.k = 0                              # steps allocated so far

    def reset(self, n_running: int) -> None:
        """All fans unlocked and unused; fans 0..n_running-1 running (no start counted)."""
        self.running[:] = False
        self.running[:int(n_running)] = True
        self._switch_k[:] = 0.0
        self._offset_s[:] = 1e12
        self._hours_base[:] = 0.0
        self.starts[:] = 0
        self.stops[:] = 0
        self.n_running = int(n_running)
        self.k = 0

    # -------------------------------------------------------------------------------------
    @property
    def time_in_state_s(self) -> np.ndarray:
        """Seconds each fan has been in its current state (on or off) so far."""
        return (self.k - self._switch_k) * self.step_s + self._offset_s

    @property
    def run_hours(self) -> np.ndarray:
        """Run-hours of each fan so far [h]."""
        return self._hours_base + self.running * ((self.k - self._switch_k) * self.step_h)

    def _switch(self, idx: np.ndarray, hours: np.ndarray) -> None:
        self._hours_base[idx] = hours[idx]
        self._switch_k[idx] = self.k
        self._offset_s[idx] = 0.0
        self.running[idx] = ~self.running[idx]

    def _pick(self, cand: np.ndarray, k: int, hours: np.ndarray, most: bool) -> np.ndarray:
        idx = np.flatnonzero(cand)
        if k >= idx.size:
            return idx
        h = hours[idx]
        order = np.lexsort((idx, -h if most else h))
        return idx[order[:k]]

    def allocate(self, requested: int) -> tuple[int, int]:
        """Set the fans for the next step; returns (running, started). Advances one step."""
        req = min(max(int(requested), 0), self.n)
        started = 0
        nr = self.n_running
        if req != nr:
            t = self.time_in_state_s
            hours = self.run_hours
            if req > nr:
                on = self._pick(~self.running & (t >= self.min_off_s), req - nr, hours, False)
                if on.size:
                    self._switch(on, hours)
                    self.starts[on] += 1
                    started = int(on.size)
                    self.n_running = nr + started
            else:
                off = self._pick(self.running & (t >= self.min_on_s), nr - req, hours, True)
                if off.size:
                    self._switch(off, hours)
                    self.stops[off] += 1
                    self.n_running = nr - int(off.size)
        elif (self.rotation_threshold_h > 0.0 and 0 < nr < self.n
              and self.k % self.rotation_check_steps == 0):
            t = self.time_in_state_s
            hours = self.run_hours
            hs = np.where(self.running & (t >= self.min_on_s), hours, -np.inf)
            hi = np.where(~self.running & (t >= self.min_off_s), hours, np.inf)
            i = int(np.argmax(hs))
            j = int(np.argmin(hi))
            if hs[i] - hi[j] > self.rotation_threshold_h:
                pair = np.array([i, j])
                self._switch(pair, hours)
                self.stops[i] += 1
                self.starts[j] += 1
                started = 1
        self.k += 1
        return self.n_running, started
