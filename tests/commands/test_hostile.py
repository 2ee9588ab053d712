"""Hostile input through the whole command line: one line, exit 2, no traceback, nothing written.

A table of bad numbers, bad names, malformed files and unwritable paths for every subcommand.
Each case runs ``sacpid`` in-process and must be refused before any work: exit status 2, one
line on stderr naming the problem (the fragment given), no traceback, and no file left behind
in the scratch folder the paths point into.
"""

from __future__ import annotations

import contextlib
import io
import json
import os
from pathlib import Path

import pytest

from toolkit.cli import main

ROOT = Path(__file__).resolve().parents[2]
CONFIG = "configs/sac_solo12.toml"
SWEEP = "configs/sweep_sac_paper_switching.toml"

#: Subcommand -> (arguments that make it otherwise runnable, its output options: flag -> kind).
COMMANDS: dict[str, tuple[list[str], dict[str, str]]] = {
    "certify": (["certify"], {"--out": "file"}),
    "report": (["report"], {"--out": "file"}),
    "simulate": (["simulate", "--seconds", "0.5"], {"--gif": "gif", "--baseline": "file"}),
    "train": (["train", "--config", CONFIG], {"--out": "dir"}),
    "tune": (["tune", "--config", CONFIG], {"--out": "file"}),
    "evaluate": (["evaluate", "--baselines", "hand"], {"--json": "file", "--plots": "dir"}),
    "curves": (
        ["curves", "--policy", "a=data/policies/sac_paper/sac_paper.csv"],
        {"--json": "file"},
    ),
    "validate": (["validate"], {"--out": "file"}),
    "notebooks": (["notebooks"], {"--out": "dir"}),
    "falsify": (["falsify", "--seconds", "0.5"], {"--json": "file", "--plot": "file"}),
    "sweep": (["sweep", "--config", SWEEP], {"--out": "dir", "--results": "file"}),
}


def _bad_paths(kind: str) -> list[tuple[str, str]]:
    """(path template, expected message fragment) of outputs that cannot be written.

    ``{tmp}`` is the scratch folder; ``{tmp}/afile`` is a file there, ``{tmp}/adir`` a folder.
    """
    name = "x.gif" if kind == "gif" else "x.json"
    cases = [
        (f"/proc/{name}", "cannot create a file in /proc"),
        (f"/proc/sub/deeper/{name}", "cannot create a file in /proc"),
        ("{tmp}/afile/" + name, "is not a folder"),
        ("{tmp}/afile/a/b/" + name, "is not a folder"),
    ]
    if kind == "dir":
        cases.append(("{tmp}/afile", "exists and is not a folder"))
    else:
        cases.append(("{tmp}/adir", "is a folder, not a file"))
    return cases


OUTPUT_CASES = [
    pytest.param(
        [*base, flag, path],
        fragment,
        id=f"{cmd}{flag}={path.replace('{tmp}', 'TMP')}",
    )
    for cmd, (base, outs) in COMMANDS.items()
    for flag, kind in outs.items()
    for path, fragment in _bad_paths(kind)
]
# Options that need an output to run at all get a valid one, so only the option tested is bad.
_NEEDS_OUT = {"certify", "report", "tune"}


def _with_out(argv: list[str]) -> list[str]:
    if argv[0] in _NEEDS_OUT and "--out" not in argv:
        return [*argv, "--out", "{tmp}/ok.out"]
    return argv


