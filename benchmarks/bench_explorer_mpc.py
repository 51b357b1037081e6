"""MPC in the explorer: from the "Run MPC" click to the first streamed step, and the compute per step.

Each run is one process with a real viser server, the explorer on the server's compute pool
and the server's thread settings (as ``vcnode-app serve``), and a websocket client in a process
of its own speaking viser's wire format (what the browser's worker does) as one tab. The client sets g, m and l by their sliders, waits for
the identification, clicks "Run MPC" and reads the stream until the swing-up is done. Two
implementations, alternating pendulum by pendulum (a noisy shared machine slows both alike):

- **ours**: the working tree (or ``--ours DIR``, e.g. the baseline with only some files changed);
- **baseline**: the code of ``--baseline`` (a git revision, extracted with ``git archive``
  and imported in the subprocess), the same pendulums.

Printed per implementation, over the in-range pendulums (seeded draws of
``vcnode.data.randomize.sample_params``, the training distribution):

- ``click -> first step (client)``: from the click being handed to the client to the first
  status line "step k / 200" (k ≥ 1) arriving at it (target, issue 38: ≤ 1 s);
- ``click -> first step (server)``: to the stream's first call on the server;
- ``loop per step``: what the closed loop computes between two streamed steps (simulator,
  controller, plan decoding and the true-dynamics reference beside it), excitation steps and
  controlled steps apart (target: ≤ 50 ms median for controlled steps, dt = 0.05 s);
- ``controller act``: the controller's own time per controlled step (identify + plan);
- ``episode``: the swing-up's wall time (200 steps paced to real time are 10.0 s);
- and, in the same processes, **plain controller**: ``vcnode.mpc.tasks.latent_mpc`` in
  ``vcnode.mpc.closed_loop.run_batch`` on the pendulum's equations as the evaluation runs it
  (no GUI, no stream, no reference), timed per ``act_batch``.

    python benchmarks/bench_explorer_mpc.py [--pendulums 5] [--seed 38] [--baseline 07e0b40]
"""

from __future__ import annotations

import argparse
import json
import os
import re
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
from baseline_tree import baseline_tree

REPO = Path(__file__).resolve().parents[1]
STEP_TEXT = re.compile(r"step (\d+) / (\d+)")


def pendulums(n: int, seed: int) -> np.ndarray:
    """(n, 3) in-range (g, m, l) from the training distribution, rounded to the sliders' steps."""
    from vcnode.data.randomize import sample_params
    from vcnode.systems.pendulum import Pendulum

    params = sample_params(Pendulum(), n, np.random.default_rng(seed))
    return np.stack([np.round(params[:, 0], 1), np.round(params[:, 1], 2), np.round(params[:, 2], 2)], axis=1)


# -- the child: one implementation, one pendulum ---------------------------------------------------
class _Client:
    """A minimal viser client in a process of its own (as a browser is): ``--client PORT``.

    It sends the camera message (only then is it a tab), then every JSON message written to
    its stdin, and prints ``STEP <perf_counter> <uuid> <k>`` for each update whose text holds
    "step k / N" (``perf_counter`` is CLOCK_MONOTONIC: one clock for every process)."""

    def __init__(self, port: int) -> None:
        self.proc = subprocess.Popen([sys.executable, str(Path(__file__).resolve()), "--client", str(port)],
                                     stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True, bufsize=1)
        self._lock = threading.Lock()
        self.steps: list[tuple[float, str, int]] = []
        threading.Thread(target=self._read, daemon=True).start()

    def send(self, message: dict) -> None:
        self.proc.stdin.write(json.dumps(message) + "\n")
        self.proc.stdin.flush()

    def _read(self) -> None:
        for line in self.proc.stdout:
            if line.startswith("STEP "):
                _, t, uuid, k = line.split()
                with self._lock:
                    self.steps.append((float(t), uuid, int(k)))

    def first_step_after(self, uuid: str, after: float) -> float | None:
        """When the first "step k / N" (k ≥ 1) of ``uuid`` arrived after ``after``."""
        with self._lock:
            return next((t for t, u, k in self.steps if u == uuid and t > after and k >= 1), None)

    def close(self) -> None:
        self.proc.stdin.close()
        try:
            self.proc.wait(10)
        except subprocess.TimeoutExpired:
            self.proc.kill()


