"""Per-instance outcomes of a control evaluation: success by pendulum weight, and the raw table.

Where a controller fails depends on how heavy the pendulum is against the torque limit: the
peak gravity torque ``m·g·l/2`` (N·m; nominal 5, the torque limit 2) decides how many swings
a swing-up takes and how precisely a pendulum must arrive to be caught.

- :func:`by_gravity_torque`: success and return per bin of ``m·g·l/2``
  (``GRAVITY_TORQUE_EDGES``), the JSON's ``by_gravity_torque``.
- :func:`write_outcomes`: every instance's parameters, start states and, per start set and
  controller, its return, both success flags and failure mode, to an ``.npz`` (``--outcomes``), for any
  other breakdown.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from vcnode.data.generate import write_npz
from vcnode.evaluate.failure_modes import mode_fractions

#: bin edges of m·g·l/2 in N·m (the training distribution's range is about 0.3 to 20)
GRAVITY_TORQUE_EDGES = (0.0, 4.0, 5.0, 6.0, 8.0, float("inf"))


def gravity_torque(params: np.ndarray) -> np.ndarray:
    """Peak gravity torque ``m·g·l/2`` (N·m) of ``params (E, 3)`` = (g, m, l) -> ``(E,)``."""
    params = np.asarray(params, dtype=np.float64)
    return params[:, 0] * params[:, 1] * params[:, 2] / 2.0


def by_gravity_torque(params: np.ndarray, outcomes: dict[tuple[str, str], dict[str, np.ndarray]]
                      ) -> dict[str, dict[str, list[dict[str, Any]]]]:
    """``{start: {controller: [bin, ...]}}`` with one bin per interval of ``GRAVITY_TORQUE_EDGES``:
    ``{"lo", "hi" (N·m; null for no upper edge), "n", "success_cadm", "success_strict",
    "return_mean"}`` (fractions and return of the bin's instances; null where ``n`` is 0), and
    ``"modes"`` (:func:`vcnode.evaluate.failure_modes.mode_fractions`; null where ``n`` is 0)
    where the outcomes have them. ``outcomes[(start, controller)]`` holds per-instance
    ``returns``, ``cadm``, ``strict`` and optionally ``mode`` (E,)."""
    torque = gravity_torque(params)
    edges = GRAVITY_TORQUE_EDGES
    table: dict[str, dict[str, list[dict[str, Any]]]] = {}
    for (start, controller), m in outcomes.items():
        rows = []
        for lo, hi in zip(edges[:-1], edges[1:]):
            inside = (torque >= lo) & (torque < hi)
            n = int(inside.sum())

            def mean(key: str) -> float | None:
                return float(np.mean(m[key][inside])) if n else None

            row = {"lo": lo, "hi": hi if np.isfinite(hi) else None, "n": n,
                   "success_cadm": mean("cadm"), "success_strict": mean("strict"), "return_mean": mean("returns")}
            if "mode" in m:
                row["modes"] = mode_fractions(m["mode"][inside]) if n else None
            rows.append(row)
        table.setdefault(start, {})[controller] = rows
    return table


def write_outcomes(path: str | Path, params: np.ndarray, param_names: tuple[str, ...],
                   starts: dict[str, np.ndarray], outcomes: dict[tuple[str, str], dict[str, np.ndarray]]) -> Path:
    """Write the per-instance table to ``path`` (.npz, no pickle, checked beforehand by
    :func:`vcnode.data.generate.check_writable`; written to a temporary name and
    renamed, :func:`vcnode.data.generate.write_npz`). Arrays: ``params (E, P)``, ``param_names (P,)``, ``gravity_torque (E,)``,
    ``start_state__<start> (E, ds)``, and per start set and controller
    ``<start>__<controller>__return``, ``__cadm``, ``__strict`` (E,) and, where the outcomes
    have them, ``__mode`` (E,) strings (:mod:`vcnode.evaluate.failure_modes`). Returns the path."""
    path = Path(path)
    arrays: dict[str, np.ndarray] = {
        "params": np.asarray(params, dtype=np.float64),
        "param_names": np.array(param_names),
        "gravity_torque": gravity_torque(params),
    }
    for start, state in starts.items():
        arrays[f"start_state__{start}"] = np.asarray(state, dtype=np.float64)
    for (start, controller), m in outcomes.items():
        arrays[f"{start}__{controller}__return"] = np.asarray(m["returns"], dtype=np.float64)
        arrays[f"{start}__{controller}__cadm"] = np.asarray(m["cadm"], dtype=bool)
        arrays[f"{start}__{controller}__strict"] = np.asarray(m["strict"], dtype=bool)
        if "mode" in m:
            arrays[f"{start}__{controller}__mode"] = np.asarray(m["mode"])
    write_npz(path, arrays)
    return path


__all__ = ["GRAVITY_TORQUE_EDGES", "by_gravity_torque", "gravity_torque", "write_outcomes"]