#: Shared numeric options: (subcommand arguments, flag, bad value, message fragment).
_NUMBER_OPTIONS = {
    "--seed": (
        ["certify"],
        ["simulate"],
        ["tune", "--config", CONFIG],
        ["train", "--config", CONFIG],
        ["falsify"],
    ),
    "--seconds": (
        ["simulate"],
        ["tune", "--config", CONFIG],
        ["evaluate", "--baselines", "hand"],
        ["falsify"],
    ),
    "--decision-hz": (["certify"],),
    "--episodes": (["evaluate", "--baselines", "hand"],),
    "--workers": (["evaluate", "--baselines", "hand"], ["train", "--config", CONFIG]),
    "--seeds": (["tune", "--config", CONFIG],),
    "--steps": (["train", "--config", CONFIG],),
    "--sim-seconds": (["demo"],),
    "--cpus": (["sweep", "--config", SWEEP],),
}
_BAD_VALUES = {
    "--seed": [("-1", "--seed must be an integer"), ("99999999999", "--seed must be an integer"),
               ("abc", "invalid int value"), ("1.5", "invalid int value")],
    "--seconds": [("0", "--seconds must lie in"), ("-2", "--seconds must lie in"),
                  ("nan", "--seconds must lie in"), ("inf", "--seconds must lie in"),
                  ("1e9", "--seconds must lie in"), ("ten", "invalid float value")],
    "--decision-hz": [("-50", "--decision-hz must lie in"), ("0", "--decision-hz must lie in"),
                      ("nan", "--decision-hz must lie in"), ("5000", "--decision-hz must lie in")],
    "--episodes": [("0", "--episodes must be an integer"), ("-3", "--episodes must be an integer")],
    "--workers": [("0", "--workers must be an integer"), ("100000", "--workers must be an integer")],  # noqa: E501
    "--seeds": [("0", "--seeds must be an integer"), ("-1", "--seeds must be an integer")],
    "--steps": [("0", "--steps must be an integer"), ("-5", "--steps must be an integer")],
    "--sim-seconds": [("-1", "--sim-seconds must lie in"), ("nan", "--sim-seconds must lie in")],
    "--cpus": [("0", "--cpus must be an integer"), ("5000", "--cpus must be an integer"),
               ("two", "invalid int value")],
}  # fmt: skip
NUMBER_CASES = [
    pytest.param(_with_out([*base, flag, value]), fragment, id=f"{base[0]}{flag}={value}")
    for flag, bases in _NUMBER_OPTIONS.items()
    for base in bases
    for value, fragment in _BAD_VALUES[flag]
]

_GAIN_CASES = [(flag, value) for flag in ("--kp", "--ki", "--kd") for value in ("nan", "-1", "inf")]
GAIN_CASES = [
    pytest.param(["margins", *head, flag, value], f"{flag}", id=f"margins{tag}{flag}={value}")
    for head, tag in ((["--robot", "solo12"], "-robot"), (["--num", "1", "--den", "1", "1"], "-tf"))
    for flag, value in _GAIN_CASES
] + [
    pytest.param(["report", "--out", "{tmp}/r.html", flag, value], flag, id=f"report{flag}={value}")
    for flag, value in _GAIN_CASES
]