def client_main(port: int) -> None:
    """The client process: forward stdin to the tab, report the "step k / N" texts that arrive."""
    import msgspec.msgpack
    import viser
    import zstandard
    from websockets.sync.client import connect

    ws = connect(f"ws://127.0.0.1:{port}", subprotocols=[f"viser-v{viser.__version__}"], max_size=None)
    zstd = zstandard.ZstdDecompressor()
    out = threading.Lock()

    def read() -> None:
        try:
            for frame in ws:
                now = time.perf_counter()
                inner, size = int.from_bytes(frame[:8], "little"), int.from_bytes(frame[8:16], "little")
                payload = msgspec.msgpack.decode(zstd.decompress(frame[16:16 + size], max_output_size=inner))
                for m in payload["messages"]:
                    updates = m.get("updates") if isinstance(m, dict) else None
                    for value in (updates.values() if isinstance(updates, dict) else ()):
                        match = STEP_TEXT.search(value) if isinstance(value, str) else None
                        if match:
                            with out:
                                print(f"STEP {now!r} {m.get('uuid')} {match.group(1)}", flush=True)
        except Exception:  # closed at the end
            pass

    threading.Thread(target=read, daemon=True).start()
    ws.send(msgspec.msgpack.encode({"type": "ViewerCameraMessage", "wxyz": (1.0, 0.0, 0.0, 0.0),
                                    "position": (0.0, 5.0, 0.4), "fov": 1.0, "near": 0.01, "far": 100.0,
                                    "image_height": 1000, "image_width": 1600, "look_at": (0.0, 0.0, 0.0),
                                    "up_direction": (0.0, 0.0, 1.0)}))
    for line in sys.stdin:
        ws.send(msgspec.msgpack.encode(json.loads(line)))
    ws.close()


def _wait(condition, timeout: float, what: str) -> None:
    deadline = time.perf_counter() + timeout
    while not condition():
        if time.perf_counter() > deadline:
            raise TimeoutError(f"{what} within {timeout} s")
        time.sleep(0.01)


def run_explorer(g: float, m: float, l: float) -> dict:  # noqa: E741
    """One tab of this tree's explorer swings up (g, m, l) after identifying it; the timings."""
    import torch

    torch.set_num_threads(1)
    import viser

    from app.compute import ComputePool
    from app.explorer import Explorer
    from app.main import make_sim
    from app.scenario import run_identify
    from app.settings import DEFAULT_MODEL
    from vcnode.models.checkpoint import load_checkpoint
    from vcnode.models.predictor import Predictor

    predictor = Predictor(load_checkpoint(DEFAULT_MODEL))
    run_identify(predictor, make_sim("mujoco-pendulum"), 10.0, 1.0, 1.0, samples=4)  # as the server's lifespan
    try:  # then, as this tree's server does: torch and BLAS threads (a tree without app.threads: torch only)
        from app.threads import pin_threads
    except ImportError:
        pass
    else:
        pin_threads(1)
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = int(s.getsockname()[1])
    server = viser.ViserServer(host="127.0.0.1", port=port, verbose=False)
    pool = ComputePool(2, 8)
    explorer = Explorer(server, predictor, lambda: make_sim("mujoco-pendulum"), None, pool=pool)
    client = _Client(server.get_port())
    try:
        _wait(lambda: explorer.tabs() and explorer.tabs()[0].session.identify_count >= 1, 60, "no identification")
        tab = explorer.tabs()[0]
        session = tab.session
        for name, value in (("g", g), ("m", m), ("l", l)):
            client.send({"type": "GuiUpdateMessage", "uuid": tab.sliders[name]._impl.uuid, "updates": {"value": value}})
        _wait(lambda: not session.busy and session.identify_result is not None and
              (session.identify_result.g, session.identify_result.m, session.identify_result.l) == (g, m, l),
              60, "the pendulum was never identified")
        time.sleep(0.5)  # a lecturer reads the plots before clicking
        calls: list[tuple[int, float, float, float]] = []  # (k, entered, left, controller seconds)
        stream = tab.mpc._stream

        def timed(p) -> None:
            entered = time.perf_counter()
            stream(p)
            calls.append((p.k, entered, time.perf_counter(), p.solve_s))

        tab.mpc._stream = timed  # the progress callback the click hands to the session
        t_click = time.perf_counter()
        client.send({"type": "GuiUpdateMessage", "uuid": tab.mpc.button._impl.uuid, "updates": {"value": True}})
        _wait(lambda: session.mpc_count >= 1 and not session.busy, 300, "the swing-up never finished")
        time.sleep(0.3)
        first_client = client.first_step_after(tab.mpc.status._impl.uuid, t_click)
        result = session.mpc_result
    finally:
        client.close()
        explorer.close()
        server.stop()
        pool.close()
    ks = [c[0] for c in calls]
    loop = [calls[0][1] - t_click] + [calls[i][1] - calls[i - 1][2] for i in range(1, len(calls))]
    return {
        "first_client_s": None if first_client is None else first_client - t_click,
        "first_server_s": calls[0][1] - t_click,
        "k": ks, "loop_s": loop, "act_s": [c[3] for c in calls],
        "episode_s": calls[-1][2] - t_click, "success": bool(result.success),
        "reference": None if result.reference is None else bool(result.reference.success),
    }


