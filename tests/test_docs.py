"""The docs site builds strictly, has its key pages, and its generated parts match the code.

``mkdocs build --strict`` turns every warning into a failure: a broken link or anchor, a
missing mkdocstrings reference, a docstring the numpy parser cannot read. The build runs once
per session (about a minute on the 2-core machine: most of it is the figures); the other tests
read the site it wrote. The generators of ``docs/hooks`` are also tested on their own with
small inputs.
"""

from __future__ import annotations

import argparse
import contextlib
import io
import json
import os
import re
import shlex
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
HOOKS = ROOT / "docs" / "hooks"
sys.path.insert(0, str(HOOKS))

import docs_cli  # noqa: E402
import docs_headline  # noqa: E402
import docs_refusals  # noqa: E402
import docs_results  # noqa: E402
import sacpid_docs  # noqa: E402
from griffe_doctests import escape_index_chains, fence_doctests, sphinx_roles  # noqa: E402

CONCEPTS = (
    "joint-models",
    "discrete-pid",
    "margins",
    "certified-gain-sets",
    "sac-formulation",
    "energy-metrics",
)
HOW_TO = (
    "analyse-gains",
    "add-robot",
    "margin-spec",
    "generate-report",
    "train-resume",
    "evaluate-baselines",
    "sweeps-ray",
    "deploy-robot",
    "evaluation-suite",
    "validate-sim",
)


def page(site: Path, uri: str) -> str:
    """The HTML of a page by its source path without ``.md`` (``concepts/margins``)."""
    path = site / uri / "index.html" if uri else site / "index.html"
    assert path.exists(), f"page {uri or 'index'} missing from the site"
    return path.read_text()


#: What the code held when the build started (colleagues may add modules while it runs).
EXPECTED: dict[str, list[str]] = {}


@pytest.fixture(scope="module")
def site(docs_site) -> Path:
    """The site built strictly into a temporary directory (once per session, tests/conftest.py)."""
    EXPECTED["modules"] = docs_site.modules
    EXPECTED["commands"] = docs_site.commands
    return docs_site.path


# ----------------------------------------------------------------------------- the build


def test_strict_config():
    """Strict mode is on and link, anchor and nav problems are warnings (so failures)."""
    from mkdocs.config import load_config

    cfg = load_config(str(ROOT / "mkdocs.yml"))
    assert cfg["strict"] is True
    assert cfg["theme"].name == "material"
    validation = cfg["validation"]
    assert validation["links"]["unrecognized_links"] >= 30  # logging.WARNING
    assert validation["links"]["anchors"] >= 30
    assert validation["nav"]["omitted_files"] >= 30


def test_key_pages(site: Path):
    """Getting started, every concept and how-to page, the references and reproduction."""
    assert "make demo" in page(site, "getting-started")
    for uri in [f"concepts/{c}" for c in CONCEPTS] + [f"how-to/{h}" for h in HOW_TO]:
        assert "<h1" in page(site, uri)
    for uri in ("", "reference/cli", "reference/api", "reproduction", "notebooks"):
        assert "<h1" in page(site, uri)


def test_concepts_have_formula_and_figure(site: Path):
    """Each concept page renders maths (MathML, built at build time) and embeds a figure with
    provenance; no formula is left as raw TeX for a script to typeset."""
    for concept in CONCEPTS:
        html = page(site, f"concepts/{concept}")
        assert "<math" in html, f"{concept}: no formula"
        assert 'class="arithmatex"' not in html, f"{concept}: a formula left as raw TeX"
        assert "../../figures/" in html and ".png" in html, f"{concept}: no figure"
        assert "Regenerate:" in html and "provenance" in html, f"{concept}: no provenance"


