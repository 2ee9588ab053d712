"""The safe runtime: an exported bundle's policy and the certified gain law, on a robot.

:class:`SafeGainScheduler` loads a bundle written by ``sacpid export`` (``actor.onnx``, the
certified gain-set file, ``manifest.json``) and maps each decision's observation to the gains
the PID applies, in the env's order (:mod:`toolkit.gain_law`, the very objects the env uses):

1. the ONNX actor's deterministic action (in ``[-1, 1]``, group-major ``Kp, Ki, Kd``);
2. the gain law: delta (at most ``max_delta_fraction`` of the box width per decision) or
   absolute, then the projection onto each action group's box; while the fallback holds, the
   projected nominal gains instead (the action is ignored);
3. the phase schedule: per joint and physics sample, the stance or swing group's gains of its
   leg's planned phase, a switched-to phase held for the certificate's ``phase_samples``;
4. the fallback: a sample that breaks the attitude or height limits (:meth:`observe_sample`)
   or a decision whose tracking error breaks its limit (:meth:`end_decision`) puts the
   projected nominal gains in at once and holds them for ``hold_decisions`` decisions.

It imports only numpy, onnxruntime and the standard library (and :mod:`toolkit.gain_law`,
:mod:`toolkit.gait_phase`, :mod:`toolkit.errors` and :mod:`toolkit._io`, which import nothing
more). :func:`file_sha256` (of :mod:`toolkit._io`) is re-exported here.

Examples
--------
>>> sched = SafeGainScheduler(bundle)  # doctest: +SKIP
>>> sched.reset()                       # doctest: +SKIP
>>> gains = sched.decide(obs)           # doctest: +SKIP
>>> for i in range(sched.samples_per_decision):  # doctest: +SKIP
...     pid.set_gains(sched.joint_gains(i)); step(); sched.observe_sample(i, *attitude())
>>> sched.end_decision(tracking_rms)    # doctest: +SKIP
"""

from __future__ import annotations

__all__ = ["BUNDLE_FORMAT", "BUNDLE_VERSION", "SafeGainScheduler", "file_sha256", "load_manifest"]

import json
import math
from pathlib import Path
from typing import Any

import numpy as np
import onnxruntime as ort

from toolkit._io import file_sha256
from toolkit.errors import ToolkitInputError
from toolkit.gain_law import Fallback, GainLaw, StabilityMonitor
from toolkit.gain_law import select_joint_gains as _select
from toolkit.gait_phase import GaitClock, PhaseSchedule

#: The ``format`` and ``format_version`` of ``manifest.json``.
BUNDLE_FORMAT = "sacpid-deploy-bundle"
BUNDLE_VERSION = 1


def load_manifest(bundle: str | Path) -> dict[str, Any]:
    """A bundle's ``manifest.json``, its format and every listed file's SHA-256 checked.

    Raises
    ------
    ToolkitInputError
        A missing bundle or file, a manifest that is not this format, a file whose hash
        differs from the manifest's.

    Examples
    --------
    >>> load_manifest("no/such/bundle")  # doctest: +ELLIPSIS
    Traceback (most recent call last):
    ...
    toolkit.errors.ToolkitInputError: bundle not found: no/such/bundle...
    """
    root = Path(bundle)
    path = root / "manifest.json"
    if not path.is_file():
        raise ToolkitInputError(f"bundle not found: {root} (no manifest.json)")
    try:
        manifest = json.loads(path.read_text())
    except (OSError, UnicodeDecodeError, ValueError) as exc:
        raise ToolkitInputError(f"{path} is not valid JSON ({exc})") from None
    if not isinstance(manifest, dict) or manifest.get("format") != BUNDLE_FORMAT:
        raise ToolkitInputError(f"{path} is not a {BUNDLE_FORMAT} manifest")
    if manifest.get("format_version") != BUNDLE_VERSION:
        raise ToolkitInputError(
            f"{path}: format_version {manifest.get('format_version')!r}, this runtime reads "
            f"{BUNDLE_VERSION}; export the policy again"
        )
    for name, entry in manifest["files"].items():
        f = root / name
        if not f.is_file():
            raise ToolkitInputError(f"bundle {root} lacks {name}")
        if file_sha256(f) != entry["sha256"]:
            raise ToolkitInputError(
                f"bundle {root}: {name} does not match the manifest's SHA-256 (edited or "
                "corrupt); export again"
            )
    return manifest