def run_plain(g: float, m: float, l: float) -> dict:  # noqa: E741
    """Today's controller as the evaluation runs it: ``latent_mpc`` in ``run_batch``, timed per act."""
    import torch

    torch.set_num_threads(1)
    from app.settings import DEFAULT_MODEL
    from vcnode.models.checkpoint import load_checkpoint
    from vcnode.models.predictor import Predictor
    from vcnode.mpc.closed_loop import run_batch
    from vcnode.mpc.excitation import make_excitation
    from vcnode.mpc.tasks import latent_mpc
    from vcnode.systems.pendulum import Pendulum

    controller = latent_mpc(Predictor(load_checkpoint(DEFAULT_MODEL)), "pendulum", horizon=24)
    act, acts = controller.act_batch, []

    def timed(*args):
        t0 = time.perf_counter()
        out = act(*args)
        acts.append(time.perf_counter() - t0)
        return out

    controller.act_batch = timed
    run_batch(Pendulum(), np.array([[g, m, l]]), np.array([[np.pi, 0.0]]), controller, steps=200,
              excitation=make_excitation("pump", 1, 0, 30))
    return {"act_s": acts}


def _child(args: argparse.Namespace) -> None:
    g, m, l = pendulums(args.pendulums, args.seed)[args.child]  # noqa: E741
    out = run_explorer(float(g), float(m), float(l))
    out["plain"] = run_plain(float(g), float(m), float(l))
    print("RESULT " + json.dumps(out))


def _in_subprocess(tree: Path, i: int, args: argparse.Namespace) -> dict:
    env = dict(os.environ, PYTHONPATH=str(tree), MUJOCO_GL="egl")
    cmd = [sys.executable, str(Path(__file__).resolve()), "--child", str(i), "--pendulums", str(args.pendulums),
           "--seed", str(args.seed)]
    proc = subprocess.run(cmd, env=env, cwd=tree, capture_output=True, text=True, timeout=900)
    lines = [ln for ln in proc.stdout.splitlines() if ln.startswith("RESULT ")]
    if proc.returncode != 0 or not lines:
        raise RuntimeError(f"the run in {tree} failed:\n{proc.stdout[-2000:]}\n{proc.stderr[-3000:]}")
    return json.loads(lines[-1][len("RESULT "):])