def test_site_works_offline(site: Path):
    """No page or stylesheet of the built site loads a script, style, font or image from
    another host (MathJax, fonts and mermaid all used to come from CDNs)."""
    from docs_math import EXTERNAL_URL

    offenders = []
    for path in sorted(site.rglob("*")):
        if path.suffix not in (".html", ".css"):
            continue
        for m in EXTERNAL_URL.finditer(path.read_text(encoding="utf-8", errors="replace")):
            offenders.append(f"{path.relative_to(site)}: {m.group(0)}")
    assert not offenders, "external references:\n" + "\n".join(offenders[:10])
    # The theme's bundle imports mermaid from a CDN only on a page with a mermaid diagram.
    for path in site.rglob("*.html"):
        assert 'class="mermaid"' not in path.read_text(encoding="utf-8"), path


def test_external_url_pattern():
    """The offline check recognises each kind of external reference, and no local one."""
    from docs_math import EXTERNAL_URL

    for ref in (
        '<script src="https://cdn.jsdelivr.net/npm/mathjax@3/es5/tex-mml-chtml.js">',
        '<link rel="stylesheet" href="https://fonts.googleapis.com/css?family=Roboto">',
        "@import url(https://fonts.googleapis.com/css2)",
        'src: url("//fonts.gstatic.com/s/roboto.woff2")',
        'await import("https://cdnjs.cloudflare.com/ajax/libs/mermaid/11/mermaid.esm.min.mjs")',
    ):
        assert EXTERNAL_URL.search(ref), ref
    for ref in ('<script src="../assets/javascripts/bundle.js">', 'url("../fonts/x.woff2")'):
        assert not EXTERNAL_URL.search(ref), ref


def test_figures_with_provenance(site: Path):
    """Every registered figure is a PNG with a provenance file naming how to regenerate it."""
    from docs_figures import FIGURES

    embedded = "".join(p.read_text() for p in site.rglob("*.html"))
    for name in FIGURES:
        png = (site / "figures" / f"{name}.png").read_bytes()
        assert png[:8] == b"\x89PNG\r\n\x1a\n" and len(png) > 5000, name
        prov = json.loads((site / "figures" / f"{name}.json").read_text())
        assert prov["figure"] == name
        assert prov["command"] == f"python docs/hooks/docs_figures.py --only {name} --out DIR"
        assert prov["toolkit_version"]
        assert "seed" in prov and isinstance(prov["functions"], list)
        assert f"figures/{name}.png" in embedded, f"figure {name} is not used on any page"


def test_api_page_per_public_module(site: Path):
    """One API page per public module of toolkit/, rendered by mkdocstrings."""
    modules = EXPECTED["modules"]
    assert {"toolkit.margins", "toolkit.plants", "toolkit.cli", "toolkit.sim.energy"} <= set(
        modules
    )
    assert not [m for m in modules if any(p.startswith("_") for p in m.split("."))]
    index = page(site, "reference/api")
    for module in modules:
        html = page(site, f"reference/api/{module}")
        assert f'id="{module}"' in html, f"{module}: mkdocstrings rendered nothing"
        assert f"{module}/" in index, f"{module} missing from the API index"


def test_cli_reference_matches_parser(site: Path):
    """Every subcommand and every option of ``build_parser()`` is on the CLI page."""
    from toolkit.cli import build_parser

    html = page(site, "reference/cli")
    subs = list(docs_cli.subcommands(build_parser()))
    assert {"margins", "linearize", "report", "demo"} <= {n for n, _ in subs}
    for name, sub in subs:
        if name not in EXPECTED["commands"]:
            continue  # registered while the site was being built
        assert f'id="sacpid-{name}"' in html, name
        for action in sub._actions:
            for opt in action.option_strings:
                assert opt in html, f"sacpid {name} {opt} missing from the CLI reference"


