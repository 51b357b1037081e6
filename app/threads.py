"""The explorer's process computes many tiny problems on several threads at once (viser's
callbacks, the compute pool, the true-dynamics reference beside a swing-up): there, a
library's own thread pool only takes cores from the other threads (OpenBLAS keeps its idle
workers spinning for a while after each call). torch's and every BLAS's threads are pinned for
the whole process; ``benchmarks/bench_explorer.py`` and ``benchmarks/bench_explorer_mpc.py``
measure the explorer with the pin, as the server runs.
"""

from __future__ import annotations


def pin_threads(n: int = 1) -> None:
    """torch's intra-op threads and every BLAS library loaded so far (through ``threadpoolctl``)
    to ``n`` threads, for the rest of the process. Call it once the model is loaded and warmed up
    (every BLAS the explorer uses is loaded by then; one loaded later keeps its default)."""
    import scipy.linalg  # noqa: F401  (loads scipy's BLAS, which the MPC uses: pinned with the others)
    import torch
    from threadpoolctl import threadpool_limits

    torch.set_num_threads(int(n))
    threadpool_limits(limits=int(n), user_api="blas")
