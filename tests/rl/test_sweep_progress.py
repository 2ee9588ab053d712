"""A sweep's progress lines follow its trial folders (toolkit.rl.sweep_progress).

The folders are written by the writers a trial uses (:func:`toolkit.rl.checkpoint.write_checkpoint`
for checkpoints; the policy and evaluation files by name), step by step, and the watcher is
asked to look after each step. The same lines on a real two-trial Ray sweep are checked in
tests/rl/test_sweep.py.
"""

from __future__ import annotations

import io
import re
from pathlib import Path

import pytest

from toolkit.rl.checkpoint import write_checkpoint
from toolkit.rl.sweep import EVALUATION_FILE
from toolkit.rl.sweep_progress import SweepProgress, trial_progress, trial_state


def _checkpoint(run: Path, tid: str, step: int) -> None:
    write_checkpoint(run / "trials" / tid, step, {"model.zip": b"weights"}, {"algo": "sac"})


def _lines(stream: io.StringIO) -> list[str]:
    """The lines written since the last call, without their ``sacpid sweep HH:MM: `` stamp."""
    text = stream.getvalue()
    stream.seek(0)
    stream.truncate()
    return [re.sub(r"^sacpid sweep \d\d:\d\d: ", "", ln) for ln in text.splitlines()]


def test_a_trial_is_reported_as_it_starts_trains_ends_and_is_evaluated(tmp_path: Path) -> None:
    run = tmp_path / "run"
    out = io.StringIO()
    watch = SweepProgress(run, {"c0_seed0": 1000, "c0_seed1": 1000}, interval=0.0, stream=out)
    watch.check()
    assert _lines(out) == []  # nothing written yet: nothing to say
    _checkpoint(run, "c0_seed0", 200)
    watch.check()
    assert _lines(out) == [
        "c0_seed0 started: 200 of 1,000 agent steps (20%) (0 of 2 trials finished)"
    ]
    _checkpoint(run, "c0_seed0", 600)
    watch.check()
    (line,) = _lines(out)
    assert line.startswith("c0_seed0: 600 of 1,000 agent steps (60%), ")
    assert re.search(r"\d+ steps/s, about .* left$", line)
    watch.check()  # no new checkpoint: the steps again, no rate
    assert _lines(out) == ["c0_seed0: 600 of 1,000 agent steps (60%)"]
    (run / "trials" / "c0_seed0" / "policy.zip").write_bytes(b"final")
    watch.check()
    (line,) = _lines(out)
    assert re.fullmatch(r"c0_seed0 trained \(1,000 agent steps in \d+ s\), evaluating", line)
    (run / "trials" / "c0_seed0" / EVALUATION_FILE).write_text("{}")
    watch.check()
    (line,) = _lines(out)
    assert re.fullmatch(r"c0_seed0 finished in \d+ s \(1 of 2 trials finished\)", line)
    watch.check()
    assert _lines(out) == []  # a finished trial is not reported again


def test_a_resumed_sweep_says_where_each_trial_resumes_and_skips_waiting_ones(tmp_path) -> None:
    run = tmp_path / "run"
    for tid, step in (("c0_seed0", 400), ("c0_seed1", 800)):  # left by a killed sweep
        _checkpoint(run, tid, step)
    (run / "trials" / "c0_seed2").mkdir()
    (run / "trials" / "c0_seed2" / EVALUATION_FILE).write_text("{}")  # finished before
    out = io.StringIO()
    budgets = {"c0_seed0": 1000, "c0_seed1": 1000, "c0_seed2": 1000}
    watch = SweepProgress(run, budgets, interval=0.0, stream=out)
    watch.check()
    assert _lines(out) == []  # neither is running yet: their folders have not moved
    _checkpoint(run, "c0_seed1", 1000)
    watch.check()
    assert _lines(out) == [
        "c0_seed1 resumed from 800 agent steps: 1,000 of 1,000 agent steps (100%) "
        "(1 of 3 trials finished)"
    ]  # c0_seed0 waits for the CPUs: no line for it


def test_the_watcher_thread_reports_what_ended_before_it_stopped(tmp_path: Path) -> None:
    run = tmp_path / "run"
    out = io.StringIO()
    with SweepProgress(run, {"c0_seed0": 100}, poll=60.0, stream=out):
        _checkpoint(run, "c0_seed0", 100)
        (run / "trials" / "c0_seed0" / "policy.zip").write_bytes(b"final")
        (run / "trials" / "c0_seed0" / EVALUATION_FILE).write_text("{}")
    assert _lines(out) == ["c0_seed0 finished (1 of 1 trials finished)"]


@pytest.mark.parametrize(
    ("budget", "steps", "rate", "text"),
    [
        (200_000, 50_000, None, "50,000 of 200,000 agent steps (25%)"),
        (200_000, 50_000, 100.0,
         "50,000 of 200,000 agent steps (25%), 100 steps/s, about 25 min left"),
        (200_000, 20_000, 10.0,
         "20,000 of 200,000 agent steps (10%), 10 steps/s, about 5.0 h left"),
        (1000, 990, 1.0, "990 of 1,000 agent steps (99%), 1 steps/s, about 10 s left"),
    ],
)  # fmt: skip
def test_progress_text(budget: int, steps: int, rate: float | None, text: str) -> None:
    assert trial_progress(budget, steps, rate=rate) == text


def test_trial_state_reads_the_newest_checkpoint(tmp_path: Path) -> None:
    assert trial_state(tmp_path / "none") == ("waiting", None)
    for step in (100, 300, 200):  # written out of order: the newest step counts
        _checkpoint(tmp_path, "t", step)
    assert trial_state(tmp_path / "trials" / "t") == ("training", 300)