class SafeGainScheduler:
    """The gains to apply, decision by decision and sample by sample, from a bundle.

    Parameters
    ----------
    bundle : path-like
        A folder written by ``sacpid export``.
    threads : int
        onnxruntime threads (1: the decision is a few small matrix products).

    Attributes
    ----------
    manifest : dict
        The bundle's manifest (observation layout, action mapping, rates, schedule).
    samples_per_decision : int
        Physics/PID samples per decision (``joint_hz / decision_hz``).
    dt : float
        PID period, s.
    law : toolkit.gain_law.GainLaw
    schedule : toolkit.gait_phase.PhaseSchedule
    fallback : toolkit.gain_law.Fallback
    monitor : toolkit.gain_law.StabilityMonitor
    """

    def __init__(self, bundle: str | Path, *, threads: int = 1) -> None:
        self.manifest = load_manifest(bundle)
        try:
            self._configure(self.manifest)
        except (KeyError, IndexError, TypeError, ValueError) as exc:
            if isinstance(exc, ToolkitInputError):
                raise
            raise ToolkitInputError(
                f"bundle {bundle}: malformed manifest.json ({type(exc).__name__}: {exc})"
            ) from None
        opts = ort.SessionOptions()
        opts.intra_op_num_threads = opts.inter_op_num_threads = max(1, int(threads))
        opts.execution_mode = ort.ExecutionMode.ORT_SEQUENTIAL
        self._session = ort.InferenceSession(
            str(Path(bundle) / "actor.onnx"), opts, providers=["CPUExecutionProvider"]
        )
        inp = self._session.get_inputs()[0]
        if inp.shape[-1] != self.obs_size:
            raise ToolkitInputError(
                f"bundle {bundle}: actor.onnx reads {inp.shape[-1]} observations, the "
                f"manifest {self.obs_size}"
            )
        out = self._session.get_outputs()[0]
        if isinstance(out.shape[-1], int) and out.shape[-1] != self.law.action_size:
            raise ToolkitInputError(
                f"bundle {bundle}: actor.onnx gives {out.shape[-1]} actions, the manifest "
                f"{self.law.action_size}"
            )
        self._in_name, self._out_names = inp.name, [out.name]
        # The decision's buffers, bound once: the actor reads the observation from and writes
        # the action into memory allocated here (io_binding skips run()'s per-call feed
        # validation and output allocation: about 5 us of a decision).
        self._obs = np.zeros((1, self.obs_size), dtype=np.float32)
        self._action = np.zeros((1, self.law.action_size), dtype=np.float32)
        self._binding = self._session.io_binding()
        for bind, name, buf in (
            (self._binding.bind_input, inp.name, self._obs),
            (self._binding.bind_output, out.name, self._action),
        ):
            bind(name, "cpu", 0, np.float32, list(buf.shape), buf.ctypes.data)
        self._clip_hi, self._clip_lo = np.float32(self.obs_clip), np.float32(-self.obs_clip)
        self._gains = self._initial
        self._decision_gains = self._gains
        self._trip: int | None = None
        self._watching = False
        self._t = 0.0
        self._ready = False
        self.last_action = np.zeros(self.law.action_size, dtype=np.float32)

    def _configure(self, m: dict[str, Any]) -> None:
        """The law, schedule, monitor and fallback from the manifest."""
        act, grp, ph, fb = m["action"], m["grouping"], m["phase_schedule"], m["fallback"]
        self.samples_per_decision = int(m["rates"]["samples_per_decision"])
        self.dt = float(m["rates"]["dt"])
        self.obs_size, self.obs_clip = int(m["observation"]["size"]), m["observation"]["clip"]
        self.law = GainLaw(
            np.array(act["lower"]), np.array(act["upper"]), np.array(act["nominal"]),
            act["mode"], act["max_delta_fraction"], act["project"],
        )  # fmt: skip
        self._initial = self.law.project(np.array(act["initial"], dtype=float))
        self._fallback_gains = self.law.fallback_gains()  # constant: the projected nominal gains
        # GainLaw.apply_into's workspace: the requested gains (never handed out); the applied
        # gains are a new array per decision (decide() returns them: a caller may keep them).
        self._requested = np.zeros(self.law.shape)
        self._joint_group = np.array(grp["joint_group"], dtype=np.intp)
        self._leg_of_joint = np.array(grp["leg_of_joint"], dtype=np.intp)
        self._contact_dependent = bool(grp["contact_dependent"])
        clock = GaitClock(float(ph["period"]), float(ph["duty"]), tuple(ph["offsets"]))
        hold = ph["min_samples"]
        self.schedule = PhaseSchedule(clock, None if hold is None else (hold[0], hold[1]))
        self._track, self._standing = bool(ph["track_phases"]), bool(ph["standing_reset"])
        self._fallback_on = bool(fb["enabled"])
        self.monitor = StabilityMonitor(
            fb["monitor_angle"], fb["monitor_height"], fb["monitor_tracking_rad"]
        )
        self.fallback = Fallback(int(fb["hold_decisions"]))

    # ------------------------------------------------------------------ state
    @property
    def gains(self) -> np.ndarray:
        """The action groups' gains ``(n_groups, 3)`` applied now (a copy; the observation's
        gains part is :meth:`observation_gains`)."""
        return self._gains.copy()

    @property
    def t(self) -> float:
        """The gait clock, s: 0 at :meth:`reset`, then ``t += dt`` per sample run."""
        return self._t

    @property
    def fallback_active(self) -> bool:
        """Whether the nominal gains are held (actions ignored)."""
        return self.fallback.active

    def observation_gains(self) -> np.ndarray:
        """The observation's gains part: the current gains over their boxes, in ``[-1, 1]``,
        flat and group-major (float64; the observation is cast to float32 as a whole)."""
        return self.law.normalised(self._gains).ravel()

    # ------------------------------------------------------------------ the loop
    def reset(self, t: float = 0.0) -> np.ndarray:
        """Start an episode (the robot standing, before the gait); returns the joint gains
        ``(n_joints, 3)`` to settle with: the initial gains, every leg in stance under a
        certificate, else the plan's phase at ``t``."""
        self._gains = self._decision_gains = self._initial
        self.schedule.reset(t, standing=self._standing)
        self.fallback.reset()
        self._trip, self._watching, self._t, self._ready = None, False, float(t), True
        return self._joint(self._gains, self.schedule.contacts)

    def act(self, obs: np.ndarray) -> np.ndarray:
        """The policy's deterministic action ``(action_size,)`` float32 for an observation
        (NaN read as 0, each entry clipped to ``[-clip, clip]``, as the env builds it).

        Raises
        ------
        ToolkitInputError
            When ``obs`` does not hold ``observation.size`` numbers.
        """
        x = self._obs
        try:
            size = obs.size if isinstance(obs, np.ndarray) else np.size(obs)
            if size != self.obs_size:  # (assigning a scalar would broadcast it)
                raise ValueError
            x[0] = obs  # one cast into the preallocated input (a decision allocates little)
        except (TypeError, ValueError):
            got = obs.size if isinstance(obs, np.ndarray) else "a different number of"
            raise ToolkitInputError(
                f"observation must have {self.obs_size} values, got {got}"
            ) from None
        # The clip, then NaN to 0: min/max keep NaN and 0 is inside the clip, so this is the
        # env's NaN-then-clip. After the clip only a NaN makes the dot product non-finite:
        # one cheap test instead of an isnan mask per decision.
        np.minimum(x, self._clip_hi, out=x)
        np.maximum(x, self._clip_lo, out=x)
        row = x[0]
        if not math.isfinite(row.dot(row)):
            np.copyto(x, 0.0, where=np.isnan(x))
        self._session.run_with_iobinding(self._binding)
        return self._action[0].copy()  # a new array per call: callers keep actions

    def decide(self, obs: np.ndarray, t: float | None = None) -> np.ndarray:
        """One decision: the action groups' gains ``(n_groups, 3)`` to apply from now on.

        Parameters
        ----------
        obs : ndarray, shape (observation.size,)
            Built as the manifest's ``observation`` says, at the decision's start.
        t : float or None
            Gait clock at the decision's start; ``None`` uses the scheduler's (:attr:`t`).
        """
        if not self._ready:
            raise ToolkitInputError("call reset() before decide()")
        if t is not None:
            self._t = float(t)
        action = self.last_action = self.act(obs)
        if self.fallback.remaining:  # held: the nominal gains, projected (action ignored)
            applied = self._fallback_gains.copy()
        else:  # GainLaw.decide's floats: the law itself, into the preallocated workspace
            applied = self.law.apply_into(self._gains, action, self._requested)
        self._gains = self._decision_gains = applied
        self._trip = None
        self._watching = self._fallback_on and not self.fallback.active
        if self._track:
            self.schedule.begin(self._t, self.dt, self.samples_per_decision)
        else:
            self.schedule.hold(self._t)
        return applied

    def joint_gains(self, sample: int) -> np.ndarray:
        """Per-joint gains ``(n_joints, 3)`` for sample ``sample`` (0-based) of the decision:
        the decision's gains (the fallback's from the trip on), each joint in its leg's phase.
        """
        n = self.samples_per_decision
        if not 0 <= sample < n:
            raise ToolkitInputError(f"sample must be in 0..{n - 1}, got {sample}")
        # Before a trip in this decision, the decision's gains; from it on, the fallback's.
        trip = self._trip
        gains = self._gains if trip is None or sample >= trip else self._decision_gains
        phases = self.schedule.phases
        contacts = phases[min(sample, len(phases) - 1)]
        return self._joint(gains, contacts)

    def observe_sample(self, sample: int, roll: float, pitch: float, height: float) -> bool:
        """After sample ``sample`` ran: the base roll, pitch (rad) and height (m) it measured.
        Returns whether the monitor tripped now: the fallback gains apply from the next
        sample on (once per decision; not while a fallback holds)."""
        if not (self._watching and self.monitor.tripped(roll, pitch, height)):
            return False
        self._watching = False
        self._trip = int(sample) + 1
        self.fallback.trigger()
        self._gains = self._fallback_gains.copy()
        return True

    def end_decision(
        self, tracking_rms: float | None = None, samples_run: int | None = None
    ) -> None:
        """Close the decision: commit the phases of the ``samples_run`` samples that ran
        (default all), check the joint RMS tracking error (rad) against the monitor, advance
        the fallback's hold and the gait clock."""
        n = self.samples_per_decision if samples_run is None else int(samples_run)
        if self._track:
            self.schedule.commit(n)
        tripped = self._trip is not None
        if (
            self._fallback_on
            and n
            and tracking_rms is not None
            and not tripped
            and not self.fallback.active
            and self.monitor.tracking_tripped(tracking_rms)
        ):
            tripped = True
            self.fallback.trigger()
            self._gains = self._fallback_gains.copy()
        if not tripped:
            self.fallback.tick()
        t, dt = self._t, self.dt
        for _ in range(n):  # accumulated per sample, as the simulation's clock
            t += dt
        self._t = t

    # ------------------------------------------------------------------ internals
    def _joint(self, gains: np.ndarray, contacts: np.ndarray) -> np.ndarray:
        return _select(gains, self._joint_group, self._leg_of_joint, contacts,
                       self._contact_dependent)  # fmt: skip