NAME_CASES = [
    pytest.param([*argv, "--robot", "nosuchbot"], "nosuchbot", id=f"{argv[0]}-unknown-robot")
    for argv in (["linearize"], ["margins"], ["certify", "--out", "{tmp}/g.json"],
                 ["report", "--out", "{tmp}/r.html"], ["simulate"], ["demo", "--no-sim"],
                 ["validate", "--out", "{tmp}/v.json"])
] + [
    pytest.param(argv, "XYZ", id=f"{argv[0]}-unknown-group")
    for argv in (["linearize", "--group", "XYZ"], ["margins", "--group", "XYZ"],
                 ["validate", "--group", "XYZ", "--out", "{tmp}/v.json"])
] + [
    pytest.param(["simulate", "--terrain", t], "terrain", id=f"simulate-terrain={t}")
    for t in ("bumpy", "rough:9", "rough:-1", "rough:x")
] + [
    pytest.param(["evaluate", "--baselines", "hand", "--terrain", t], "terrain",
                 id=f"evaluate-terrain={t}")
    for t in ("bumpy", "rough:x", "flat,,bumpy", "rough:9", "rough:-1")
] + [
    pytest.param(["simulate", "--gains", g], "--gains", id=f"simulate-gains={g}")
    for g in ("3,0", "a,b,c", "3,0,-1", "banana")
] + [
    pytest.param(["evaluate", "--baselines", "nosuch"], "nosuch", id="evaluate-unknown-baseline"),
    pytest.param(["evaluate", "--baselines", ""], "nothing to evaluate", id="evaluate-nothing"),
    pytest.param(["evaluate", "--baselines", "hand", "--seed", "5"], "10000", id="evaluate-train-seed"),  # noqa: E501
    pytest.param(["simulate", "--gif", "{tmp}/x.png"], ".gif", id="simulate-gif-suffix"),
    pytest.param(["certify", "--samples", "10", "--out", "{tmp}/g.json"], "--samples", id="certify-samples"),  # noqa: E501
    pytest.param(["certify", "--switching", "--ki-floor", "0", "--out", "{tmp}/g.json"], "--ki-floor", id="certify-ki-floor-0"),  # noqa: E501
    pytest.param(["certify", "--switching", "--ki-floor", "1.5", "--out", "{tmp}/g.json"], "--ki-floor", id="certify-ki-floor-big"),  # noqa: E501
    pytest.param(["certify", "--switching", "--margin-only", "--out", "{tmp}/g.json"], "--margin-only", id="certify-switching-and-margin-only"),  # noqa: E501
    pytest.param(["margins", "--num", "1"], "--den", id="margins-num-without-den"),
    pytest.param(["margins", "--num", "1", "2", "3", "--den", "1", "1"], "improper", id="margins-improper"),  # noqa: E501
    pytest.param(["margins", "--num", "1", "--den", "0", "0"], "--den", id="margins-zero-den"),
    pytest.param(["margins", "--num", "1", "--den", "1", "1", "--kd", "1"], "filter", id="margins-kd-no-filter"),  # noqa: E501
    pytest.param(["margins", "--robot", "solo12", "--dt", "0.01"], "mismatched", id="margins-dt"),
    pytest.param(["nosuchcommand"], "invalid choice", id="unknown-command"),
    pytest.param(["margins", "--bogus-flag"], "unrecognized", id="unknown-flag"),
    pytest.param(["train"], "--config", id="train-no-config"),
    pytest.param(["notebooks", "nosuch"], "unknown notebook 'nosuch'", id="notebooks-unknown"),
    pytest.param(["notebooks", "01_gain_stability", "nosuch.ipynb"], "nosuch.ipynb",
                 id="notebooks-one-unknown"),
    pytest.param(["notebooks", "--src", "{tmp}/missing"], "not a folder", id="notebooks-src-missing"),  # noqa: E501
    pytest.param(["notebooks", "--src", "{tmp}/afile"], "not a folder", id="notebooks-src-file"),
    pytest.param(["notebooks", "--src", "{tmp}/adir"], "no .ipynb", id="notebooks-src-empty"),
    pytest.param(["notebooks", "--out", "notebooks"], "is the --src folder", id="notebooks-out-is-src"),  # noqa: E501
    pytest.param(["notebooks", "--cell-timeout", "0"], "--cell-timeout", id="notebooks-timeout-0"),
    pytest.param(["notebooks", "--cell-timeout", "-5"], "--cell-timeout", id="notebooks-timeout-neg"),  # noqa: E501
    pytest.param(["notebooks", "--cell-timeout", "nan"], "--cell-timeout", id="notebooks-timeout-nan"),  # noqa: E501
    pytest.param(["notebooks", "--cell-timeout", "soon"], "invalid float value",
                 id="notebooks-timeout-word"),
] + [
    pytest.param(["falsify", "--terrain", t], "terrain", id=f"falsify-terrain={t}")
    for t in ("bumpy", "rough:9", "rough:x")
] + [
    pytest.param(["falsify", "--max-delta", v], "--max-delta", id=f"falsify-max-delta={v}")
    for v in ("0", "1.5", "nan", "-0.2")
] + [
    pytest.param(["falsify", "--pairs", v], "--pairs", id=f"falsify-pairs={v}")
    for v in ("0:8", "a:b", "3", "1:2:3")
] + [
    pytest.param(["falsify", "--plot", "{tmp}/x.gif"], ".png", id="falsify-plot-suffix"),
    pytest.param(["falsify", "--pairs", "none", "--no-bang-bang"], "nothing to falsify",
                 id="falsify-nothing"),
    pytest.param(["falsify", "--env-config", "{tmp}/none.toml"], "env config file not found",
                 id="falsify-env-config-missing"),
    pytest.param(["falsify", "--gainset", "data/gainsets/go1_switching.json"], "--env-config",
                 id="falsify-other-robot"),
]  # fmt: skip


def _shipped_set(**changes: object) -> str:
    """``data/gainsets/solo12.json`` with top-level keys changed."""
    doc = json.loads((ROOT / "data/gainsets/solo12.json").read_text())
    return json.dumps({**doc, **changes})


