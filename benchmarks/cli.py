"""CPU time of ``sacpid --help`` and ``sacpid margins --help`` against ``python -c pass``.

Each command runs in a fresh interpreter (as a user's shell runs it) ``--rounds`` times; its CPU
time (user + system, of the child, from ``resource.getrusage(RUSAGE_CHILDREN)``) is the median
over the rounds, so that other jobs on a shared machine distort it less than wall time. The
reference, a bare ``python -c pass``, is measured in the same run; the script prints each
command's CPU seconds and its ratio to the reference. That ``--help`` loads none of the heavy
packages is checked by ``tests/test_cli_imports.py``.

Run: ``.venv/bin/python benchmarks/cli.py [--rounds 5]``
"""

from __future__ import annotations

import argparse
import resource
import statistics
import subprocess
import sys

#: The commands timed, as arguments of the interpreter.
CASES: dict[str, list[str]] = {
    "python -c pass": ["-c", "pass"],
    "sacpid --help": ["-m", "toolkit", "--help"],
    "sacpid margins --help": ["-m", "toolkit", "margins", "--help"],
}


def _child_cpu(argv: list[str]) -> float:
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    subprocess.run([sys.executable, *argv], check=True, stdout=subprocess.DEVNULL)
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    return (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rounds", type=int, default=5)
    args = parser.parse_args()
    cpu = {
        name: statistics.median(_child_cpu(argv) for _ in range(args.rounds))
        for name, argv in CASES.items()
    }
    ref = cpu["python -c pass"]
    print(f"CPU seconds per run, median of {args.rounds} (fresh interpreter each):")
    for name, seconds in cpu.items():
        print(f"  {name:<24} {seconds:7.3f} s   {seconds / ref:6.1f} x python -c pass")


if __name__ == "__main__":
    main()