def test_refusals_page_runs_the_cli(site: Path):
    """The refusals page lists every subcommand, and each message it shows is the line the CLI
    prints for that input now (each row is run again, in-process, and must exit 2)."""
    import html as html_lib

    text = page(site, "reference/refusals")
    rows = re.findall(
        r"<tr>\s*<td><code>(sacpid [^<]*)</code></td>\s*<td><code>([^<]*)</code>", text
    )
    rows = [(html_lib.unescape(a), html_lib.unescape(m)) for a, m in rows]
    listed = {shlex.split(a)[1] for a, _ in rows}
    missing = [c for c in EXPECTED["commands"] if c not in listed]
    assert not missing, f"commands without refusals on the page: {missing}"
    assert len(rows) >= 2 * len(EXPECTED["commands"])
    for shown, message in rows:
        ran = docs_refusals.run_refusal(shlex.split(shown)[1:])
        assert ran.status == 2, shown
        assert ran.message == message, f"{shown}: page says {message!r}, CLI says {ran.message!r}"
        assert message.startswith(("sacpid: error:", "sacpid ")), message


def test_refusal_cases_cover_the_shared_rules_and_outputs():
    """Each shared numeric rule of a subcommand and each output it declares has a case."""
    from toolkit.cli import build_parser
    from toolkit.commands._common import OPTION_RULES

    cases = docs_refusals.refusal_cases()
    for name, sub in docs_cli.subcommands(build_parser()):
        argvs = [argv for cmd, argv in cases if cmd == name]
        assert argvs, name
        for action in sub._actions:
            if action.dest in OPTION_RULES:
                flag = action.option_strings[0]
                assert sum(flag in argv for argv in argvs) >= 2, (name, flag)
        for dest in sub.get_default("outputs") or {}:
            assert any(any(a.startswith("/proc/") for a in argv) for argv in argvs), (name, dest)


def test_notebook_pages(site: Path):
    """Every notebook of notebooks/ is a page (mkdocs-jupyter) and is in the list."""
    listing = page(site, "notebooks")
    for nb in sorted((ROOT / "notebooks").glob("*.ipynb")):
        html = page(site, f"notebooks/{nb.stem}")
        assert "jp-Notebook" in html or "jupyter-wrapper" in html, nb.name
        assert f"{nb.stem}/" in listing


def test_reproduction_page(site: Path):
    """The claims are on the page; every results file is shown, or 'not measured yet'."""
    html = page(site, "reproduction")
    assert "-20 to -25 %" in html and "-12 %" in html and "-18 %" in html
    files = sorted((ROOT / "data" / "results").rglob("*.json"))
    if not files:
        assert docs_results.NOT_MEASURED in html
    for f in files:
        assert f.relative_to(ROOT).as_posix() in html


# ----------------------------------------------------------------------------- generators


def _eval_doc(sac_power: float) -> dict:
    def stat(mean):
        return {"mean": mean, "ci_low": mean * 0.9, "ci_high": mean * 1.1, "n": 20}

    return {
        "controllers": {
            "hand": {"avg_mech_power_w": stat(4.0), "tracking_rmse_rad": stat(0.1)},
            "nominal": {"avg_mech_power_w": stat(3.6), "tracking_rmse_rad": stat(0.09)},
            "sac": {"avg_mech_power_w": stat(sac_power), "tracking_rmse_rad": stat(0.088)},
        },
        "per_terrain": {"sac": {"0": {"avg_mech_power_w": stat(sac_power)}}},
        "relative_change": {"sac": {"vs_hand": {"avg_mech_power_w": -25.0}}},
        "provenance": {"command": "sacpid evaluate ...", "eval_seeds": [10000, 10019]},
    }