LEGACY = "data/gainsets/solo12_scheduled.json"
_LEGACY_CONFIG = (
    'steps = 100\n[env]\nid = "toolkit/Solo12GainTuning-v0"\n'
    f'[env.overrides]\ngain_set = "{LEGACY}"\ngrouping = "stance_swing"\n'
)


def _tuned_legacy_false() -> str:
    """The shipped tuned schedule, its env config saying the legacy set was not acknowledged."""
    doc = json.loads((ROOT / "data/baselines/tuned_paper_scheduled.json").read_text())
    doc["env_config"]["legacy_gain_set"] = False
    return json.dumps(doc)


def _legacy_policy(tmp: Path) -> dict[str, Path]:
    """A policy zip whose metadata records the legacy set with ``legacy_gain_set`` false."""
    import zipfile

    p = tmp / "policy_legacy.zip"
    with zipfile.ZipFile(p, "w") as zf:
        zf.writestr("data", "{}")
        zf.writestr("policy.pth", b"weights")
    meta = {"algo": "sac", "seed": 0, "setting": {"feedforward": None},
            "env_config": {"gain_set": LEGACY, "grouping": "stance_swing",
                           "legacy_gain_set": False}}  # fmt: skip
    p.with_suffix(".json").write_text(json.dumps(meta))
    return {"policy_legacy": p}


def _malformed_files(tmp: Path) -> dict[str, Path]:
    """Broken inputs of every file kind the CLI reads."""
    files = {
        "spec_not_toml": ("spec.toml", "min_gain_margin_db = = 6\n"),
        "spec_unknown_key": ("spec2.toml", "[margins]\nmin_gain_margin_dbb = 6.0\n"),
        "gainset_not_json": ("gs.json", '{"robot": '),
        "gainset_empty": ("gs0.json", ""),
        "gainset_list": ("gs1.json", "[1, 2, 3]"),
        "config_not_toml": ("cfg.toml", "algo = \n"),
        "config_unknown_key": ("cfg2.toml", 'algo = "sac"\nsteps = 100\nbogus = 1\n'),
        "config_bad_algo": ("cfg3.toml", 'algo = "ppo"\nsteps = 100\n'),
        "tuned_not_json": ("tuned.json", "{"),
        "config_net_arch": ("cfg4.toml", '[learning]\nnet_arch = ["a", "b"]\n'),
        "config_device": ("cfg5.toml", '[learning]\ndevice = "banana"\n'),
        "config_bool_batch": ("cfg6.toml", "[learning]\nbatch_size = true\n"),
        "config_bool_interval": ("cfg7.toml", "[checkpoint]\ninterval = false\n"),
        "config_gamma": ("cfg8.toml", "[learning]\ngamma = 1.5\n"),
        "sweep_not_toml": ("sweep_a.toml", "base = \n"),
        "sweep_unknown_key": ("sweep_b.toml", f'base = "{CONFIG}"\nseedz = [0]\n'),
        "sweep_bad_algo": ("sweep_c.toml", f'base = "{CONFIG}"\n[grid]\nalgo = ["ppo"]\n'),
        "sweep_bad_bound": (
            "sweep_d.toml",
            f'base = "{CONFIG}"\n[grid.env]\nmax_delta_fraction = [0, 0.2]\n',
        ),
        "sweep_bad_weight": ("sweep_e.toml", f'base = "{CONFIG}"\n[grid.env]\nw_powr = [1.0]\n'),
        "sweep_no_base": ("sweep_f.toml", "seeds = [0]\n"),
        "sweep_missing_base": ("sweep_g.toml", 'base = "nosuch/base.toml"\n'),
        "sweep_train_seed": ("sweep_h.toml", f'base = "{CONFIG}"\n[evaluation]\nseed = 3\n'),
        "sweep_bad_steps": ("sweep_i.toml", f'base = "{CONFIG}"\n[grid]\nsteps = [0]\n'),
        "sweep_bad_seeds": ("sweep_j.toml", f'base = "{CONFIG}"\nseeds = [-1]\n'),
        "sweep_bad_episodes": (
            "sweep_k.toml",
            f'base = "{CONFIG}"\n[evaluation]\nepisodes = 1.5\n',
        ),
        "sweep_bad_baseline": (
            "sweep_l.toml",
            f'base = "{CONFIG}"\n[evaluation]\nbaselines = ["handd"]\n',
        ),
        # Issue 14: a certified set with its flag flipped, and a schema-2 claim without proof.
        "gainset_flipped": ("flipped.json", _shipped_set(certified=False)),
        "gainset_no_proof": ("noproof.json", _shipped_set(schema_version=2)),
        # Issue 14, item 3: a training config on a legacy set without legacy_gain_set.
        "config_legacy": ("cfg_legacy.toml", _LEGACY_CONFIG),
        "config_legacy_false": ("cfg_legacy2.toml", _LEGACY_CONFIG + "legacy_gain_set = false\n"),
        # A tuned baseline whose env config records the legacy set without acknowledging it.
        "tuned_legacy_false": ("tuned_legacy.json", _tuned_legacy_false()),
    }
    out = {}
    for key, (name, text) in files.items():
        out[key] = tmp / name
        out[key].write_text(text)
    out.update(_broken_policies(tmp))
    out.update(_legacy_policy(tmp))
    # A run whose config.json was torn by a kill (train --resume reads it).
    (tmp / "torn_run").mkdir()
    (tmp / "torn_run" / "config.json").write_text('{"algo": "sac", "steps": ')
    out["torn_run"] = tmp / "torn_run"
    # Notebook folders whose notebook is torn JSON, or JSON that is no notebook.
    for key, text in (("nb_torn", '{"cells": ['), ("nb_not_a_notebook", "[1, 2, 3]")):
        (tmp / key).mkdir()
        (tmp / key / "broken.ipynb").write_text(text)
        out[key] = tmp / key
    return out


