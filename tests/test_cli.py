"""The command line: JSON documents, tables, and bad input (one line, exit 2)."""

import json
import subprocess
import sys

import pytest

from toolkit.cli import main


def _run_json(capsys, argv):
    assert main([*argv, "--json"]) == 0
    return json.loads(capsys.readouterr().out)


def test_linearize_json_rows(capsys):
    doc = _run_json(capsys, ["linearize", "--robot", "solo12", "--group", "KFE"])
    rows = doc["rows"]
    assert {"group", "operating_point", "inertia", "stiffness", "damping"} <= set(rows[0])
    assert all(r["group"] == "KFE" for r in rows)
    # inertia includes the reflected rotor inertia N^2 J = 81 * 4.5e-6
    assert min(r["inertia"] for r in rows) > 81 * 4.5e-6
    assert len(doc["plant_hash"]) == 64


def test_margins_robot_json_worst_first(capsys):
    doc = _run_json(
        capsys,
        ["margins", "--robot", "solo12", "--kp", "3", "--ki", "0", "--kd", "0.3", "--group", "KFE"],
    )
    rows = doc["rows"]
    keys = {"group", "gain_margin_db", "phase_margin_deg", "delay_margin_s", "ms", "stable"}
    assert keys <= set(rows[0])
    assert rows[0]["operating_point"] == "worst"
    assert rows[0]["ms"] == pytest.approx(max(r["ms"] for r in rows[1:]))
    assert rows[0]["phase_margin_deg"] == pytest.approx(
        min(r["phase_margin_deg"] for r in rows[1:] if r["phase_margin_deg"] is not None)
    )


def test_margins_transfer_function(capsys):
    # L = 1/(s (s+1)^2): GM = 2 (6.02 dB) at w = 1, the textbook value.
    doc = _run_json(capsys, ["margins", "--num", "1", "--den", "1", "2", "1", "0", "--kp", "1"])
    row = doc["rows"][0]
    assert row["gain_margin_db"] == pytest.approx(20 * 0.30103, abs=1e-3)
    assert row["phase_crossover_rad_s"] == pytest.approx(1.0, rel=1e-6)
    assert row["stable"] is True


def test_no_crossover_is_null_in_json(capsys):
    doc = _run_json(capsys, ["margins", "--num", "1", "--den", "1", "1", "--kp", "0.5"])
    assert doc["rows"][0]["gain_margin_db"] is None  # infinite: JSON has no inf


def test_margins_table_output(capsys):
    assert main(["margins", "--num", "1", "--den", "1", "2", "1", "0", "--kp", "1"]) == 0
    out = capsys.readouterr().out
    assert "GM dB" in out and "6.02" in out


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["margins", "--kp", "nan"], "--kp must be finite"),
        (["margins", "--kd", "inf"], "--kd must be finite"),
        (["margins", "--kp", "-1"], "--kp must be >= 0"),
        (["margins", "--robot", "atlas"], "unknown robot 'atlas'"),
        (["margins", "--group", "ANKLE"], "unknown group 'ANKLE'"),
        (
            ["margins", "--num", "1", "--den", "1", "1", "0", "--kp", "1", "--kd", "0.5"],
            "derivative term needs a filter",
        ),
        (
            [
                "margins",
                "--num",
                "1",
                "--den",
                "1",
                "-1",
                "--dt",
                "0.01",
                "--pid-dt",
                "0.02",
                "--kp",
                "1",
            ],
            "mismatched sample times",
        ),
        (["margins", "--robot", "solo12", "--dt", "0.002"], "mismatched sample times"),
        (["margins", "--num", "1", "1", "1", "--den", "1", "1"], "improper"),
        (["linearize", "--robot", "nope"], "known robots"),
    ],
)
def test_bad_input_exits_2_with_one_line(capsys, argv, message):
    assert main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert message in err
    assert len(err.splitlines()) == 1


def test_console_entry_point_and_module():
    out = subprocess.run(
        [sys.executable, "-m", "toolkit", "--version"], capture_output=True, text=True, check=True
    )
    assert out.stdout.startswith("sacpid ")
    bad = subprocess.run(
        [sys.executable, "-m", "toolkit", "margins", "--kp", "nan"], capture_output=True, text=True
    )
    assert bad.returncode == 2
    assert "must be finite" in bad.stderr


def test_error_of_a_pybullet_command_is_the_only_line_on_stderr(tmp_path):
    # PyBullet's import banner ("pybullet build time: ...") must not precede the message.
    bad = subprocess.run(
        [sys.executable, "-m", "toolkit", "train", "--config", str(tmp_path / "none.toml")],
        capture_output=True,
        text=True,
    )
    assert bad.returncode == 2
    assert bad.stderr.splitlines() == [
        f"sacpid: error: training config not found: {tmp_path}/none.toml"
    ]


def test_report_is_wired_and_refuses_bad_gains(capsys, tmp_path):
    out = tmp_path / "r.html"
    assert main(["report", "--robot", "solo12", "--kp", "-1", "--out", str(out)]) == 2
    assert "--kp" in capsys.readouterr().err
    assert not out.exists()


def test_demo_prints_the_worst_case_table(capsys):
    assert main(["demo"]) == 0
    out = capsys.readouterr().out
    assert "Worst-case margins of the hand-tuned gains" in out
    assert all(group in out for group in ("HAA", "HFE", "KFE"))
    # Both switching-certified sets, loaded (so re-verified), with their proven decay rates.
    from toolkit.certify.gainset import load_gain_set

    for name in ("solo12_switching", "solo12_scheduled_switching"):
        assert f"Switching-certified set data/gainsets/{name}.json" in out
        gs = load_gain_set(f"data/gainsets/{name}.json", verify=False)
        for cert in gs.switching.values():
            assert f"{cert['decay_rate_per_sample']:12.9f}" in out
    # How early or late a touchdown each proof covers (issue 14, item 2), under its table.
    assert out.count("touchdown off the gait clock") == 2
    assert out.count("NOT covered off the clock") == 3  # the phase boxes of the scheduled set
    # The trot applies the switching-certified set's nominal gains, not the legacy set's.
    assert "(nominal gains of data/gainsets/solo12_switching.json)" in out


def test_every_subcommands_help_reads_as_written(capsys):
    """Each ``sacpid CMD --help`` prints: argparse %-formats option help but not descriptions,
    so a ``%%`` there would show doubled, and a lone ``%`` in an option's help would crash."""
    from toolkit.cli import build_parser

    parser = build_parser()
    sub = next(a for a in parser._actions if a.__class__.__name__ == "_SubParsersAction")
    assert len(sub.choices) > 10
    for name in sub.choices:
        with pytest.raises(SystemExit) as done:
            main([name, "--help"])
        assert done.value.code == 0
        text = capsys.readouterr().out
        assert f"usage: sacpid {name}" in text
        assert "%%" not in text, f"sacpid {name} --help shows a doubled percent sign"
