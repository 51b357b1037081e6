"""A loop on a helper thread that takes turns with its caller: it runs a step only while the
caller waits for it, so the two never compete for the interpreter.

Why: two Python loops on two threads of one process share the GIL. A thread that gives it up
(every torch, MuJoCo or BLAS call does) waits up to ``sys.getswitchinterval()`` (5 ms) to get
it back while the other computes, so a loop of many short calls beside a busy thread slows
many times over (``benchmarks/bench_explorer_mpc.py`` measures the swing-up streamed beside
its true-dynamics reference). Taking turns, each step costs what it costs alone.

The follower is any function ``run(report)`` that calls ``report(done, so_far)`` after each
of its steps (``done`` steps finished, ``so_far`` what it has so far); ``report`` returns once
the leader lets the follower take its next step. The leader calls :meth:`Lockstep.advance`
with the number of steps the follower may have done; it returns the follower's ``so_far``
once the follower got there (or finished, or failed). :meth:`Lockstep.allow` lets the
follower take steps while the leader does something that needs little of the interpreter
(sleeping to keep real time). A follower slower than ``step_timeout_s`` for one step is let
loose (it runs freely from then on: never a deadlock).
"""

from __future__ import annotations

import math
import threading
from collections.abc import Callable
from typing import Any

#: the longest the leader waits for one step of the follower before letting it run freely (s)
STEP_TIMEOUT_S = 2.0


class Lockstep:
    """The follower ``run(report)`` on a daemon thread named ``name``, in turns with the caller.

    The thread starts at once but runs nothing before the first :meth:`advance`. ``result``
    and ``error`` hold what ``run`` returned or raised once it is done."""

    def __init__(self, run: Callable[[Callable[[int, Any], None]], Any], name: str,
                 step_timeout_s: float = STEP_TIMEOUT_S) -> None:
        self.step_timeout_s = float(step_timeout_s)
        self.result: Any = None
        self.error: Exception | None = None
        self.so_far: Any = None
        self._cond = threading.Condition()
        self._allowed = 0.0  # steps the follower may finish (inf: free)
        self._done = 0
        self._finished = False
        self._stopped = False
        self._thread = threading.Thread(target=self._main, args=(run,), daemon=True, name=name)
        self._thread.start()

    @property
    def free(self) -> bool:
        """True once the follower runs without waiting for turns."""
        with self._cond:
            return math.isinf(self._allowed)

    def allow(self, k: int) -> None:
        """Let the follower go on until it has finished ``k`` steps, without waiting for it (the
        caller has nothing to compute meanwhile: it draws, or sleeps to keep real time)."""
        with self._cond:
            self._allowed = max(self._allowed, float(k))
            self._cond.notify_all()

    def advance(self, k: int) -> Any:
        """Let the follower finish its first ``k`` steps and wait until it has (or is done, or
        ``step_timeout_s`` passed: then it runs freely from now on); its ``so_far`` then."""
        with self._cond:
            self._allowed = max(self._allowed, float(k))
            self._cond.notify_all()
            reached = self._cond.wait_for(lambda: self._done >= k or self._finished or self._stopped,
                                          self.step_timeout_s)
            if not reached:
                self._allowed = math.inf
                self._cond.notify_all()
            return self.so_far

    def finish(self, timeout_s: float) -> Any:
        """Let the follower run to its end and wait at most ``timeout_s`` for it; its ``result``
        (None if it has not returned by then or failed: see ``error``)."""
        with self._cond:
            self._allowed = math.inf
            self._cond.notify_all()
        self._thread.join(timeout_s)
        return self.result

    def stop(self) -> None:
        """Wake the follower wherever it waits (its own stop signal ends it; nothing waits here)."""
        with self._cond:
            self._stopped = True
            self._cond.notify_all()

    # -- the follower's side ----------------------------------------------------------------------
    def _main(self, run: Callable[[Callable[[int, Any], None]], Any]) -> None:
        with self._cond:
            self._cond.wait_for(lambda: self._allowed >= 1 or self._stopped)
        try:
            if not self._stopped:
                self.result = run(self._report)
        except Exception as exc:  # reported by the caller (``error``)
            self.error = exc
        finally:
            with self._cond:
                self._finished = True
                self._cond.notify_all()

    def _report(self, done: int, so_far: Any) -> None:
        with self._cond:
            self._done, self.so_far = int(done), so_far
            self._cond.notify_all()
            self._cond.wait_for(lambda: self._done < self._allowed or self._stopped)