def test_results_rendering(tmp_path: Path):
    """Measured claims come from the file; unmeasured ones say so; bad files are named."""
    res = tmp_path / "data" / "results"
    res.mkdir(parents=True)
    (res / "eval.json").write_text(json.dumps(_eval_doc(3.0)))
    (res / "broken.json").write_text("{not json")
    md = docs_results.reproduction_markdown(res, tmp_path)
    claims = md.split("## Measured results")[0]
    assert "sac: -25.0 %" in claims  # (3.0 - 4.0) / 4.0
    assert "sac: -12.0 %" in claims  # (0.088 - 0.1) / 0.1
    # The per-terrain table has no baseline: it must not produce claim rows.
    assert claims.count("sac:") == 2
    cot_row = next(line for line in claims.splitlines() if line.startswith("| Cost of transport"))
    assert docs_results.NOT_MEASURED in cot_row
    assert "`data/results/broken.json`" in md and "unreadable" in md
    assert "3 [2.7, 3.3]" in md  # mean [95% CI] of sac's power
    assert "`eval_seeds`: `[10000, 10019]`" in md
    assert "-10.0 %" in md  # nominal against hand


def test_results_records(tmp_path: Path):
    """Record lists (validation checks, baseline runs) become tables with their statistics."""
    res = tmp_path / "results"
    res.mkdir()
    doc = {
        "passed": False,
        "summary": [
            {"group": "KFE", "check": "kd limit", "measured": 0.73, "passed": False},
            {"group": "HFE", "power": {"mean": 4.2, "min": 4.1, "max": 4.3}, "passed": True},
        ],
        "runs": [{"seed": s, "fell": False} for s in range(3)],
    }
    (res / "validation.json").write_text(json.dumps(doc))
    md = docs_results.reproduction_markdown(res, tmp_path)
    assert "Overall: **FAILED**." in md
    assert "| `group` | `check` | `measured` | `passed` | `power` |" in md
    assert "| KFE | kd limit | 0.73 | false | - |" in md
    assert "| HFE | - | - | true | 4.2 (4.1..4.3) |" in md
    assert '??? note "`runs` (3 rows)"' in md
    assert "No provenance recorded in this file." in md


def test_results_rendering_empty(tmp_path: Path):
    """With no results directory every claim is 'not measured yet', nothing is invented."""
    md = docs_results.reproduction_markdown(tmp_path / "data" / "results", tmp_path)
    claim_rows = [line for line in md.splitlines() if line.startswith("| ") and "%" in line]
    assert claim_rows and all(docs_results.NOT_MEASURED in line for line in claim_rows)
    assert "Nothing measured yet" in md


def test_cli_markdown_from_a_parser():
    """Options, defaults, choices and required flags come straight from argparse."""
    parser = argparse.ArgumentParser(prog="tool", description="A tool.")
    sub = parser.add_subparsers()
    p = sub.add_parser("run", help="run it", description="Runs it | fast.")
    p.add_argument("--mode", choices=("a", "b"), default="a", help="the mode (%(default)s)")
    p.add_argument("--out", required=True, help="where")
    p.add_argument("--json", action="store_true", help="as JSON")
    p.add_argument("--kp", type=float, help="proportional gain (default 3)")
    p.add_argument("--dt", type=float, help="sample time (default: the plant's)")
    p.add_argument("--gap", type=float, help="a gap in s (0: none)")
    for i in range(12):  # a usage line far wider than a code block
        p.add_argument(f"--option-number-{i}", metavar=f"VALUE_{i}", help="filler")
    md = docs_cli.cli_markdown(parser)
    # The default the help states, when argparse's is None; "(0: none)" is no default.
    assert "| `--kp` `KP` | `3` | proportional gain (default 3) |" in md
    assert "| `--dt` `DT` | the plant's | sample time (default: the plant's) |" in md
    assert "| `--gap` `GAP` | - | a gap in s (0: none) |" in md
    # The usage is wrapped, never clipped: every option is there, no line is wider than the
    # block, and no bracketed group is broken across lines.
    usage = md.split("## `tool run`")[1].split("```text\n")[1].split("\n```")[0]
    assert usage.startswith("usage: tool run [-h]")
    assert len(usage.splitlines()) > 2
    for line in usage.splitlines():
        assert len(line) <= docs_cli.USAGE_WIDTH, line
        assert line.count("[") == line.count("]"), line
    for i in range(12):
        assert f"[--option-number-{i} VALUE_{i}]" in usage
    assert "## `tool run` {#tool-run}" in md
    assert "| `--mode` `{a,b}` | `a` | the mode (a) (one of: a, b) |" in md
    assert "| `--out` `OUT` | required | where |" in md
    assert "| `--json` | off | as JSON |" in md
    assert "Runs it \\| fast." in md


