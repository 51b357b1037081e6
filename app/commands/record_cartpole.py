"""``vcnode-app record --system cartpole``: the explorer's cart-pole run without a browser, saved
to a Rerun file with the explorer's cart-pole layout and blueprint
(:data:`vcnode.recording.cartpole.CARTPOLE`).

Example: ``vcnode-app record --system cartpole --g 9.8 --m-cart 1.0 --m-pole 0.1 --l 0.5 --seed 0
--mpc --out cartpole.rrd``. The identify-and-predict run (:func:`app.scenario.run_cartpole_identify`:
CartPole's ``random`` start, 30 + 30 steps of seeded Perlin forces through the ``track``
feedback) and with ``--mpc`` the swing-up (:func:`app.scenario.run_cartpole_mpc`, the learned MPC
from hanging down, 30 excitation steps) beside the same episode on the true parameters (the
explorer's reference, energy-based swing-up + LQR) are computed first; only then is ``--out``
written. ``l`` is the pole's *half*-length, as in Gymnasium. The last line says the outcome.
"""

from __future__ import annotations

import shlex
import sys
from collections.abc import Callable
from pathlib import Path

import typer

#: closed-loop steps of ``--mpc`` for the cart-pole: the default (``CartPole-v1``'s 500) and the range
MPC_STEPS = 500
MPC_STEPS_RANGE = (100, 1000)


def check_cartpole_options(params: dict[str, float], mpc_steps: int | None) -> int:
    """Validate the cart-pole's parameters (each against the MuJoCo cart-pole's range, the
    others at their nominal values) and ``--mpc-steps`` (None: the default); a bad value exits 2
    naming its option. Returns the steps."""
    from app.commands.errors import bad_argument
    from app.scenario import CARTPOLE_NOMINAL, CARTPOLE_PARAMS
    from vcnode.systems.mujoco_cartpole import check_params

    for name in CARTPOLE_PARAMS:
        values = [params[k] if k == name else CARTPOLE_NOMINAL[k] for k in CARTPOLE_PARAMS]
        try:
            check_params(values)
        except ValueError as exc:
            bad_argument(str(exc), "--" + name.replace("_", "-"))
    steps = MPC_STEPS if mpc_steps is None else int(mpc_steps)
    low, high = MPC_STEPS_RANGE
    if not low <= steps <= high:
        bad_argument(f"the cart-pole's swing-up takes {low} to {high} steps (its success rule judges the last 100), "
                     f"got {steps}", "--mpc-steps")
    return steps


def load_cartpole_predictor(model: Path):
    """The cart-pole checkpoint ``model`` as a :class:`~vcnode.models.predictor.Predictor`; a
    missing, broken or non-cart-pole checkpoint exits 2 naming ``--model``."""
    from app.cartpole_backend import check_cartpole_model
    from app.commands.errors import bad_argument
    from vcnode.models.checkpoint import CheckpointError, load_checkpoint
    from vcnode.models.predictor import Predictor

    if not Path(model).is_dir():
        bad_argument(f"cannot load the model: {str(model)!r}: checkpoint directory not found", "--model")
    try:
        predictor = Predictor(load_checkpoint(model))
        check_cartpole_model(predictor)
    except (CheckpointError, ValueError) as exc:
        bad_argument(f"cannot load the model: {exc}", "--model")
    return predictor


def record_cartpole(path: Path, params: dict[str, float], *, seed: int, mpc: bool, mpc_steps: int, model: Path,
                    samples: int, solver: str, render: Callable | None = None) -> str:
    """Run and record (see the module docstring) into ``path`` (already checked); returns the
    outcome line. ``render(sim, states (T, 4)) -> (T, h, w, 3)``: the camera images of the true
    states (None: no images). A run that fails exits 1 with nothing written."""
    import numpy as np

    from app.commands.errors import failed
    from app.scenario import run_cartpole_identify, run_cartpole_mpc, run_cartpole_reference
    from app.scenario.cartpole_common import param_vector
    from app.views.cartpole_text import CARTPOLE_REFERENCE
    from vcnode.recording import layout as L
    from vcnode.recording.cartpole import CARTPOLE
    from vcnode.recording.session import RecordingError, close_recording, open_recording
    from vcnode.systems.mujoco_cartpole import MujocoCartPoleSim

    predictor = load_cartpole_predictor(model)
    try:
        sim = MujocoCartPoleSim(mode="compatible")
        result = run_cartpole_identify(predictor, sim, params, seed=seed, solver=solver, samples=samples)
        mpc_result = None
        if mpc:
            from tqdm import tqdm

            with tqdm(total=mpc_steps, desc="swing-up", unit="step", file=sys.stderr) as bar:
                mpc_result = run_cartpole_mpc(predictor, sim, params, seed=seed, steps=mpc_steps,
                                              on_progress=lambda _p: bar.update(1))
            mpc_result.reference = run_cartpole_reference(None, params, seed=seed, steps=mpc_steps,
                                                          controller=CARTPOLE_REFERENCE)
    except ValueError as exc:
        failed(str(exc))
    frames = None
    if render is not None:
        states = np.concatenate([result.window_state, result.state0[None], result.truth_state])
        try:
            frames = render(MujocoCartPoleSim(mode="compatible", params=tuple(param_vector(params))), states)
        except Exception as exc:  # no EGL/OSMesa: record without images
            typer.echo(f"warning: no camera images ({type(exc).__name__}: {exc})", err=True)
    run_info = {**params, "system": "cartpole", "seed": seed, "solver": solver, "samples": samples,
                "model": str(model), "mpc": mpc, "command": shlex.join(["vcnode-app", *sys.argv[1:]]),
                "card": predictor.loaded.card}
    try:
        rec = open_recording(path, "vcnode", run_info, timeline=L.MPC_STEP if mpc else L.STEP, family=CARTPOLE)
    except RecordingError as exc:
        failed(str(exc))
    try:
        CARTPOLE.log_identify(rec, result, 0, frames)
        if mpc_result is not None:
            CARTPOLE.log_mpc(rec, mpc_result, 0)
    finally:
        close_recording(rec)
    return cartpole_outcome(result, mpc_result)


def cartpole_outcome(result, mpc_result=None) -> str:
    """One line: the prediction's RMSE in x and θ and, for a swing-up, its success, cost and the
    true-dynamics reference's."""
    line = f"RMSE over the prediction x {result.rmse_x:.3f} m, θ {result.rmse_theta:.3f} rad"
    if mpc_result is None:
        return line
    verdict = lambda ok: "success" if ok else "no success"  # noqa: E731
    ref = mpc_result.reference
    against = "" if ref is None else (f", total cost {ref.total_cost:.1f} with the true dynamics "
                                      f"({ref.controller}, {verdict(ref.success)})")
    return (f"{line} + MPC swing-up: {verdict(mpc_result.success)}, inside the track "
            f"{'yes' if mpc_result.inside_track else 'no'}, total cost {mpc_result.total_cost:.1f}{against}")


__all__ = ["MPC_STEPS", "MPC_STEPS_RANGE", "cartpole_outcome", "check_cartpole_options", "load_cartpole_predictor",
           "record_cartpole"]
