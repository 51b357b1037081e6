"""``vcnode-app record``: run the explorer's scenario without a browser and save a Rerun file.

Example: ``vcnode-app record --g 9.81 --m 1.0 --l 1.0 --seed 0 --mpc --out run.rrd``, then
``vcnode-app view run.rrd``. The identify-and-predict run (and with ``--mpc`` the swing-up)
is computed first; only then is ``--out`` written. A bad argument (checked before any work,
``--out``'s folder included) prints one ``error: --option: ...`` line and exits 2; a failed
run exits 1; either way any existing file is left alone. Nothing is sent anywhere: the
recording goes to the file only.
"""

from __future__ import annotations

import shlex
import sys
from pathlib import Path
from typing import Optional

import typer


def _render_frames(sim, states):
    """Offscreen camera images (T, h, w, 3) of the simulator posed at each (θ, θ̇) of ``states``."""
    import numpy as np

    frames = []
    for state in states:
        sim.reset(np.asarray(state, dtype=np.float64))
        frames.append(sim.render())
    sim.close()
    return np.stack(frames)


def register(cli: typer.Typer) -> None:
    """Add the ``record`` subcommand to ``cli``."""

    @cli.command("record")
    def record(
        g: float = typer.Option(10.0, "--g", help="Gravity in m/s²."),
        m: float = typer.Option(1.0, "--m", help="Mass of the rod in kg."),
        l: float = typer.Option(1.0, "--l", help="Length of the rod in m."),  # noqa: E741
        seed: int = typer.Option(0, min=0, max=2**31 - 1, help="Seed of the start state and both Perlin torque sequences."),
        mpc: bool = typer.Option(False, "--mpc", help="Also run the MPC swing-up and record it."),
        mpc_steps: int = typer.Option(200, min=31, max=400, help="Closed-loop steps of --mpc (the first 30 excite)."),
        model: Optional[Path] = typer.Option(None, help="Checkpoint folder (default: the shipped MuJoCo-pendulum model)."),
        samples: int = typer.Option(16, min=0, max=64, help="Posterior samples for the band and the eigenvalue cloud."),
        solver: str = typer.Option("exact", help="Prediction solver: exact, rk4, euler or dopri5."),
        camera: bool = typer.Option(True, "--camera/--no-camera", help="Record MuJoCo camera images."),
        out: Optional[Path] = typer.Option(None, "--out", "-o", help="Output .rrd file (required)."),
    ) -> None:
        """Record one identify-and-predict run (and optionally MPC) into a .rrd file."""
        from app.commands.errors import bad_argument, failed
        from vcnode.recording.log_eval import check_eval_path
        from vcnode.recording.session import RecordingError

        def fail(message: str) -> None:
            failed(message)

        if out is None:
            bad_argument("FILE.rrd is required", "--out")
        try:  # a .rrd in an existing folder this process can write (probed): before any work
            path = check_eval_path(out)
        except RecordingError as exc:
            bad_argument(str(exc), "--out")
        from app.scenario import SOLVERS
        from vcnode.systems.mujoco_pendulum import check_params

        for name, value in (("--g", g), ("--m", m), ("--l", l)):
            try:  # before the heavy imports: bad parameters fail fast
                check_params([value if name == "--g" else 10.0, value if name == "--m" else 1.0,
                              value if name == "--l" else 1.0])
            except ValueError as exc:
                bad_argument(str(exc), name)
        if solver not in SOLVERS:
            bad_argument(f"unknown solver {solver!r}; choose one of {', '.join(SOLVERS)}", "--solver")
        if model is not None and not Path(model).is_dir():
            bad_argument(f"cannot load the model: {str(model)!r}: checkpoint directory not found", "--model")

        from app.settings import DEFAULT_MODEL
        from vcnode.models.checkpoint import CheckpointError, load_checkpoint
        from vcnode.models.predictor import Predictor
        from vcnode.recording.log import log_identify_run
        from vcnode.recording.session import close_recording, open_recording
        from app.scenario import run_identify
        from vcnode.systems.mujoco_pendulum import MujocoPendulumSim

        model_dir = Path(model) if model is not None else DEFAULT_MODEL
        try:
            loaded = load_checkpoint(model_dir)
        except CheckpointError as exc:
            bad_argument(f"cannot load the model: {exc}", "--model")
        predictor = Predictor(loaded)
        try:
            sim = MujocoPendulumSim(mode="compatible")
            result = run_identify(predictor, sim, g, m, l, seed=seed, solver=solver, samples=samples)
            mpc_result = None
            if mpc:
                from app.scenario import run_mpc

                mpc_result = run_mpc(predictor, sim, g, m, l, seed=seed, steps=mpc_steps)
        except ValueError as exc:
            fail(str(exc))
        frames = None
        if camera:
            import numpy as np

            states = np.concatenate([result.window_state, result.state0[None], result.truth_state])
            try:
                frames = _render_frames(MujocoPendulumSim(mode="compatible", params=(g, m, l)), states)
            except Exception as exc:  # no EGL/OSMesa: record without images
                typer.echo(f"warning: no camera images ({type(exc).__name__}: {exc})", err=True)

        run_info = {
            "g": g, "m": m, "l": l, "seed": seed, "solver": solver, "samples": samples,
            "model": str(model_dir), "mpc": mpc, "command": shlex.join(["vcnode-app", *sys.argv[1:]]),
            "card": loaded.card,
        }
        try:
            rec = open_recording(path, "vcnode", run_info)
        except RecordingError as exc:
            fail(str(exc))
        try:
            log_identify_run(rec, result, frames=frames)
            if mpc_result is not None:
                from vcnode.recording.log import log_mpc_run

                log_mpc_run(rec, mpc_result)
        finally:
            close_recording(rec)
        omega = "none" if result.identified_frequency is None else f"{result.identified_frequency:.3f}"
        typer.echo(f"wrote {path}: identified ω {omega} rad/s vs true {result.true_frequency:.3f} rad/s, "
                   f"RMSE θ {result.rmse_theta:.3f} rad" + (" + MPC" if mpc_result is not None else ""))
