#!/usr/bin/env python3
"""The physical limit of the tunnel plant per episode (beyond the paper; tunnel_sim.limit).

For each traffic mode and evaluation seed: the all-fans episode (the exact lowest CO max) and
the receding-horizon foresight search for each price ``lam`` of a minute above 25 ppm. It knows
the future traffic and the plant: a bound for comparison, not a controller.

    python scripts/tunnel_limit.py --modes smooth realistic --seeds 1-10 \
        --out results/pareto/limit.json
    python scripts/tunnel_limit.py --only-caps --max-deltas 0.25 0.5 1.0 --modes smooth   # adds
        # the least energy holding the CO max within 0.25 / 0.5 / 1 ppm of the all-fans floor
    python scripts/tunnel_limit.py --only-causal --lams 4 6 10    # adds the same search without
        # foresight (traffic held, limit.causal_clone): a causal MPC with an exact plant model

Episodes run as Ray tasks (kac_tools.runs.sweep): ``--jobs`` at a time on a local Ray (default 1: in
this process, no Ray), or on a cluster with ``--ray-address``. Progress goes to stderr; the
result is one JSON file of per-episode metrics (last 500 steps).
"""
from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
for sub in ("src/tunnel_sim", "src/kac_controller", "src/kac_tools"):
    sys.path.insert(0, str(ROOT / sub))

from kac_tools.runs import sweep  # noqa: E402
from kac_tools.runs.sweep import seeds_arg  # noqa: E402
from kac_tools.experiments.tunnel_trials import limit_trial  # noqa: E402

LAMS = (3.0, 4.0, 5.0, 6.0, 7.0, 8.0, 10.0, 15.0, 30.0)


def run_trials(trials: list[tuple], args) -> list[dict]:
    """:func:`limit_trial` for each (what, mode, seed, value); results in the order given."""
    t0 = time.time()
    out: list = [None] * len(trials)
    try:
        for i, m in sweep.run(limit_trial, [t + (args.steps, args.horizon, args.excess_weight)
                                            for t in trials],
                              args.jobs, args.ray_address):
            out[i] = m
            what, mode, seed, value = trials[i]
            if what in ("foresight", "causal"):
                print(f"[{time.time() - t0:6.0f} s] {mode} seed {seed} {what} lam {value:g}: "
                      f"{m['energy_kwh']:.0f} kWh, {m['over_limit']:.1%} > 25 ppm, "
                      f"max {m['co_max']:.2f}", file=sys.stderr, flush=True)
            elif what == "cap":
                print(f"[{time.time() - t0:6.0f} s] {mode} seed {seed} cap floor+{value:g}: "
                      f"{m['energy_kwh']:.0f} kWh, max {m['co_max']:.2f} (cap "
                      f"{m['cap_ppm']:.2f})", file=sys.stderr, flush=True)
    finally:
        sweep.shutdown()
    return out


def _price_key(lam: float, args) -> str:
    """The JSON key of a price: "LAM", or "LAM, excess W" with a non-default excess weight."""
    return str(lam) if args.excess_weight == 0.5 else f"{lam}, excess {args.excess_weight:g}"


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--modes", nargs="+", default=["smooth", "realistic"])
    p.add_argument("--seeds", type=seeds_arg, default=seeds_arg("1-10"))
    p.add_argument("--lams", type=float, nargs="+", default=list(LAMS),
                   help="price of a minute above 25 ppm [kWh]")
    p.add_argument("--steps", type=int, default=5000)
    p.add_argument("--horizon", type=int, default=10, help="search horizon [min]")
    p.add_argument("--excess-weight", type=float, default=0.5,
                   help="price of each ppm above 25 ppm as a share of --lams' price of a minute "
                        "above (foresight and causal searches); a value other than 0.5 is kept "
                        "in --out as 'LAM, excess W'")
    p.add_argument("--max-deltas", type=float, nargs="*", default=[],
                   help="also search for the least energy holding the CO max within this many "
                        "ppm of the episode's all-fans floor (price 30 kWh per minute above the "
                        "cap plus 300 kWh per ppm above it); written to --out as 'cap'")
    p.add_argument("--only-caps", action="store_true",
                   help="run only the --max-deltas searches and merge them into --out")
    p.add_argument("--only-causal", action="store_true",
                   help="run only the search without foresight (traffic held, natural pressure "
                        "relaxing to its mean) for --lams and merge it into --out as 'causal'")
    p.add_argument("--out", default=str(ROOT / "results/pareto/limit.json"))
    sweep.add_arguments(p)
    p.set_defaults(jobs=1)
    args = p.parse_args(argv)
    out = {"steps": args.steps, "horizon": args.horizon, "modes": {}}
    if args.only_caps or args.only_causal:   # merged into --out if it exists
        what, values = ("cap", args.max_deltas) if args.only_caps else ("causal", args.lams)
        if Path(args.out).exists():
            out = json.loads(Path(args.out).read_text())
        for mode in args.modes:
            out["modes"].setdefault(mode, {}).setdefault(what, {})
        trials = [(what, mode, seed, v) for mode in args.modes for seed in args.seeds
                  for v in values]
        for (_, mode, seed, v), m in zip(trials, run_trials(trials, args)):
            key = str(v) if what == "cap" else _price_key(v, args)
            out["modes"][mode][what].setdefault(key, {})[str(seed)] = m
        Path(args.out).parent.mkdir(parents=True, exist_ok=True)
        Path(args.out).write_text(json.dumps(out, indent=1))
        print(f"wrote {args.out}", file=sys.stderr)
        return 0
    trials = []
    for mode in args.modes:
        for seed in args.seeds:
            trials.append(("all_fans", mode, seed, None))
            trials += [("foresight", mode, seed, lam) for lam in args.lams]
    results = run_trials(trials, args)
    for mode in args.modes:
        out["modes"][mode] = {"all_fans": {}, "foresight": {_price_key(lam, args): {}
                                                            for lam in args.lams}}
    for (what, mode, seed, value), m in zip(trials, results):
        res = out["modes"][mode]
        if what == "all_fans":
            res["all_fans"][str(seed)] = m
        else:
            res["foresight"][_price_key(value, args)][str(seed)] = m
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out).write_text(json.dumps(out, indent=1))
    print(f"wrote {args.out}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
