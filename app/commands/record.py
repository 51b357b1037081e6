"""``vcnode-app record``: run the explorer's scenario without a browser and save a Rerun file.

Example: ``vcnode-app record --g 9.81 --m 1.0 --l 1.0 --seed 0 --mpc --out run.rrd``, then
``vcnode-app view run.rrd``. The identify-and-predict run (and with ``--mpc`` the swing-up,
its first 30 steps excited by ``--excitation``, and the same swing-up solved with the true
dynamics, iLQR on the true g, m, l, each with a progress bar on stderr) is computed first;
only then is ``--out`` written. A file with ``--mpc`` opens on the MPC tab and its timeline;
the eigenvalue view is zoomed to hold λ* and the true pair. The last line says the outcome:
identified vs true ω, and for ``--mpc`` success by both rules (strict, CaDM), the total cost
and both returns (learned, iLQR). A bad argument (checked before any work,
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
        excitation: str = typer.Option("pump", help="Excitation of --mpc's first 30 steps: pump (energy pumping) "
                                                    "or perlin (the seed's Perlin torques)."),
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
        from vcnode.mpc.excitation import EXCITATIONS

        if excitation not in EXCITATIONS:
            bad_argument(f"unknown excitation {excitation!r}; choose one of {', '.join(EXCITATIONS)}", "--excitation")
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

                from tqdm import tqdm

                from app.scenario import run_reference

                with tqdm(total=mpc_steps, desc="swing-up", unit="step", file=sys.stderr) as bar:
                    mpc_result = run_mpc(predictor, sim, g, m, l, seed=seed, steps=mpc_steps, excitation=excitation,
                                         on_progress=lambda _p: bar.update(1))
                with tqdm(total=mpc_steps, desc="true dynamics (iLQR)", unit="step", file=sys.stderr) as bar:
                    mpc_result.reference = run_reference(sim, g, m, l, seed=seed, steps=mpc_steps,
                                                         excitation=excitation, on_step=lambda _t: bar.update(1))
        except ValueError as exc:
            fail(str(exc))
        import numpy as np

        frames = None
        if camera:
            states = np.concatenate([result.window_state, result.state0[None], result.truth_state])
            try:
                frames = _render_frames(MujocoPendulumSim(mode="compatible", params=(g, m, l)), states)
            except Exception as exc:  # no EGL/OSMesa: record without images
                typer.echo(f"warning: no camera images ({type(exc).__name__}: {exc})", err=True)

        run_info = {
            "g": g, "m": m, "l": l, "seed": seed, "solver": solver, "samples": samples,
            "model": str(model_dir), "mpc": mpc, "excitation": excitation,
            "command": shlex.join(["vcnode-app", *sys.argv[1:]]),
            "card": loaded.card,
        }
        from vcnode.recording import layout as L

        keep = [z for z in (result.dominant_eigenvalue,) if z is not None]
        keep += list(np.exp(np.array([1j, -1j]) * result.true_frequency * result.dt))
        try:
            rec = open_recording(path, "vcnode", run_info, timeline=L.MPC_STEP if mpc else L.STEP, eigenvalues=keep)
        except RecordingError as exc:
            fail(str(exc))
        try:
            log_identify_run(rec, result, frames=frames)
            if mpc_result is not None:
                from vcnode.recording.log import log_mpc_run

                log_mpc_run(rec, mpc_result)
        finally:
            close_recording(rec)
        typer.echo(f"wrote {path}: {outcome(result, mpc_result)}")


def outcome(result, mpc_result=None) -> str:
    """One line: identified vs true ω, RMSE θ and, for a swing-up, success by both rules, its
    cost and, with the true-dynamics reference, both returns."""
    import numpy as np

    from vcnode.mpc.pendulum.success import success_cadm
    from vcnode.systems.pendulum import angle_normalize

    omega = "none" if result.identified_frequency is None else f"{result.identified_frequency:.2f}"
    line = (f"identified ω {omega} rad/s vs true {result.true_frequency:.2f} rad/s, "
            f"RMSE θ {result.rmse_theta:.2f} rad")
    if mpc_result is None:
        return line
    theta = angle_normalize(np.asarray(mpc_result.states[:, 0], dtype=np.float64))[None]
    cadm = bool(success_cadm(theta, window=min(100, theta.shape[1]))[0])
    verdict = lambda ok: "success" if ok else "no success"  # noqa: E731
    ref = mpc_result.reference
    against = "" if ref is None else (f", return {-mpc_result.total_cost:.1f} vs {-ref.total_cost:.1f} with the true "
                                      f"dynamics (iLQR, {verdict(ref.success)})")
    return (f"{line} + MPC swing-up ({mpc_result.excitation}): {verdict(mpc_result.success)} (strict), "
            f"{verdict(cadm)} (CaDM), total cost {mpc_result.total_cost:.1f}{against}")
