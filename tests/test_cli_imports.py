"""Building the ``sacpid`` parser and printing ``--help`` load none of the heavy dependencies.

Each check runs in a fresh interpreter (a subprocess), since this test process has most of them
loaded already. The heavy packages are imported by the handlers, where the work is.
"""

import json
import subprocess
import sys

#: Top-level packages that cost seconds to import (or load native libraries) and that no
#: subcommand needs to define its options.
HEAVY = (
    "casadi",
    "control",
    "cvxpy",
    "gymnasium",
    "jax",
    "matplotlib",
    "onnx",
    "onnxruntime",
    "pinocchio",
    "pybullet",
    "ray",
    "sbx",
    "scipy",
    "stable_baselines3",
    "torch",
)

_PROBE = """
import contextlib, io, json, sys
import toolkit.cli
toolkit.cli.build_parser()
loaded = {"build_parser": sorted({m.split(".")[0] for m in sys.modules} & set(HEAVY))}
for argv in (["--help"], ["margins", "--help"], ["train", "--help"]):
    with contextlib.redirect_stdout(io.StringIO()), contextlib.suppress(SystemExit):
        toolkit.cli.main(argv)
    loaded[" ".join(argv)] = sorted({m.split(".")[0] for m in sys.modules} & set(HEAVY))
print(json.dumps(loaded))
"""


def test_parser_and_help_import_no_heavy_module():
    out = subprocess.run(
        [sys.executable, "-c", f"HEAVY = {HEAVY!r}\n{_PROBE}"],
        capture_output=True,
        text=True,
        check=True,
        timeout=60,
    ).stdout
    loaded = json.loads(out)
    assert set(loaded) == {"build_parser", "--help", "margins --help", "train --help"}
    assert loaded == {key: [] for key in loaded}


def test_usage_error_exits_2_without_heavy_imports():
    # A refused option value is one line and exit 2, before anything heavy is loaded.
    probe = (
        "import sys, toolkit.cli\n"
        "try:\n"
        "    toolkit.cli.main(['margins', '--kp', 'x'])\n"
        "except SystemExit as exc:\n"
        f"    print(exc.code, sorted({{m.split('.')[0] for m in sys.modules}} & set({HEAVY!r})))\n"
    )
    done = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True, timeout=60)
    assert done.stdout.strip() == "2 []"
    assert len(done.stderr.strip().splitlines()) == 1


def test_falsify_default_max_delta_matches_runs():
    # The parser's copy of the falsifier's per-decision bound (kept there so that building the
    # parser does not load gymnasium and PyBullet) is the bound the runs use.
    from toolkit.commands.falsify import DEFAULT_MAX_DELTA
    from toolkit.envs.falsify_runs import DEFAULT_MAX_DELTA as runs_default

    assert DEFAULT_MAX_DELTA == runs_default
