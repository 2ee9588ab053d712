"""Progress lines of a running sweep, read from its trial folders.

A full-budget sweep runs for hours, and Tune's own status table is off (``verbose=0``: it
would fill the terminal). :class:`SweepProgress` watches the trial folders of the run instead
and prints on ``stderr``, from a thread beside :meth:`ray.tune.Tuner.fit`:

- one line when a trial starts training (or resumes, with the step it resumes at), when its
  training ends and its evaluation begins, and when it is evaluated, with the count of
  finished trials;
- every ``interval`` seconds one line per trial in training (:func:`trial_progress`: the
  agent steps of its newest checkpoint against its budget, the rate since the last line and
  the time left at that rate).

The folders are the truth, not Tune's counters: they are what a resumed sweep continues from,
on this machine or on a cluster's shared storage. A failed trial is reported by
:func:`toolkit.rl.sweep.run_sweep`'s caller when the sweep ends.

Examples
--------
>>> import tempfile
>>> trial_state(Path(tempfile.mkdtemp()))
('waiting', None)
>>> trial_progress(200_000, 50_000, rate=100.0)
'50,000 of 200,000 agent steps (25%), 100 steps/s, about 25 min left'
"""

from __future__ import annotations

import sys
import threading
import time
from collections.abc import Mapping
from pathlib import Path
from types import TracebackType
from typing import IO

from toolkit.rl.checkpoint import list_checkpoints

__all__ = ["POLL_SECONDS", "PROGRESS_INTERVAL", "SweepProgress", "trial_progress", "trial_state"]

#: Seconds between two lines of a training trial's progress.
PROGRESS_INTERVAL = 300.0
#: Seconds between two looks at the trial folders (a few directory listings).
POLL_SECONDS = 5.0


def trial_state(folder: Path) -> tuple[str, int | None]:
    """``(state, steps)`` of the trial in ``folder``: ``"evaluated"`` (its evaluation file
    written), ``"evaluating"`` (its final policy written), ``"training"`` (a checkpoint
    written; ``steps`` is the newest one's agent steps) or ``"waiting"`` (nothing yet)."""
    from toolkit.rl.sweep import EVALUATION_FILE

    if (folder / EVALUATION_FILE).is_file():
        return "evaluated", None
    if (folder / "policy.zip").is_file():
        return "evaluating", None
    checkpoints = list_checkpoints(folder)
    return ("training", checkpoints[-1].step) if checkpoints else ("waiting", None)


def trial_progress(budget: int, steps: int, *, rate: float | None = None) -> str:
    """A training trial's progress in words: ``steps`` of ``budget`` agent steps, with the
    time left at ``rate`` agent steps per second when it is given."""
    line = f"{steps:,} of {budget:,} agent steps ({100 * steps / budget:.0f}%)"
    if rate and rate > 0:
        line += f", {rate:.0f} steps/s, about {_duration(max(budget - steps, 0) / rate)} left"
    return line


class SweepProgress:
    """Watch a sweep's trial folders and print its progress (module docstring); a context
    manager around the tuner's ``fit``.

    Parameters
    ----------
    run : Path
        The sweep's run folder (each trial in ``run/trials/TRIAL_ID``).
    budgets : Mapping[str, int]
        Each trial's id and its training budget in agent steps.
    interval : float
        Seconds between two progress lines of the training trials.
    stream : IO[str], optional
        Where the lines go (default: ``sys.stderr`` at the time of each line).
    """

    def __init__(
        self,
        run: Path,
        budgets: Mapping[str, int],
        *,
        interval: float = PROGRESS_INTERVAL,
        poll: float = POLL_SECONDS,
        stream: IO[str] | None = None,
    ) -> None:
        self.run, self.budgets = Path(run), dict(budgets)
        self.interval, self.poll, self.stream = interval, poll, stream
        self._states = {tid: trial_state(self._folder(tid)) for tid in self.budgets}
        self._initial = {tid: steps for tid, (_, steps) in self._states.items()}
        # Trials whose checkpoints moved while watched -> (time, steps) of their last line.
        self._seen: dict[str, tuple[float, int]] = {}
        self._began: dict[str, float] = {}
        self._last_line = time.monotonic()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None

    def __enter__(self) -> SweepProgress:
        self._thread = threading.Thread(target=self._watch, name="sweep-progress", daemon=True)
        self._thread.start()
        return self

    def __exit__(
        self, kind: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None
    ) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=10)
        self.check()  # what ended between the last look and the end of the fit

    def check(self) -> None:
        """Look at every trial folder once: a line for each change of state since the last
        look, and, every ``interval`` seconds, one for each training trial."""
        now = time.monotonic()
        due = now - self._last_line >= self.interval
        for tid, budget in self.budgets.items():
            old, old_steps = self._states[tid]
            state, steps = trial_state(self._folder(tid))
            self._states[tid] = (state, steps)
            moved = steps is not None and (old_steps is None or steps > old_steps)
            if state == "training" and steps is not None and moved and tid not in self._seen:
                self._seen[tid] = (now, steps)
                self._began[tid] = now
                initial = self._initial[tid]
                verb = f"resumed from {initial:,} agent steps" if initial else "started"
                self._say(f"{tid} {verb}: {trial_progress(budget, steps)} ({self._count()})")
            elif state != old and state == "evaluating":
                took = self._took(tid, now)
                self._say(f"{tid} trained ({budget:,} agent steps{took}), evaluating")
            elif state != old and state == "evaluated":
                self._say(f"{tid} finished{self._took(tid, now)} ({self._count()})")
            elif due and state == "training" and tid in self._seen and steps is not None:
                then = self._seen[tid]
                rate = (steps - then[1]) / (now - then[0]) if steps > then[1] else None
                if steps > then[1]:
                    self._seen[tid] = (now, steps)
                self._say(f"{tid}: {trial_progress(budget, steps, rate=rate)}")
        if due:
            self._last_line = now

    # -- helpers -----------------------------------------------------------------------------

    def _folder(self, tid: str) -> Path:
        return self.run / "trials" / tid

    def _count(self) -> str:
        done = sum(state == "evaluated" for state, _ in self._states.values())
        return f"{done} of {len(self.budgets)} trials finished"

    def _took(self, tid: str, now: float) -> str:
        began = self._began.get(tid)
        return "" if began is None else f" in {_duration(now - began)}"

    def _watch(self) -> None:
        while not self._stop.wait(self.poll):
            self.check()

    def _say(self, text: str) -> None:
        print(
            f"sacpid sweep {time.strftime('%H:%M')}: {text}",
            file=self.stream or sys.stderr,
            flush=True,
        )


def _duration(seconds: float) -> str:
    """``"42 s"``, ``"12 min"``, ``"2.5 h"``."""
    if seconds < 90:
        return f"{seconds:.0f} s"
    if seconds < 5400:
        return f"{seconds / 60:.0f} min"
    return f"{seconds / 3600:.1f} h"
