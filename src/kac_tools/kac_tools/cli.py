"""Argument types shared by the command-line tools: a bad value is one argparse line, never a
traceback."""
from __future__ import annotations

import argparse
import math


def positive_int(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a whole number") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"{value} must be >= 1")
    return value


def _number(text: str, ok, rule: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number") from None
    if not (math.isfinite(value) and ok(value)):
        raise argparse.ArgumentTypeError(f"{value} must be a finite number {rule}")
    return value


def positive_float(text: str) -> float:
    return _number(text, lambda v: v > 0, "> 0")


def nonneg_float(text: str) -> float:
    return _number(text, lambda v: v >= 0, ">= 0")