def test_fence_doctests():
    """Bare doctests are fenced; those under an Examples section are left to numpydoc."""
    text = 'Summary.\n\n>>> f()["a"]\n1\n\nExamples\n--------\n>>> g()\n2'
    out = fence_doctests(text).splitlines()
    assert out[:6] == ["Summary.", "", "```pycon", '>>> f()["a"]', "1", "```"]
    assert out[-3:] == ["--------", ">>> g()", "2"]


def test_sphinx_roles():
    """Sphinx roles become optional autorefs: links where documented, never a failure."""
    out = sphinx_roles(":func:`~toolkit.sim.energy.cost_of_transport` and :class:`Robot`", "m.x")
    assert out == (
        '<autoref identifier="toolkit.sim.energy.cost_of_transport" optional>'
        "`cost_of_transport`</autoref> and "
        '<autoref identifier="m.x.Robot" optional>`Robot`</autoref>'
    )


def test_results_plots_with_provenance(tmp_path: Path, monkeypatch):
    """A results plot is shown with the command of the results file that lists it."""
    res = tmp_path / "data" / "results"
    (res / "plots").mkdir(parents=True)
    listed, orphan = res / "plots" / "power.png", res / "other.png"
    for png in (listed, orphan):
        png.write_bytes(b"\x89PNG\r\n\x1a\n")
    prov = {"command": "sacpid evaluate --plots data/results/plots", "plots": [str(listed)]}
    (res / "eval.json").write_text(json.dumps({"provenance": prov}))
    monkeypatch.setattr(sacpid_docs, "REPO", tmp_path)
    monkeypatch.setattr(sacpid_docs, "RESULTS", res)
    monkeypatch.setitem(sacpid_docs._BUILD, "result_pngs", [orphan, listed])
    md = sacpid_docs._results_plots("reproduction.md")
    assert "![plots/power.png](results/plots/power.png)" in md
    assert "Produced by `sacpid evaluate --plots data/results/plots`" in md
    assert "(provenance in `data/results/eval.json`)" in md
    assert "`data/results/other.png`: No results file lists this plot" in md
    # sacpid falsify names its one plot under "plot"
    (res / "falsify.json").write_text(
        json.dumps({"provenance": {"command": "sacpid falsify", "plot": str(orphan)}})
    )
    md = sacpid_docs._results_plots("reproduction.md")
    assert "Produced by `sacpid falsify` (provenance in `data/results/falsify.json`)" in md


def test_every_committed_results_plot_is_listed_by_its_results_file():
    """The reproduction page shows each PNG of data/results/ with the command that drew it:
    every one is named by the provenance of a results file beside it."""
    pngs = sorted((sacpid_docs.RESULTS).rglob("*.png"))
    assert pngs
    listed = sacpid_docs._plot_provenance()
    orphans = [p.relative_to(sacpid_docs.RESULTS).as_posix() for p in pngs
               if p.resolve().as_posix() not in listed]  # fmt: skip
    assert not orphans, f"no results file lists {orphans}"


def test_escape_index_chains():
    """``a[i][j]`` in prose is escaped; code spans, literal blocks and doctests are not."""
    text = "Rows a[i][j] and `b[0][1]`.\n\nCode::\n\n    x = a[0][1]\n\nAfter c[1][2].\n>>> d[0][1]"
    out = escape_index_chains(text).splitlines()
    assert out[0] == "Rows a[i]\\[j] and `b[0][1]`."
    assert out[4] == "    x = a[0][1]"
    assert out[6] == "After c[1]\\[2]."
    assert out[7] == ">>> d[0][1]"


