"""One progress display for the tools: a status line on stderr.

On a terminal the line is rewritten in place (carriage return); otherwise (a log file, CI)
whole lines are written now and then, so the log stays readable. Two ways to feed it:

- ``update(episode, episodes, step, done_steps)``: an episode-and-step run (the ROS
  orchestrator); rate and ETA in steps/s from the first update (start-up is no rate), a line
  every 10 % of ``total_steps`` when not on a terminal.
- ``advance(done, text)``: any count of work items (trials, steps of a sweep); elapsed time and
  ETA in minutes from the display's creation, a line every ``every_s`` seconds (and at the
  end, or when ``force``) when not on a terminal.
"""
from __future__ import annotations

import sys
import time


class Progress:
    """One status line: carriage-return updates on a terminal, whole lines otherwise."""

    def __init__(self, label: str, total_steps: int, stream=sys.stderr):
        self.label, self.total, self.stream = label, total_steps, stream
        self.tty = stream.isatty()
        self._first = None          # (time, steps) of the first update: start-up is not a rate
        self._last_decile = -1
        self._t0 = time.monotonic()  # advance(): elapsed time counts from here [s]
        self._last_line = -1.0       # advance(): elapsed time of the last whole line [s]

    def rate(self, done_steps: int, now: float) -> float:
        """Steps per second since the first update (0 until there are two points)."""
        if self._first is None:
            self._first = (now, done_steps)
        t0, d0 = self._first
        return (done_steps - d0) / (now - t0) if now > t0 and done_steps > d0 else 0.0

    def update(self, episode: int, episodes: int, step: int, done_steps: int) -> None:
        """Episode ``episode`` (0-based) of ``episodes`` is at ``step``; ``done_steps`` of
        ``total_steps`` are done. Not on a terminal: a line per 10 % of the total."""
        rate = self.rate(done_steps, time.monotonic())
        eta = f"{(self.total - done_steps) / rate:,.0f} s" if rate > 0 else "?"
        text = (f"[{self.label}] episode {episode + 1}/{episodes} step {step} | "
                f"{done_steps}/{self.total} steps, {rate:,.0f} steps/s, ETA {eta}")
        if self.tty:
            self.stream.write("\r" + text.ljust(100))
            self.stream.flush()
        else:
            decile = int(10 * done_steps / max(1, self.total))
            if decile != self._last_decile:
                self._last_decile = decile
                self.stream.write(text + "\n")
                self.stream.flush()

    def advance(self, done: float, text: str = "", force: bool = False,
                every_s: float = 30.0) -> None:
        """``done`` of ``total_steps`` work items are done; ``text`` says what they are (and
        what the last one gave). Rate from the display's creation; not on a terminal a line
        at most every ``every_s`` seconds, at the end, or when ``force``."""
        elapsed = time.monotonic() - self._t0
        rate = done / elapsed if elapsed > 0 else 0.0
        eta = (self.total - done) / rate if rate > 0 else float("nan")
        line = (f"[{self.label}] {done:,.0f}/{self.total:,} {text} | {elapsed / 60:.1f} min, "
                f"ETA {eta / 60:.1f} min")
        if self.tty:
            self.stream.write("\r" + line.ljust(110))
        elif force or elapsed - self._last_line >= every_s or done >= self.total:
            self._last_line = elapsed
            self.stream.write(line + "\n")
        self.stream.flush()

    def finish(self) -> None:
        """End the line on a terminal (the next output starts on a line of its own)."""
        if self.tty:
            self.stream.write("\n")
