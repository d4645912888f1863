"""Argument types shared by the command-line tools: a bad value is one argparse line, never a
traceback; and the ``NAME=VALUE`` parser of their ``--set`` / ``--plant-set`` flags."""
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


def parse_value(text: str):
    """A ``--set`` value as the parameter would hold it: ``true``/``false`` (any case) a bool,
    then an int, then a float, ``[a, b]`` a list of such values, anything else the text."""
    low = text.lower()
    if low in ("true", "false"):
        return low == "true"
    for cast in (int, float):
        try:
            return cast(text)
        except ValueError:
            pass
    if text.startswith("[") and text.endswith("]"):
        return [parse_value(v.strip()) for v in text[1:-1].split(",") if v.strip()]
    return text


def parse_pairs(items, flag: str) -> dict:
    """``NAME=VALUE`` items (a repeated ``flag``) as name -> parse_value(VALUE); a later item
    of one name wins. An item without ``=`` exits with a message naming ``flag``."""
    out = {}
    for item in items:
        if "=" not in item:
            raise SystemExit(f"{flag} {item!r}: expected NAME=VALUE")
        k, v = item.split("=", 1)
        out[k.strip()] = parse_value(v.strip())
    return out