# -- the parent: both implementations, the table ------------------------------------------------------
def _ms(values) -> str:
    ms = np.asarray(values, dtype=np.float64) * 1e3
    return f"{np.median(ms):9.1f} {np.percentile(ms, 95):9.1f} {ms.max():9.1f}"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--pendulums", type=int, default=5)
    ap.add_argument("--seed", type=int, default=38)
    ap.add_argument("--baseline", default="07e0b40", help="git revision of the baseline implementation")
    ap.add_argument("--ours", type=Path, default=REPO,
                    help="the tree measured as ours (default: this working tree)")
    ap.add_argument("--child", type=int, default=None, help=argparse.SUPPRESS)
    ap.add_argument("--client", type=int, default=None, help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.client is not None:
        client_main(args.client)
        return
    if args.child is not None:
        _child(args)
        return
    params = pendulums(args.pendulums, args.seed)
    runs: dict[str, list[dict]] = {"baseline": [], "ours": []}
    with baseline_tree(args.baseline) as base:
        for i in range(args.pendulums):
            order = (("baseline", base), ("ours", args.ours))
            for name, tree in order if i % 2 == 0 else order[::-1]:
                runs[name].append(_in_subprocess(tree, i, args))
                r = runs[name][-1]
                print(f"  pendulum {i} (g={params[i, 0]:.1f}, m={params[i, 1]:.2f}, l={params[i, 2]:.2f}) {name:8}: "
                      f"first step {r['first_client_s'] * 1e3:7.0f} ms, episode {r['episode_s']:5.2f} s, "
                      f"swung up {r['success']}, iLQR {r['reference']}", flush=True)
    print(f"\nMPC in the explorer, {args.pendulums} in-range pendulums (seed {args.seed}), baseline = {args.baseline}, "
          f"ours = {args.ours}, {os.cpu_count()} CPUs; ms: median, p95, max")
    print(f"{'':40} {'median':>9} {'p95':>9} {'max':>9}")
    for name in ("baseline", "ours"):
        rs = runs[name]
        firsts = [r["first_client_s"] for r in rs if r["first_client_s"] is not None]
        exc = [s for r in rs for k, s in zip(r["k"], r["loop_s"]) if k <= 30]
        ctrl = [s for r in rs for k, s in zip(r["k"], r["loop_s"]) if k > 30]
        act = [a for r in rs for a in r["act_s"] if a == a]
        print(f"{name}")
        print(f"  {'click -> first step (client)':38} {_ms(firsts)}")
        print(f"  {'click -> first step (server)':38} {_ms([r['first_server_s'] for r in rs])}")
        print(f"  {'loop per step, excitation (k <= 30)':38} {_ms(exc)}")
        print(f"  {'loop per step, controlled (k > 30)':38} {_ms(ctrl)}")
        print(f"  {'controller act, controlled steps':38} {_ms(act)}")
        print(f"  {'episode (s; 10.0 = real time)':38} {np.median([r['episode_s'] for r in rs]):9.2f} "
              f"{'':9} {max(r['episode_s'] for r in rs):9.2f}")
        print(f"  {'plain latent_mpc + run_batch, act':38} {_ms([a for r in rs for a in r['plain']['act_s']])}")
    med = lambda rs, key: np.median([r[key] for r in rs])  # noqa: E731
    ctrl_med = {n: np.median([s for r in rs for k, s in zip(r["k"], r["loop_s"]) if k > 30]) for n, rs in runs.items()}
    first_ratio = med(runs["baseline"], "first_client_s") / med(runs["ours"], "first_client_s")
    print(f"\nratio baseline / ours: first step {first_ratio:.1f}, "
          f"controlled loop per step {ctrl_med['baseline'] / ctrl_med['ours']:.2f}")
    first = max(r["first_client_s"] for r in runs["ours"])
    print(f"targets (ours): first streamed step <= 1 s of the click -> {'met' if first <= 1.0 else 'NOT met'} "
          f"(worst {first * 1e3:.0f} ms); per-step compute <= 50 ms median -> "
          f"{'met' if ctrl_med['ours'] <= 0.05 else 'NOT met'} ({ctrl_med['ours'] * 1e3:.1f} ms)")
    print("outcomes (swung up / iLQR swung up): " + ", ".join(
        f"{n} {sum(r['success'] for r in rs)}/{len(rs)}, {sum(bool(r['reference']) for r in rs)}/{len(rs)}"
        for n, rs in runs.items()))


if __name__ == "__main__":
    main()