DOCS = ROOT / "docs"
SNIPPET_PAGES = sorted(
    p.relative_to(DOCS).as_posix() for p in DOCS.rglob("*.md") if "```python" in p.read_text()
)


@pytest.mark.parametrize("page_path", SNIPPET_PAGES)
def test_python_snippets_run(page_path: str, tmp_path: Path):
    """Every ```python block of the docs runs as written (from a scratch working directory
    that has the repository's configs/ and data/), so the guides cannot rot."""
    for name in ("configs", "data"):
        (tmp_path / name).symlink_to(ROOT / name)
    env = {**os.environ, "OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1"}
    text = (DOCS / page_path).read_text()
    for i, block in enumerate(re.findall(r"```python\n(.*?)```", text, re.S)):
        proc = subprocess.run(
            [sys.executable, "-c", block],
            cwd=tmp_path,
            env=env,
            capture_output=True,
            text=True,
            timeout=300,
        )
        assert proc.returncode == 0, f"{page_path} block {i}:\n{proc.stderr[-2000:]}"


def _documented_command_lines() -> list[tuple[str, str]]:
    """``(page, command line)`` of every ``sacpid`` call in a ``sh`` block or an inline code
    span with options, continuation lines joined and comments dropped."""
    found = []
    for p in sorted(DOCS.rglob("*.md")):
        text = p.read_text()
        rel = p.relative_to(DOCS).as_posix()
        for block in re.findall(r"```sh\n(.*?)```", text, re.S):
            for line in block.replace("\\\n", " ").splitlines():
                line = line.split(" #")[0].split(" > ")[0].strip()
                if re.match(r"(\.venv/bin/)?sacpid ", line):
                    found.append((rel, line))
        found += [(rel, m) for m in re.findall(r"`(sacpid [^`]*--[^`]*)`", text)]
    return found


def test_documented_command_lines_parse():
    """Every documented ``sacpid`` command line parses with the real parser: no stale flags.
    Commands this CLI does not have are skipped (their pages say so, from the same parser)."""
    from toolkit.cli import build_parser

    lines = _documented_command_lines()
    assert len(lines) >= 15
    known = {n for n, _ in docs_cli.subcommands(build_parser())}
    for page_path, line in lines:
        args = shlex.split(line)[1:]
        if args[0] not in known:
            continue
        err = io.StringIO()
        try:
            with contextlib.redirect_stderr(err):
                build_parser().parse_args(args)
        except SystemExit:
            pytest.fail(f"{page_path}: `{line}` does not parse: {err.getvalue().strip()}")


def test_hooks_are_ruff_clean():
    """The docs hooks are Python too; ``make test`` lints toolkit/tests/benchmarks only."""
    ruff = Path(sys.executable).with_name("ruff")
    for args in (["check", "docs/hooks"], ["format", "--check", "docs/hooks"]):
        proc = subprocess.run([str(ruff), *args], cwd=ROOT, capture_output=True, text=True)
        assert proc.returncode == 0, f"ruff {' '.join(args)}:\n{proc.stdout}{proc.stderr}"


# ----------------------------------------------------------------------------- README results


def test_readme_results_match_the_results_files():
    """The README's results section is exactly what data/ generates: any number that
    disagrees with its JSON fails (regenerate with docs/hooks/docs_headline.py --write)."""
    readme = (ROOT / "README.md").read_text()
    assert docs_headline.current_section(readme) == docs_headline.readme_section(ROOT)