def _broken_policies(tmp: Path) -> dict[str, Path]:
    """Policy zips with ``.json`` sidecars, each broken in one way."""
    import json
    import zipfile

    def sb3_zip(path: Path) -> None:
        with zipfile.ZipFile(path, "w") as zf:
            zf.writestr("data", "{}")
            zf.writestr("policy.pth", b"weights")

    meta = json.dumps({"algo": "sac", "seed": 0, "setting": {"feedforward": None},
                       "env_config": {}})  # fmt: skip
    out = {}
    for key, zip_bytes, sidecar in (
        ("policy_garbage", b"garbage, not a zip", meta),
        ("policy_truncated", None, meta),
        ("policy_torn_json", b"", '{"algo": '),
        ("policy_unknown_algo", b"", meta.replace('"sac"', '"ppo"')),
    ):
        p = tmp / f"{key}.zip"
        if zip_bytes:
            p.write_bytes(zip_bytes)
        else:
            sb3_zip(p)
            if zip_bytes is None:  # SB3's "No data found": the zip cut short
                p.write_bytes(p.read_bytes()[:60])
        p.with_suffix(".json").write_text(sidecar)
        out[key] = p
    return out


FILE_CASES = [
    pytest.param(["certify", "--spec", "{spec_not_toml}", "--out", "{tmp}/g.json"], "spec",
                 id="certify-spec-not-toml"),
    pytest.param(["certify", "--spec", "{spec_unknown_key}", "--out", "{tmp}/g.json"], "min_gain",
                 id="certify-spec-unknown-key"),
    pytest.param(["certify", "--spec", "{tmp}/missing.toml", "--out", "{tmp}/g.json"], "missing",
                 id="certify-spec-missing"),
    pytest.param(["report", "--gainset", "{gainset_not_json}", "--out", "{tmp}/r.html"], "gs.json",
                 id="report-gainset-not-json"),
    pytest.param(["report", "--gainset", "{gainset_empty}", "--out", "{tmp}/r.html"], "gs0.json",
                 id="report-gainset-empty"),
    pytest.param(["report", "--gainset", "{gainset_list}", "--out", "{tmp}/r.html"], "gs1.json",
                 id="report-gainset-list"),
    pytest.param(["report", "--gainset", "{tmp}/missing.json", "--out", "{tmp}/r.html"],
                 "missing.json", id="report-gainset-missing"),
    pytest.param(["simulate", "--gains", "nominal", "--gainset", "{gainset_not_json}"], "gs.json",
                 id="simulate-gainset-not-json"),
    pytest.param(["simulate", "--gains", "nominal", "--gainset", "{gainset_list}"], "gs1.json",
                 id="simulate-gainset-list"),
    pytest.param(["report", "--gainset", "{gainset_flipped}", "--out", "{tmp}/r.html"],
                 "--uncertified", id="report-gainset-certified-false"),
    pytest.param(["simulate", "--gains", "nominal", "--gainset", "{gainset_flipped}"],
                 "--uncertified", id="simulate-gainset-certified-false"),
    pytest.param(["simulate", "--baseline", "{tmp}/b.json", "--gainset", "{gainset_flipped}"],
                 "--uncertified", id="simulate-baseline-gainset-certified-false"),
    pytest.param(["report", "--gainset", "{gainset_no_proof}", "--out", "{tmp}/r.html"],
                 "claims a switching certificate", id="report-gainset-schema2-no-proof"),
    pytest.param(["simulate", "--gains", "nominal", "--gainset", "{gainset_no_proof}"],
                 "claims a switching certificate", id="simulate-gainset-schema2-no-proof"),
    pytest.param(["falsify", "--gainset", "{gainset_not_json}"], "gs.json",
                 id="falsify-gainset-not-json"),
    pytest.param(["falsify", "--gainset", "{tmp}/missing.json"], "missing.json",
                 id="falsify-gainset-missing"),
    pytest.param(["falsify", "--gainset", "{gainset_flipped}"], '"certified": false',
                 id="falsify-gainset-certified-false"),
    pytest.param(["falsify", "--gainset", "{gainset_no_proof}"],
                 "claims a switching certificate", id="falsify-gainset-schema2-no-proof"),
    pytest.param(["falsify", "--gainset", "data/gainsets/solo12.json"],
                 "no switching certificate", id="falsify-gainset-margins-only"),
    # Issue 14, item 3: every use that applies gains of a legacy (schema 1) set, unacknowledged.
    pytest.param(["simulate", "--gains", "nominal", "--gainset", LEGACY], "--legacy-gain-set",
                 id="simulate-gainset-legacy"),
    pytest.param(["simulate", "--gains", "nominal", "--gainset", "data/gainsets/solo12.json"],
                 "solo12.json is a legacy gain set", id="simulate-gainset-legacy-common"),
    pytest.param(["simulate", "--baseline", "{tmp}/b.json", "--gainset", LEGACY],
                 "--legacy-gain-set", id="simulate-baseline-gainset-legacy"),
    pytest.param(["train", "--config", "{config_legacy}", "--out", "{tmp}/run"],
                 "legacy_gain_set = true", id="train-config-legacy"),
    pytest.param(["train", "--config", "{config_legacy_false}", "--out", "{tmp}/run"],
                 "--legacy-gain-set", id="train-config-legacy-false"),
    pytest.param(["train", "--config", CONFIG, "--env-override", f"gain_set={LEGACY}",
                  "--out", "{tmp}/run"], LEGACY, id="train-override-legacy"),
    pytest.param(["tune", "--config", "{config_legacy}", "--out", "{tmp}/t.json"],
                 "--legacy-gain-set", id="tune-config-legacy"),
    pytest.param(["tune", "--config", "configs/sac_solo12_scheduled.toml", "--env-override",
                  "legacy_gain_set=false", "--out", "{tmp}/t.json"], "legacy gain set",
                 id="tune-shipped-config-legacy-false"),
    pytest.param(["evaluate", "--baselines", "tuned={tuned_legacy_false}", "--json",
                  "{tmp}/e.json"], "legacy gain set", id="evaluate-tuned-legacy-false"),
    pytest.param(["evaluate", "--policy", "{policy_legacy}", "--baselines", "hand", "--json",
                  "{tmp}/e.json"], "legacy gain set", id="evaluate-policy-legacy-false"),
    pytest.param(["falsify", "--gainset", LEGACY], "no switching certificate",
                 id="falsify-gainset-legacy-scheduled"),
    pytest.param(["train", "--config", "{config_not_toml}", "--out", "{tmp}/run"], "cfg.toml",
                 id="train-config-not-toml"),
    pytest.param(["train", "--config", "{config_unknown_key}", "--out", "{tmp}/run"], "bogus",
                 id="train-config-unknown-key"),
    pytest.param(["train", "--config", "{config_bad_algo}", "--out", "{tmp}/run"], "ppo",
                 id="train-config-bad-algo"),
    pytest.param(["train", "--config", "{tmp}/missing.toml"], "missing.toml",
                 id="train-config-missing"),
    pytest.param(["train", "--resume", "{tmp}/adir"], "adir", id="train-resume-not-a-run"),
    pytest.param(["tune", "--config", "{config_not_toml}", "--out", "{tmp}/t.json"], "cfg.toml",
                 id="tune-config-not-toml"),
    pytest.param(["evaluate", "--baselines", "tuned={tuned_not_json}"], "tuned.json",
                 id="evaluate-tuned-not-json"),
    pytest.param(["evaluate", "--baselines", "tuned={tmp}/missing.json"], "missing.json",
                 id="evaluate-tuned-missing"),
    pytest.param(["evaluate", "--policy", "{tmp}/missing.zip"], "missing.zip",
                 id="evaluate-policy-missing"),
    pytest.param(["curves", "--policy", "a={tmp}/missing.csv"], "missing.csv",
                 id="curves-curve-missing"),
    pytest.param(["evaluate", "--policy", "{policy_garbage}"], "not a readable zip",
                 id="evaluate-policy-garbage"),
    pytest.param(["evaluate", "--policy", "{policy_truncated}"], "not a readable zip",
                 id="evaluate-policy-truncated"),
    pytest.param(["evaluate", "--policy", "{policy_torn_json}"], "not valid JSON",
                 id="evaluate-policy-torn-json"),
    pytest.param(["evaluate", "--policy", "{policy_unknown_algo}"], "unknown algo 'ppo'",
                 id="evaluate-policy-unknown-algo"),
    pytest.param(["evaluate", "--policy", "sac={policy_garbage}", "--baselines", "hand"],
                 "policy_garbage.zip", id="evaluate-named-policy-garbage"),
    pytest.param(["train", "--resume", "{torn_run}"], "config.json is not valid JSON",
                 id="train-resume-torn-config"),
    pytest.param(["train", "--config", "{config_net_arch}", "--out", "{tmp}/run"],
                 "learning.net_arch", id="train-config-net-arch-strings"),
    pytest.param(["train", "--config", "{config_device}", "--out", "{tmp}/run"],
                 "learning.device", id="train-config-device-banana"),
    pytest.param(["train", "--config", "{config_bool_batch}", "--out", "{tmp}/run"],
                 "learning.batch_size", id="train-config-batch-size-true"),
    pytest.param(["train", "--config", "{config_bool_interval}", "--out", "{tmp}/run"],
                 "checkpoint.interval", id="train-config-interval-false"),
    pytest.param(["train", "--config", "{config_gamma}", "--out", "{tmp}/run"],
                 "learning.gamma", id="train-config-gamma"),
    pytest.param(["sweep"], "--config", id="sweep-no-config"),
    pytest.param(["sweep", "--config", "{tmp}/missing.toml"], "missing.toml",
                 id="sweep-config-missing"),
    pytest.param(["sweep", "--config", SWEEP, "--cpus", "2", "--address", "localhost:1"],
                 "not both", id="sweep-cpus-and-address"),
    pytest.param(["sweep", "--config", "{sweep_not_toml}"], "not valid TOML",
                 id="sweep-config-not-toml"),
    pytest.param(["sweep", "--config", "{sweep_unknown_key}"], "unknown key 'seedz'",
                 id="sweep-config-unknown-key"),
    pytest.param(["sweep", "--config", "{sweep_bad_algo}"], "unknown algo 'ppo'",
                 id="sweep-config-bad-algo"),
    pytest.param(["sweep", "--config", "{sweep_bad_bound}"], "max_delta_fraction",
                 id="sweep-config-bound-0"),
    pytest.param(["sweep", "--config", "{sweep_bad_weight}"], "grid.env.w_powr",
                 id="sweep-config-unknown-override"),
    pytest.param(["sweep", "--config", "{sweep_no_base}"], "'base'", id="sweep-config-no-base"),
    pytest.param(["sweep", "--config", "{sweep_missing_base}"], "nosuch/base.toml",
                 id="sweep-config-base-missing"),
    pytest.param(["sweep", "--config", "{sweep_train_seed}"], "10000",
                 id="sweep-config-train-seed"),
    pytest.param(["sweep", "--config", "{sweep_bad_steps}"], "steps must be an integer",
                 id="sweep-config-steps-0"),
    pytest.param(["sweep", "--config", "{sweep_bad_seeds}"], "seeds must be",
                 id="sweep-config-negative-seed"),
    pytest.param(["sweep", "--config", "{sweep_bad_episodes}"], "evaluation.episodes",
                 id="sweep-config-episodes-float"),
    pytest.param(["sweep", "--config", "{sweep_bad_baseline}"], "handd",
                 id="sweep-config-unknown-baseline"),
    pytest.param(["notebooks", "--src", "{nb_torn}", "--out", "{tmp}/nb"],
                 "not a readable notebook", id="notebooks-src-torn-json"),
    pytest.param(["notebooks", "--src", "{nb_not_a_notebook}", "--out", "{tmp}/nb"],
                 "not a readable notebook", id="notebooks-src-not-a-notebook"),
]  # fmt: skip


