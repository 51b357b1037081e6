"""Data-parallel training throughput (1 and 2 ranks) and the streaming loader's memory, in one run.

Generates one pendulum config twice, as a single ``.npz`` and as a sharded folder (the same
episodes), then

1. trains the pendulum's default VCNODETI for ``--train-steps`` steps of ``--batch-size``
   windows (the global batch) as one plain process on the ``.npz`` (the baseline), one plain
   process on the shards, and ``torchrun`` with 1 and 2 gloo ranks on the shards, and reports
   windows per second of the training loop (the card's ``time_s``: steps only, no start-up,
   loading or validation) beside the whole command's wall time;
2. in a fresh process per loader, loads the training data (``load_training_data``) and draws
   ``--batches`` batches, and reports the peak resident memory above the process after its
   imports: the whole file in memory against the streamed shards.

    python benchmarks/bench_ddp.py                  # 4,000 x 500 episodes, 30 steps of 128
    python benchmarks/bench_ddp.py --episodes 20000 --train-steps 60

On a machine with fewer free cores than ranks the ranks share cores and 2 ranks cannot be
faster than 1; the ratio then shows the cost of the collectives.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

MEMORY_PROBE = r"""
import resource, sys, json, torch
torch.set_num_threads(1)
from vcnode.train.data import load_training_data, sample_from
def rss_kb(key):
    for line in open("/proc/self/status"):
        if line.startswith(key):
            return int(line.split()[1])
base = rss_kb("VmRSS:")
data = load_training_data(sys.argv[1], 0.2, 0)
gen = torch.Generator().manual_seed(0)
for _ in range(int(sys.argv[2])):
    sample_from(data.train, int(sys.argv[3]), gen)
peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
print(json.dumps(dict(base_mb=base / 1024, peak_mb=peak / 1024, anon_mb=rss_kb("RssAnon:") / 1024)))
"""


def train_run(launcher: list[str], data: Path, out: Path, steps: int, batch: int) -> dict:
    cmd = [*launcher, "--system", "pendulum", "--data", str(data), "--out", str(out), "--epochs", "1",
           "--steps-per-epoch", str(steps), "--batch-size", str(batch), "--device", "cpu", "--no-progress",
           "--no-verify"]
    t0 = time.perf_counter()
    r = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, env=dict(os.environ, OMP_NUM_THREADS="1"))
    wall = time.perf_counter() - t0
    if r.returncode != 0:
        sys.exit(f"failed: {' '.join(cmd)}\n{r.stderr[-2000:]}")
    card = json.loads((out / "last" / "card.json").read_text())
    t = card["training"]
    return dict(steps=t["steps"], time_s=t["time_s"], wall_s=wall, windows_s=t["steps"] * batch / t["time_s"])


def memory_run(data: Path, batches: int, batch: int) -> dict:
    r = subprocess.run([sys.executable, "-c", MEMORY_PROBE, str(data), str(batches), str(batch)], cwd=ROOT,
                       capture_output=True, text=True, env=dict(os.environ, OMP_NUM_THREADS="1"))
    if r.returncode != 0:
        sys.exit(f"memory probe failed on {data}\n{r.stderr[-2000:]}")
    return json.loads(r.stdout.strip().splitlines()[-1])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--episodes", type=int, default=4000)
    ap.add_argument("--steps", type=int, default=500, help="observations per episode")
    ap.add_argument("--shard-episodes", type=int, default=1000)
    ap.add_argument("--train-steps", type=int, default=30)
    ap.add_argument("--batch-size", type=int, default=128)
    ap.add_argument("--batches", type=int, default=200, help="batches drawn by the memory probe")
    args = ap.parse_args()

    from vcnode.data.generate import GenerateConfig, generate_dataset, save_dataset
    from vcnode.data.shards import write_shards

    config = GenerateConfig(system="pendulum", episodes=args.episodes, steps=args.steps, seed=0)
    with tempfile.TemporaryDirectory(prefix="bench-ddp-") as tmp:
        tmp = Path(tmp)
        t0 = time.perf_counter()
        save_dataset(generate_dataset(config), tmp / "one.npz")
        t_file = time.perf_counter() - t0
        t0 = time.perf_counter()
        write_shards(config, tmp / "shards", args.shard_episodes)
        t_shards = time.perf_counter() - t0
        size_mb = (tmp / "one.npz").stat().st_size / 2**20
        print(f"data: pendulum {args.episodes} x {args.steps}, {size_mb:.0f} MB; generate + write: one file "
              f"{t_file:.1f} s, shards of {args.shard_episodes} {t_shards:.1f} s; {os.cpu_count()} CPU cores")

        plain = [sys.executable, "-m", "vcnode.train"]

        def run(n):
            return [sys.executable, "-m", "torch.distributed.run", "--standalone", "--nproc-per-node", str(n),
                    "-m", "vcnode.train"]

        rows = [("1 process, .npz in memory (baseline)", plain, tmp / "one.npz"),
                ("1 process, streamed shards", plain, tmp / "shards"),
                ("torchrun 1 rank (gloo), streamed", run(1), tmp / "shards"),
                ("torchrun 2 ranks (gloo), streamed", run(2), tmp / "shards")]
        results = []
        for i, (name, launcher, data) in enumerate(rows):
            results.append((name, train_run(launcher, data, tmp / f"run{i}", args.train_steps, args.batch_size)))
        base = results[0][1]["windows_s"]
        print(f"\ntraining throughput: {args.train_steps} steps of {args.batch_size} windows (global batch), "
              "default pendulum VCNODETI, 1 thread per rank")
        print(f"{'run':40s} {'loop s':>8s} {'wall s':>8s} {'windows/s':>10s} {'vs baseline':>12s}")
        for name, r in results:
            print(f"{name:40s} {r['time_s']:8.1f} {r['wall_s']:8.1f} {r['windows_s']:10.1f} "
                  f"{r['windows_s'] / base:11.2f}x")

        mem_file = memory_run(tmp / "one.npz", args.batches, args.batch_size)
        mem_stream = memory_run(tmp / "shards", args.batches, args.batch_size)
        print(f"\nloader memory: load_training_data + {args.batches} batches of {args.batch_size} windows, "
              "fresh process each")
        print(f"{'loader':40s} {'peak RSS MB':>12s} {'above imports MB':>17s} {'anon at end MB':>15s}")
        for name, m in (("whole .npz in memory (baseline)", mem_file), ("streamed shards", mem_stream)):
            print(f"{name:40s} {m['peak_mb']:12.0f} {m['peak_mb'] - m['base_mb']:17.0f} {m['anon_mb']:15.0f}")
        ratio = (mem_file["peak_mb"] - mem_file["base_mb"]) / max(1e-9, mem_stream["peak_mb"] - mem_stream["base_mb"])
        print(f"streaming needs {ratio:.1f}x less memory above the imports on this {size_mb:.0f} MB dataset")


if __name__ == "__main__":
    main()