def test_readme_results_follow_a_changed_number(tmp_path: Path):
    """The generator reads the numbers from the files: a changed hand power changes the row."""
    for sub in ("results", "gainsets", "policies"):
        dst = tmp_path / "data" / sub
        dst.parent.mkdir(parents=True, exist_ok=True)
        dst.symlink_to(ROOT / "data" / sub)
    base = tmp_path / "data" / "results"
    base.unlink()
    base.mkdir()
    for f in (ROOT / "data" / "results").glob("*.json"):
        (base / f.name).write_text(f.read_text())
    # The paper rows' hand baseline runs in the same evaluation as their policies.
    path = base / "rl_eval_paper_scheduled_delta20.json"
    doc = json.loads(path.read_text())
    doc["controllers"]["hand"]["avg_mech_power_w"]["mean"] = 5.0
    path.write_text(json.dumps(doc))
    text = docs_headline.readme_section(tmp_path)
    row = next(line for line in text.splitlines() if "shipped `sac_paper`" in line)
    own = doc["per_seed"]["sac_delta20/seed1"]["avg_mech_power_w"]["mean"]
    assert f"| {100 * (own - 5.0) / 5.0:+.1f}% |" in row
    assert "hand 5.000 W" in text
    with pytest.raises(ValueError, match="no generated results section"):
        docs_headline.current_section("no markers here")


def test_headline_bullets_pick_the_shipped_policy_by_the_sweep_rule(tmp_path: Path):
    """The Go1 and battery bullets' picked policy is ``sacpid sweep --ship``'s pick: the mean
    of the last 5 training returns of each bundle's curve, a tie to the lowest seed."""
    import headline_bullets

    def bundle(name: str, seed: int, returns: list[float]) -> dict:
        folder = tmp_path / "data" / "policies" / name
        folder.mkdir(parents=True)
        rows = [f"{250 * i},{r},250" for i, r in enumerate(returns, 1)]
        (folder / f"{name}.csv").write_text("step,return,length\n" + "\n".join(rows) + "\n")
        (folder / f"{name}.json").write_text(json.dumps({"seed": seed}))
        return {"path": f"data/policies/{name}"}

    # The first return of a (a very good one) lies outside the window of 5: b is better.
    prov = {"policies": {"sac/seed0": bundle("a", 0, [100, -5, -5, -5, -5, -5]),
                         "sac/seed1": bundle("b", 1, [-9, -4, -4, -4, -4, -4])}}  # fmt: skip
    assert headline_bullets._picked(tmp_path, prov, ["sac/seed0", "sac/seed1"]) == "sac/seed1"
    # Equal means: the lowest training seed, whatever the labels' order.
    prov["policies"]["sac/x"] = bundle("c", 2, [-4] * 5)
    prov["policies"]["sac/seed9"] = bundle("d", 0, [-1, -4, -4, -4, -4, -4])
    assert headline_bullets._picked(tmp_path, prov, ["sac/x", "sac/seed9"]) == "sac/seed9"
    # A bundle without its curve is refused, not silently left out of the pick.
    (tmp_path / "data" / "policies" / "b" / "b.csv").unlink()
    with pytest.raises(ValueError, match="no training return for sac/seed1"):
        headline_bullets._picked(tmp_path, prov, ["sac/seed0", "sac/seed1"])


def test_shipped_policies_are_labelled_apart_from_multi_seed_means():
    """A shipped policy's own numbers are never presented as a multi-seed mean."""
    rows = [line for line in docs_headline.readme_section(ROOT).splitlines() if "| " in line]
    shipped = [r for r in rows if "shipped `" in r]
    assert len(shipped) == 2
    for r in shipped:
        assert "one policy's own result" in r and "not a mean" in r and "mean of" not in r
    means = [r for r in rows if "mean of 3 training seeds" in r]
    assert len(means) == 3 and not any("shipped" in r for r in means)