def _run(argv: list[str], tmp: Path, files: dict[str, Path]) -> tuple[int, str, str]:
    values = {"tmp": str(tmp), **{k: str(v) for k, v in files.items()}}
    argv = [a.format(**values) for a in argv]
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        try:
            status = main(argv)
        except SystemExit as exc:  # argparse's usage errors
            status = exc.code if isinstance(exc.code, int) else 1
    return status, out.getvalue(), err.getvalue()


@pytest.fixture
def scratch(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> tuple[Path, dict[str, Path]]:
    monkeypatch.chdir(ROOT)
    (tmp_path / "afile").write_text("a file, not a folder\n")
    (tmp_path / "adir").mkdir()
    return tmp_path, _malformed_files(tmp_path)


def _snapshot(root: Path) -> set[str]:
    return {str(p.relative_to(root)) for p in root.rglob("*")}


@pytest.mark.parametrize(
    ("argv", "fragment"), OUTPUT_CASES + NUMBER_CASES + GAIN_CASES + NAME_CASES + FILE_CASES
)
def test_refused_in_one_line(argv, fragment, scratch) -> None:
    tmp, files = scratch
    before = _snapshot(tmp)
    status, _, err = _run(argv, tmp, files)
    assert status == 2, f"exit {status}, stderr: {err!r}"
    lines = err.strip().splitlines()
    assert len(lines) == 1, f"{len(lines)} lines on stderr: {err!r}"
    assert "Traceback" not in err
    assert lines[0].startswith("sacpid"), lines[0]
    assert fragment.lower() in lines[0].lower(), f"{fragment!r} not in {lines[0]!r}"
    assert _snapshot(tmp) == before, "something was written"


def test_the_table_is_large() -> None:
    """The issue asks for at least 150 hostile cases."""
    n = len(OUTPUT_CASES + NUMBER_CASES + GAIN_CASES + NAME_CASES + FILE_CASES)
    assert n >= 150, n


def test_broken_pipe_exits_quietly(tmp_path: Path) -> None:
    """``sacpid margins ... | head`` closes the pipe early: no traceback, exit 0."""
    import subprocess
    import sys

    proc = subprocess.run(
        f"{sys.executable} -m toolkit margins --robot solo12 --kp 3 --kd 0.3 | head -c 10",
        shell=True,
        capture_output=True,
        text=True,
        cwd=ROOT,
        env={**os.environ, "PYTHONPATH": str(ROOT)},
    )
    assert proc.stdout == "Margins of"
    assert "Traceback" not in proc.stderr and "BrokenPipe" not in proc.stderr, proc.stderr


def test_evaluate_writes_plots_and_json_together_or_not_at_all(scratch) -> None:
    """A JSON path that fails at write time leaves no plots behind (a temp folder, renamed)."""
    from toolkit._io import atomic_output_dir

    tmp, _ = scratch
    target = tmp / "plots"
    with pytest.raises(OSError), atomic_output_dir(target) as staging:
        (staging / "power_traces.png").write_bytes(b"png")
        raise OSError("the JSON could not be written")
    assert not target.exists()
    assert not [p.name for p in tmp.iterdir() if p.name.startswith(".plots.")], "temp folder left"
