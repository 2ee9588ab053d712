"""A shipped policy as an ONNX actor bundle, and how evaluation finds a policy's files.

A *policy bundle* (``sacpid export --ship``, :mod:`toolkit.deploy.ship`) is the folder
``NAME/`` holding

- ``actor.onnx``: the deterministic actor (what ``predict(obs, deterministic=True)`` of the
  trained zip returns, checked within 1e-5 when the bundle was written);
- ``NAME.json``: the policy's training metadata, byte for byte the zip's ``.json`` sidecar
  (training setting, env config, gain set, algo, seed, ...);
- ``NAME.csv``: its training curve;
- ``manifest.json``: format, the SHA-256 of each file, the source zip's SHA-256, the parity
  check's largest error, provenance.

:func:`policy_source` says what a ``--policy`` path is: a model zip, a policy bundle, or a
deploy bundle of ``sacpid export`` (each bundle also by its ``manifest.json`` or
``actor.onnx``). A ``X.zip`` that no longer exists beside its bundle ``X/`` reads the bundle:
the shipped zips were converted, and the commands recorded in ``data/results`` name them.
:class:`OnnxPolicy` runs the actor with onnxruntime, as SB3's deterministic ``predict``.

Examples
--------
>>> policy_source("no/such.zip")  # doctest: +ELLIPSIS
Traceback (most recent call last):
...
toolkit.errors.ToolkitInputError: policy not found: no/such.zip
"""

from __future__ import annotations

__all__ = [
    "POLICY_BUNDLE_FORMAT",
    "POLICY_BUNDLE_VERSION",
    "OnnxPolicy",
    "PolicySource",
    "deploy_bundle_metadata",
    "load_policy_manifest",
    "policy_source",
]

import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from toolkit.errors import ToolkitInputError

#: The ``format`` and ``format_version`` of a policy bundle's ``manifest.json``.
POLICY_BUNDLE_FORMAT = "sacpid-policy-bundle"
POLICY_BUNDLE_VERSION = 1


@dataclass(frozen=True)
class PolicySource:
    """Where a policy's files are.

    Attributes
    ----------
    kind : str
        ``"zip"`` (a model zip with its ``.json`` sidecar), ``"bundle"`` (a policy bundle)
        or ``"deploy"`` (a deploy bundle of ``sacpid export``).
    path : Path
        The zip, or the bundle's folder.
    metadata : Path or None
        The ``.json`` metadata (``None`` for a deploy bundle: its manifest holds it).
    curve : Path
        Where its training curve would be (``x.csv``, ``NAME/NAME.csv``).
    """

    kind: str
    path: Path
    metadata: Path | None
    curve: Path

    @property
    def onnx(self) -> Path | None:
        """The bundle's ``actor.onnx`` (``None`` for a zip)."""
        return None if self.kind == "zip" else self.path / "actor.onnx"


def policy_source(policy: str | Path) -> PolicySource:
    """What the ``--policy`` path ``policy`` is (see the module docstring).

    Raises
    ------
    ToolkitInputError
        When nothing is there, or a folder is not a bundle.

    Examples
    --------
    >>> policy_source("data/policies/sac_paper").kind
    'bundle'
    >>> policy_source("data/policies/sac_paper.zip").path.name  # converted: its bundle
    'sac_paper'
    """
    p = Path(policy)
    if p.is_file() and (p.name == "manifest.json" or p.suffix == ".onnx"):
        if (p.parent / "manifest.json").is_file():
            p = p.parent
    elif not p.exists() and p.suffix == ".zip" and (p.with_suffix("") / "manifest.json").is_file():
        p = p.with_suffix("")  # a converted zip: its bundle
    if p.is_dir():
        manifest = p / "manifest.json"
        if not manifest.is_file():
            raise ToolkitInputError(f"policy {p} is a folder but no bundle (no manifest.json)")
        fmt = _read_json(manifest).get("format")
        if fmt == POLICY_BUNDLE_FORMAT:
            m = load_policy_manifest(p)
            return PolicySource("bundle", p, p / m["metadata"], p / m["curve"])
        from toolkit.deploy.runtime import BUNDLE_FORMAT

        if fmt == BUNDLE_FORMAT:
            return PolicySource("deploy", p, None, p / f"{p.name}.csv")
        raise ToolkitInputError(f"{manifest} is neither a policy nor a deploy bundle manifest")
    if not p.is_file():
        raise ToolkitInputError(f"policy not found: {p}")
    return PolicySource("zip", p, p.with_suffix(".json"), p.with_suffix(".csv"))


