"""Which pendulums fail, per weight and rate: tables from ``evaluate control --outcomes`` files.

Reads one or more outcome files of the same instances (same ``--instances`` and ``--seed``;
checked), for example the learned controller's and the references' N = 10,000 runs. Prints,
per start set and controller, for each bin of the peak gravity torque m·g·l/2 (N·m: 0–4, 4–8,
8+) and each tercile of g/l (the rate of the dynamics, rad²/s²; edges are the terciles of the
4–8 N·m instances, applied to every bin): CaDM success / over the top / fell back, in % of the
cell's episodes (``vcnode/evaluate/failure_modes.py``). The references in the same files are
the baseline. Then, per start set, how the first controller's failures (CaDM's rule) overlap
with the others': how many the others all hold, how many all fail.
Run: ``python benchmarks/bench_by_rate.py LEARNED.npz REFERENCES.npz`` (the references' file of
seed 0 at N = 10,000 is ``docs/results/outcomes-10000-seed0-references.npz``).
"""

from __future__ import annotations

import argparse

import numpy as np

BINS = ((0.0, 4.0), (4.0, 8.0), (8.0, np.inf))


def load(paths: list[str]) -> tuple[dict[str, np.ndarray], np.ndarray, np.ndarray]:
    """The outcome arrays of all files merged (``start__controller__field``), params (N, 3) and
    gravity torque (N,); raises ``SystemExit`` when the files hold different instances."""
    merged: dict[str, np.ndarray] = {}
    params = torque = None
    for path in paths:
        f = np.load(path, allow_pickle=False)
        if params is None:
            params, torque = f["params"], f["gravity_torque"]
        elif not np.array_equal(params, f["params"]):
            raise SystemExit(f"{path} holds other instances than {paths[0]}")
        merged.update({k: f[k] for k in f.files if k.count("__") == 2})
    return merged, params, torque


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("outcomes", nargs="+", help="outcome .npz files of the same instances")
    args = ap.parse_args()
    out, params, torque = load(args.outcomes)
    rate = params[:, 0] / params[:, 2]
    mid = (torque >= 4.0) & (torque < 8.0)
    e1, e2 = np.quantile(rate[mid], [1 / 3, 2 / 3])
    terciles = ((0.0, e1), (e1, e2), (e2, np.inf))
    # in the order of the files and their arrays (the first file's controller first), gym starts first
    runs = sorted(dict.fromkeys(k.rsplit("__", 1)[0] for k in out), key=lambda r: r.split("__")[0] != "gym")
    print(f"{len(params)} instances; g/l terciles at {e1:.2f} and {e2:.2f} rad²/s²")
    print("CaDM success / over the top / fell back, % of the cell")
    print(f"{'start':5s} {'controller':11s} {'m·g·l/2':7s} | {'slow':>18s} | {'near nominal':>18s} | {'fast':>18s}")
    for run in runs:
        start, controller = run.split("__")
        cadm, mode = out[run + "__cadm"].astype(bool), out[run + "__mode"]
        for lo, hi in BINS:
            cells = []
            for a, b in terciles:
                k = (torque >= lo) & (torque < hi) & (rate >= a) & (rate < b)
                cells.append(f"{100 * cadm[k].mean():5.1f} / {100 * np.mean(mode[k] == 'over_the_top'):4.1f} / "
                             f"{100 * np.mean(mode[k] == 'fell_back'):4.1f}")
            label = f"{lo:g}–{hi:g}" if np.isfinite(hi) else f"{lo:g}+"
            print(f"{start:5s} {controller:11s} {label:7s} | " + " | ".join(cells))
    for start in ("gym", "down"):
        mine = [r for r in runs if r.startswith(start + "__")]
        if len(mine) < 2:
            continue
        first, others = mine[0], mine[1:]
        failed = ~out[first + "__cadm"].astype(bool)
        others_hold = np.all([out[r + "__cadm"].astype(bool) for r in others], axis=0)
        others_fail = np.all([~out[r + "__cadm"].astype(bool) for r in others], axis=0)
        print(f"{start}: {first.split('__')[1]} fails {failed.sum()}; of them the others "
              f"({', '.join(r.split('__')[1] for r in others)}) all hold {(failed & others_hold).sum()}, all fail "
              f"{(failed & others_fail).sum()}; it holds {(~failed & ~others_hold).sum()} that one of them fails")


if __name__ == "__main__":
    main()
