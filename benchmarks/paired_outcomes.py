"""Paired comparison of control evaluations on the same instances: each variant against a base.

Reads the per-instance outcomes that ``vcnode-app evaluate control --outcomes FILE.npz`` writes
(the same ``--instances`` and ``--seed``, so row i is the same pendulum in every file) and
prints, per start set and variant, the paired differences *base minus variant* of the mean
return and of both success rates, each with its standard error (the standard deviation of the
per-instance differences over √n), and whether the base is better by more than twice it
(the rule a shaping hook must pass to stay: "pays" when return or a success rate does).
Run: ``python benchmarks/paired_outcomes.py BASE.npz VARIANT.npz [VARIANT.npz ...] [--controller vcnode]``.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np


def paired(base: np.ndarray, other: np.ndarray) -> tuple[float, float]:
    """Mean and standard error of ``base - other`` over paired instances."""
    d = np.asarray(base, dtype=np.float64) - np.asarray(other, dtype=np.float64)
    return float(d.mean()), float(d.std(ddof=1) / np.sqrt(len(d)))


def compare(base: dict, other: dict, start: str, controller: str) -> dict[str, tuple[float, float]]:
    """``{"return", "cadm", "strict": (mean, se)}`` of base minus other for one start set."""
    key = f"{start}__{controller}__"
    if not np.array_equal(base["params"], other["params"]):
        raise SystemExit("the files hold different instances (params differ): compare runs of one --seed and --instances")
    return {m: paired(base[key + m], other[key + m]) for m in ("return", "cadm", "strict")}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("base")
    ap.add_argument("variants", nargs="+")
    ap.add_argument("--controller", default="vcnode")
    args = ap.parse_args()
    base = dict(np.load(args.base, allow_pickle=False))
    starts = sorted({k.split("__")[0] for k in base if k.endswith(f"__{args.controller}__return")})
    n = len(base["params"])
    print(f"base {args.base} ({n} instances); base minus variant, ± one standard error; "
          f"success differences in points")
    print(f"{'variant':34} {'start':6} {'return':>15} {'CaDM':>14} {'strict':>14}  pays")
    for path in args.variants:
        other = dict(np.load(path, allow_pickle=False))
        for start in starts:
            c = compare(base, other, start, args.controller)
            pays = any(mean > 2 * se for mean, se in c.values())
            cells = [f"{c['return'][0]:+7.2f} ± {c['return'][1]:4.2f}"] + [
                f"{100 * c[m][0]:+6.2f} ± {100 * c[m][1]:4.2f}" for m in ("cadm", "strict")]
            print(f"{Path(path).stem:34} {start:6} {cells[0]:>15} {cells[1]:>14} {cells[2]:>14}  {'yes' if pays else 'no'}")


if __name__ == "__main__":
    main()