def load_policy_manifest(bundle: str | Path) -> dict[str, Any]:
    """A policy bundle's ``manifest.json``, its format and every file's SHA-256 checked.

    Raises
    ------
    ToolkitInputError
        A missing manifest or file, another format, a file whose hash differs.

    Examples
    --------
    >>> m = load_policy_manifest("data/policies/sac_paper")
    >>> m["parity"]["max_abs_error"] <= m["parity"]["tolerance"] == 1e-5
    True
    """
    from toolkit.deploy.runtime import file_sha256

    root = Path(bundle)
    path = root / "manifest.json"
    if not path.is_file():
        raise ToolkitInputError(f"bundle not found: {root} (no manifest.json)")
    m = _read_json(path)
    if m.get("format") != POLICY_BUNDLE_FORMAT:
        raise ToolkitInputError(f"{path} is not a {POLICY_BUNDLE_FORMAT} manifest")
    if m.get("format_version") != POLICY_BUNDLE_VERSION:
        raise ToolkitInputError(
            f"{path}: format_version {m.get('format_version')!r}, this toolkit reads "
            f"{POLICY_BUNDLE_VERSION}; ship the policy again"
        )
    try:
        files = dict(m["files"])
        for key in ("metadata", "curve"):
            if m[key] not in files:
                raise KeyError(f"{key} {m[key]!r} not among the files")
    except (KeyError, TypeError, ValueError) as exc:
        raise ToolkitInputError(f"{path}: malformed manifest ({exc})") from None
    for name, entry in files.items():
        f = root / name
        if not f.is_file():
            raise ToolkitInputError(f"bundle {root} lacks {name}")
        if file_sha256(f) != entry["sha256"]:
            raise ToolkitInputError(
                f"bundle {root}: {name} does not match the manifest's SHA-256 (edited or "
                "corrupt); ship the policy again"
            )
    return m


def deploy_bundle_metadata(bundle: str | Path) -> dict[str, Any]:
    """The policy metadata a deploy bundle's (checked) manifest records, in the keys of a
    ``.json`` sidecar: ``algo``, ``backend``, ``seed``, ``steps``, ``setting``, ``env_config``
    (its gain set the bundle's own copy, whose hash the manifest checks) and ``gain_set``.

    Examples
    --------
    >>> deploy_bundle_metadata("no/such/bundle")  # doctest: +ELLIPSIS
    Traceback (most recent call last):
    ...
    toolkit.errors.ToolkitInputError: bundle not found: no/such/bundle...
    """
    from toolkit.deploy.runtime import load_manifest

    root = Path(bundle)
    m = load_manifest(root)
    try:
        pol, gs = m["policy"], m["gain_set"]
        env_config = dict(m["env_config"], gain_set=str(root / gs["file"]))
        return {
            "algo": pol["algo"],
            "backend": pol.get("backend", "sb3"),
            "seed": pol.get("seed"),
            "steps": pol.get("steps"),
            "setting": dict(m["setting"]),
            "env_config": env_config,
            "gain_set": {"path": env_config["gain_set"], "certified": True, "sha256": gs["sha256"]},
            "source": pol.get("source"),
            "source_sha256": pol.get("sha256"),
        }
    except (KeyError, TypeError) as exc:
        raise ToolkitInputError(f"bundle {root}: malformed manifest.json ({exc})") from None


class OnnxPolicy:
    """A bundle's ONNX actor with SB3's ``predict`` signature (deterministic only).

    Parameters
    ----------
    onnx : path-like
        ``actor.onnx`` of a bundle.
    threads : int
        onnxruntime threads.

    Examples
    --------
    >>> pol = OnnxPolicy("data/policies/sac_paper/actor.onnx")
    >>> action, state = pol.predict(np.zeros(pol.obs_size, np.float32), deterministic=True)
    >>> action.shape, action.dtype, state
    ((18,), dtype('float32'), None)
    """

    def __init__(self, onnx: str | Path, *, threads: int = 1) -> None:
        import onnxruntime as ort

        opts = ort.SessionOptions()
        opts.intra_op_num_threads = opts.inter_op_num_threads = max(1, int(threads))
        self._session = ort.InferenceSession(str(onnx), opts, providers=["CPUExecutionProvider"])
        inp = self._session.get_inputs()[0]
        self._in, self.obs_size = inp.name, int(inp.shape[-1])
        self._out = [self._session.get_outputs()[0].name]

    def predict(
        self, obs: np.ndarray, state: Any = None, episode_start: Any = None,
        deterministic: bool = False,
    ) -> tuple[np.ndarray, None]:  # fmt: skip
        """The deterministic action of one observation ``(obs_size,)`` or a batch
        ``(n, obs_size)``, float32 (SB3 casts to float32 likewise)."""
        if not deterministic:
            raise ToolkitInputError("an ONNX actor gives the deterministic action only")
        x = np.asarray(obs, dtype=np.float32)
        single = x.ndim == 1
        if x.shape[-1] != self.obs_size:
            raise ToolkitInputError(
                f"observation must have {self.obs_size} values, got {x.shape[-1]}"
            )
        out = self._session.run(self._out, {self._in: x.reshape(-1, self.obs_size)})[0]
        return (out[0] if single else out), None


def _read_json(path: Path) -> dict[str, Any]:
    try:
        doc = json.loads(path.read_text())
    except (OSError, UnicodeDecodeError, ValueError) as exc:
        raise ToolkitInputError(f"{path} is not valid JSON ({exc})") from None
    if not isinstance(doc, dict):
        raise ToolkitInputError(f"{path} must be a JSON object")
    return doc
