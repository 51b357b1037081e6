"""``vcnode-app record``: run the explorer's scenario without a browser and save a Rerun file.

Example: ``vcnode-app record --g 9.81 --m 1.0 --l 1.0 --seed 0 --mpc --out run.rrd``, then
``vcnode-app view run.rrd``. ``--system cartpole`` records the cart-pole instead (its parameters
``--g --m-cart --m-pole --l``, ``l`` the pole's half-length; :mod:`app.commands.record_cartpole`).
The pendulum's identify-and-predict run (and with ``--mpc`` the swing-up,
its first ``--excitation-steps`` (30) steps excited by ``--excitation``, and the same swing-up solved with the true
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


#: the systems ``--system`` takes
SYSTEMS = ("pendulum", "cartpole")
#: defaults of the shared options per system: --g (m/s²), --l (m: the rod's length, the pole's half-length)
DEFAULTS = {"pendulum": {"g": 10.0, "l": 1.0}, "cartpole": {"g": 9.8, "l": 0.5}}


def _render_frames(sim, states):
    """Offscreen camera images (T, h, w, 3) of the simulator (pendulum or cart-pole) posed at
    each state of ``states`` ((θ, θ̇) or (x, ẋ, θ, θ̇))."""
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
        system: str = typer.Option("pendulum", "--system", help="What to record: pendulum or cartpole."),
        g: Optional[float] = typer.Option(None, "--g", help="Gravity in m/s² (default 10; the cart-pole's 9.8)."),
        m: Optional[float] = typer.Option(None, "--m", help="Mass of the rod in kg (pendulum; default 1)."),
        l: Optional[float] = typer.Option(None, "--l", help="Length of the rod in m (default 1); the cart-pole's "  # noqa: E741
                                                            "pole half-length (default 0.5)."),
        m_cart: Optional[float] = typer.Option(None, "--m-cart", help="Cart mass in kg (cart-pole; default 1)."),
        m_pole: Optional[float] = typer.Option(None, "--m-pole", help="Pole mass in kg (cart-pole; default 0.1)."),
        seed: int = typer.Option(0, min=0, max=2**31 - 1, help="Seed of the start state and both Perlin torque sequences."),
        mpc: bool = typer.Option(False, "--mpc", help="Also run the MPC swing-up and record it."),
        mpc_steps: Optional[int] = typer.Option(None, help="Closed-loop steps of --mpc (the first 30 excite): pendulum "
                                                           "31-400, default 200; cart-pole 100-1000, default 500."),
        excitation: Optional[str] = typer.Option(None, help="Excitation of --mpc's first 30 steps (pendulum): pump "
                                                            "(energy pumping, the default) or perlin (the seed's "
                                                            "Perlin torques)."),
        excitation_steps: Optional[int] = typer.Option(
            None, "--excitation-steps", help="Steps of that excitation before --mpc's MPC acts (pendulum): 1-30, "
                                             "default 30; below 30 it identifies from the window it has, which grows."),
        model: Optional[Path] = typer.Option(None, help="Checkpoint folder (default: the shipped MuJoCo-pendulum "
                                                        "model; for the cart-pole mujoco-cartpole-vcnodeti)."),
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

        if system not in SYSTEMS:
            bad_argument(f"unknown system {system!r}; choose one of {', '.join(SYSTEMS)}", "--system")
        other = "cartpole" if system == "pendulum" else "pendulum"
        for name, value in (("--m", m), ("--excitation", excitation), ("--excitation-steps", excitation_steps)) \
                if system == "cartpole" else \
                (("--m-cart", m_cart), ("--m-pole", m_pole)):
            if value is not None:
                bad_argument(f"is an option of --system {other}, not of {system}", name)
        g = DEFAULTS[system]["g"] if g is None else g
        l = DEFAULTS[system]["l"] if l is None else l  # noqa: E741
        if solver not in SOLVERS:
            bad_argument(f"unknown solver {solver!r}; choose one of {', '.join(SOLVERS)}", "--solver")
        if system == "cartpole":
            from app.commands.record_cartpole import check_cartpole_options, record_cartpole
            from app.settings import DEFAULT_CARTPOLE_MODEL

            params = {"g": g, "m_cart": 1.0 if m_cart is None else m_cart,
                      "m_pole": 0.1 if m_pole is None else m_pole, "l": l}
            steps = check_cartpole_options(params, mpc_steps)
            line = record_cartpole(path, params, seed=seed, mpc=mpc, mpc_steps=steps, samples=samples, solver=solver,
                                   model=Path(model) if model is not None else DEFAULT_CARTPOLE_MODEL,
                                   render=_render_frames if camera else None)
            typer.echo(f"wrote {path}: {line}")
            return
        m = 1.0 if m is None else m
        excitation = "pump" if excitation is None else excitation
        mpc_steps = 200 if mpc_steps is None else mpc_steps
        from app.scenario import DEFAULT_EXCITATION_STEPS

        excitation_steps = DEFAULT_EXCITATION_STEPS if excitation_steps is None else excitation_steps
        if not 1 <= excitation_steps <= 30:
            bad_argument(f"must be within 1-30 (the identification window), got {excitation_steps}", "--excitation-steps")
        if not 31 <= mpc_steps <= 400:
            bad_argument(f"the pendulum's swing-up takes 31 to 400 steps, got {mpc_steps}", "--mpc-steps")
        from vcnode.systems.mujoco_pendulum import check_params

        for name, value in (("--g", g), ("--m", m), ("--l", l)):
            try:  # before the heavy imports: bad parameters fail fast
                check_params([value if name == "--g" else 10.0, value if name == "--m" else 1.0,
                              value if name == "--l" else 1.0])
            except ValueError as exc:
                bad_argument(str(exc), name)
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
                                         on_progress=lambda _p: bar.update(1), excitation_steps=excitation_steps)
                with tqdm(total=mpc_steps, desc="true dynamics (iLQR)", unit="step", file=sys.stderr) as bar:
                    mpc_result.reference = run_reference(sim, g, m, l, seed=seed, steps=mpc_steps,
                                                         excitation=excitation, on_step=lambda _t: bar.update(1),
                                                         excitation_steps=excitation_steps)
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
            "model": str(model_dir), "mpc": mpc, "excitation": excitation, "excitation_steps": excitation_steps,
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
