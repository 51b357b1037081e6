"""Explorer latency: a gravity-slider change to the new prediction and eigenvalues being sent.

A real viser server with the explorer runs in this process; a websocket client (what the
browser's worker does, speaking viser's wire format) connects as one tab. Each repetition
sends a ``GuiUpdateMessage`` for the g slider and waits for the eigenvalue plot's new data.

Columns (median and p95 over the repetitions, milliseconds):

- ``server: slider -> sent``: from the slider callback starting (message decoded) to the
  new plots and scene being queued and flushed (``Session.latencies``);
- ``round trip``: from the client sending the slider value to it receiving the new
  eigenvalue plot (adds loopback, encoding, viser's send window);
- baselines measured in the same run: ``identify only`` (``Predictor.identify`` on the
  30-step window, the model's part) and ``run_identify`` (the whole scenario: simulate,
  identify, predict with K samples, eigenvalues, no GUI). The ratio column is the row's
  median over ``identify only``.

Target (issue 38): server-side ≤ 50 ms median.

    python benchmarks/bench_explorer.py [--model DIR] [--repeats 40] [--samples 16] [--solver exact]
"""

from __future__ import annotations

import argparse
import os
import socket
import threading
import time

os.environ.setdefault("MUJOCO_GL", "egl")

import msgspec.msgpack  # noqa: E402  (viser's wire format)
import numpy as np  # noqa: E402
import torch  # noqa: E402
import viser  # noqa: E402
import zstandard  # noqa: E402
from websockets.sync.client import connect  # noqa: E402

from app.explorer import Explorer  # noqa: E402
from app.main import make_sim  # noqa: E402
from app.settings import DEFAULT_MODEL  # noqa: E402
from app.threads import pin_threads  # noqa: E402
from vcnode.models.checkpoint import load_checkpoint  # noqa: E402
from vcnode.models.predictor import Predictor  # noqa: E402
from app.scenario import excitation, observe, run_identify, simulate  # noqa: E402


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


class TabClient:
    """A minimal viser client: decodes every server frame and notes when a uuid's ``data`` arrives."""

    def __init__(self, port: int) -> None:
        self.ws = connect(f"ws://127.0.0.1:{port}", subprotocols=[f"viser-v{viser.__version__}"], max_size=None)
        self._cond = threading.Condition()
        self._data_times: dict[str, list[float]] = {}
        self._zstd = zstandard.ZstdDecompressor()
        self._reader = threading.Thread(target=self._read, daemon=True)
        self._reader.start()
        self.send({"type": "ViewerCameraMessage", "wxyz": (1.0, 0.0, 0.0, 0.0), "position": (0.0, 5.0, 0.4),
                   "fov": 1.0, "near": 0.01, "far": 100.0, "image_height": 600, "image_width": 800,
                   "look_at": (0.0, 0.0, 0.0), "up_direction": (0.0, 0.0, 1.0)})

    def send(self, message: dict) -> None:
        self.ws.send(msgspec.msgpack.encode(message))

    def _read(self) -> None:
        try:
            for frame in self.ws:
                now = time.perf_counter()
                inner_len = int.from_bytes(frame[:8], "little")
                comp_len = int.from_bytes(frame[8:16], "little")
                payload = msgspec.msgpack.decode(self._zstd.decompress(frame[16:16 + comp_len], max_output_size=inner_len))
                with self._cond:
                    for m in payload["messages"]:
                        updates = m.get("updates") if isinstance(m, dict) else None
                        if isinstance(updates, dict) and "data" in updates:
                            self._data_times.setdefault(m["uuid"], []).append(now)
                    self._cond.notify_all()
        except Exception:  # connection closed at the end
            pass

    def wait_for_data(self, uuid: str, after: float, timeout: float = 30.0) -> float:
        deadline = time.perf_counter() + timeout
        with self._cond:
            while True:
                times = [t for t in self._data_times.get(uuid, []) if t > after]
                if times:
                    return times[0]
                left = deadline - time.perf_counter()
                if left <= 0:
                    raise TimeoutError(f"no new data for {uuid} within {timeout} s")
                self._cond.wait(left)

    def close(self) -> None:
        self.ws.close()