def test_a_shipped_bundle_that_is_not_its_seed_is_refused(tmp_path: Path):
    (tmp_path / "data").mkdir()
    (tmp_path / "data" / "results").symlink_to(ROOT / "data" / "results")
    (tmp_path / "data" / "gainsets").symlink_to(ROOT / "data" / "gainsets")
    pol = tmp_path / "data" / "policies"
    (pol / "seeds").mkdir(parents=True)
    for f in (ROOT / "data" / "policies" / "seeds").iterdir():
        (pol / "seeds" / f.name).symlink_to(f)
    (pol / "sac_ff").symlink_to(ROOT / "data" / "policies" / "sac_ff")
    # The paper bundle re-shipped from another seed: its manifest names another zip.
    (pol / "sac_paper").symlink_to(ROOT / "data" / "policies" / "seeds" / "sac_paper_s0")
    with pytest.raises(ValueError, match=r"data/policies/sac_paper is not"):
        docs_headline.headline_rows(tmp_path)
    # Its actor swapped for another seed's under the right manifest: refused too.
    (pol / "sac_paper").unlink()
    (pol / "sac_paper").mkdir()
    for f in (ROOT / "data" / "policies" / "sac_paper").iterdir():
        (pol / "sac_paper" / f.name).symlink_to(f)
    (pol / "sac_paper" / "actor.onnx").unlink()
    (pol / "sac_paper" / "actor.onnx").symlink_to(
        ROOT / "data" / "policies" / "seeds" / "sac_paper_s0" / "actor.onnx"
    )
    with pytest.raises(ValueError, match=r"sac_paper/actor\.onnx does not match"):
        docs_headline.headline_rows(tmp_path)


def test_reproduction_markdown_ranks_claims_per_setting_with_the_shipped_policy():
    """The shipped sac_paper is on the page; each claim has a ranked column per setting."""
    md = docs_results.reproduction_markdown(ROOT / "data" / "results", ROOT)
    claims = md.split("## The claims beside our numbers")[1].split("## Measured results")[0]
    power = next(line for line in claims.splitlines() if line.startswith("| Average power"))
    cells = [c.strip() for c in power.strip("|").split("|")]
    paper, ff = cells[2], cells[3]
    assert "shipped `sac_paper` (one policy's own result, not a mean)" in paper
    assert "shipped `sac_ff`" in ff and "shipped `sac_ff`" not in paper
    for cell in (paper, ff):
        entries = cell.split("<br>")
        values = [float(re.search(r": ([+-]\d+\.\d) %", e).group(1)) for e in entries]
        assert values == sorted(values)  # best (largest reduction) first
        assert [e.split(".")[0] for e in entries] == [str(i) for i in range(1, len(entries) + 1)]
    assert "## Latest round: multi-seed means and the shipped policies" in md
    page_src = (ROOT / "docs" / "reproduction.md").read_text()
    assert "shared/notes" not in page_src and "shared/notes" not in md


def test_reproduction_page_has_a_table_per_evaluation_suite():
    """Each committed suite file is drawn as its own table (a row per scenario, the paired
    change of every controller against tuned from the file), not as truncated JSON cells."""
    import headline_bullets

    md = docs_results.reproduction_markdown(ROOT / "data" / "results", ROOT)
    suites = sorted((ROOT / "data" / "results").glob("suite_*.json"))
    assert suites
    for path in suites:
        doc = json.loads(path.read_text())
        part = md.split(f"### `data/results/{path.name}`")[1].split("\n### ")[0]
        assert "`scenarios` (" not in part  # the generic records table is not used
        rows = {
            line.split(" | ")[0][2:]: line for line in part.splitlines() if line.startswith("| ")
        }
        for s in doc["scenarios"]:
            ch = s["controllers"]["shipped"]["vs_tuned"]["avg_mech_power_w"]
            assert (
                f"{ch['mean']:+.1f}% [{ch['ci_low']:+.1f}, {ch['ci_high']:+.1f}]" in rows[s["name"]]
            )
        beats = headline_bullets.suite_figures(doc, "shipped")["beats"]
        assert (
            f"- `shipped` (shipped policy's own numbers): less power than tuned at tracking "
            f"within +5% in {beats} of {len(doc['scenarios'])} scenarios" in part
        )