def _stats(seconds: list[float]) -> tuple[float, float]:
    ms = np.asarray(seconds) * 1000.0
    return float(np.median(ms)), float(np.percentile(ms, 95))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--model", default=str(DEFAULT_MODEL), help="checkpoint directory")
    parser.add_argument("--repeats", type=int, default=40)
    parser.add_argument("--samples", type=int, default=16, help="posterior samples K")
    parser.add_argument("--solver", default="exact")
    parser.add_argument("--threads", type=int, default=1, help="torch and BLAS threads (the server uses 1)")
    args = parser.parse_args()
    torch.set_num_threads(args.threads)

    predictor = Predictor(load_checkpoint(args.model))
    sim = make_sim("mujoco-pendulum")
    run_identify(predictor, sim, 10.0, 1.0, 1.0, samples=4)  # warm-up, as the server's lifespan
    pin_threads(args.threads)  # then torch and BLAS threads, as the server's lifespan

    port = _free_port()
    server = viser.ViserServer(host="127.0.0.1", port=port, verbose=False)
    explorer = Explorer(server, predictor, lambda: make_sim("mujoco-pendulum"), None)
    client = TabClient(server.get_port())
    try:
        deadline = time.time() + 60
        while not (explorer.tabs() and explorer.tabs()[0].session.identify_count >= 1):
            if time.time() > deadline:
                raise TimeoutError("the tab never identified")
            time.sleep(0.05)
        tab = explorer.tabs()[0]
        session = tab.session
        for name, value in (("solver", args.solver), ("samples", args.samples)):
            handle = tab.solver if name == "solver" else tab.samples
            client.send({"type": "GuiUpdateMessage", "uuid": handle._impl.uuid, "updates": {"value": value}})
        time.sleep(1.0)
        while session.busy:
            time.sleep(0.05)
        slider = tab.sliders["g"]._impl.uuid
        eigen = tab.eigen_plot._impl.uuid

        round_trips, server_side = [], []
        for i in range(args.repeats + 2):
            g = 10.0 + 0.1 * ((i % 20) + 1) * (1 if i % 2 else -1)
            t_send = time.perf_counter()
            client.send({"type": "GuiUpdateMessage", "uuid": slider, "updates": {"value": round(g, 1)}})
            t_recv = client.wait_for_data(eigen, t_send)
            while session.busy:
                time.sleep(0.001)
            if i < 2:
                continue  # warm-up
            round_trips.append(t_recv - t_send)
            server_side.append(session.latencies[-1][1])
            assert session.identify_result is not None and abs(session.identify_result.g - round(g, 1)) < 1e-9
    finally:
        client.close()
        explorer.close()
        server.stop()

    # baselines, same process, same window
    start, u_window, _ = excitation(0)
    window = observe(np.concatenate([start[None], simulate(sim, start, u_window)])[:30])[None]
    identify_only, scenario = [], []
    for i in range(args.repeats):
        t0 = time.perf_counter()
        predictor.identify(window, u_window[None])
        identify_only.append(time.perf_counter() - t0)
        t0 = time.perf_counter()
        run_identify(predictor, sim, 10.0 + 0.1 * (i % 10), 1.0, 1.0, seed=0, solver=args.solver, samples=args.samples)
        scenario.append(time.perf_counter() - t0)

    base = _stats(identify_only)[0]
    rows = [
        ("identify only (baseline)", identify_only),
        ("run_identify (no GUI)", scenario),
        ("server: slider -> sent", server_side),
        ("round trip (client)", round_trips),
    ]
    print(f"explorer latency, model {args.model}, solver {args.solver}, K = {args.samples}, "
          f"{args.repeats} slider moves, torch and BLAS threads {args.threads}, {os.cpu_count()} CPUs")
    print(f"{'what':<28}{'median ms':>11}{'p95 ms':>10}{'ratio':>8}")
    for name, values in rows:
        med, p95 = _stats(values)
        print(f"{name:<28}{med:>11.1f}{p95:>10.1f}{med / base:>8.1f}")
    med, p95 = _stats(server_side)
    print(f"target: server-side <= 50 ms median -> {'met' if med <= 50 else 'NOT met'} (p95 {p95:.0f} ms)")


if __name__ == "__main__":
    main()
