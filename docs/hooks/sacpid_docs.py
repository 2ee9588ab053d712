"""mkdocs hook of the sac-pid-toolkit site: everything generated, so nothing can drift.

At build time this hook

* adds one API page per public module of ``toolkit/`` (found on disk, no import), each a
  mkdocstrings ``::: toolkit.module`` block, and lists them in the nav and on the API index;
* adds every ``notebooks/*.ipynb`` as a page (rendered by mkdocs-jupyter) and lists them in the
  nav under *Notebooks*, so notebooks added later appear without touching ``mkdocs.yml``; the
  page renders the notebook's executed copy in ``docs/notebooks/`` (written by
  ``sacpid notebooks``, with its outputs), which must hold the source's cells: a copy that is
  missing or stale is a warning (so a strict build fails) and the page shows the source;
* renders the figures of ``docs/hooks/docs_figures.py`` into ``figures/NAME.png`` with a provenance
  file ``figures/NAME.json`` beside each, and replaces ``<!-- sacpid:figure NAME -->`` in a
  page by the image and its provenance caption;
* replaces ``<!-- sacpid:cli-reference -->`` by the reference generated from
  :func:`toolkit.cli.build_parser`, ``<!-- sacpid:reproduction -->`` by the tables read from
  ``data/results/``, ``<!-- sacpid:refusals -->`` by the bad inputs each command refuses (run
  through the real CLI, ``docs_refusals``) and ``<!-- sacpid:api-index -->`` by the module list;
* copies ``data/results/**/*.png`` into the site under ``results/`` for the reproduction page;
* renders every formula to MathML (``docs_math``), so pages need no MathJax, font or CDN.

A figure that fails to render fails the build (an error, not a silently missing image).
"""

from __future__ import annotations

import ast
import hashlib
import json
import logging
import os
import posixpath
import re
import sys
from pathlib import Path
from typing import Any

from mkdocs.plugins import event_priority
from mkdocs.structure.files import File, Files

HOOKS = Path(__file__).resolve().parent
REPO = HOOKS.parents[1]


def _ensure_path() -> None:
    """Make the sibling modules (docs_figures, docs_cli, docs_results) and the repo importable.

    mkdocs restores ``sys.path`` after loading a hook, so this runs at every event.
    """
    for p in (str(REPO), str(HOOKS)):
        if p not in sys.path:
            sys.path.insert(0, p)


_ensure_path()

log = logging.getLogger("mkdocs.hooks.sacpid_docs")

# One BLAS thread (before numpy is first imported, by the figures): the analysis works on tiny
# matrices, where OpenBLAS threads only contend; on a loaded 2-core machine scipy's expm of a
# 3x3 matrix ran 100x slower with them.
for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

PACKAGE = REPO / "toolkit"
NOTEBOOKS = REPO / "notebooks"
#: The executed copies of the notebooks that the pages render (``sacpid notebooks`` writes them).
EXECUTED = REPO / "docs" / "notebooks"
RESULTS = REPO / "data" / "results"
API_DIR = "reference/api"
FIG_DIR = "figures"
MARKER = re.compile(r"<!--\s*sacpid:([a-z-]+)(?:\s+([\w.-]+))?\s*-->")

#: Public modules of the current build, fixed in ``on_files`` so that the nav, the pages and
#: the index agree even while modules are being added to the working tree.
_BUILD: dict[str, Any] = {}


# ----------------------------------------------------------------------------- discovery


def public_modules() -> list[str]:
    """Dotted names of every public module and package of ``toolkit/``, sorted.

    A module is public unless a component of its name starts with ``_`` (``toolkit._io``,
    ``toolkit.__main__``); ``toolkit`` itself is included.
    """
    names = []
    for path in sorted(PACKAGE.rglob("*.py")):
        rel = path.relative_to(REPO).with_suffix("")
        parts = list(rel.parts)
        if parts[-1] == "__init__":
            parts = parts[:-1]
        if any(p.startswith("_") for p in parts):
            continue
        if not all(
            (REPO.joinpath(*parts[:i]) / "__init__.py").exists() for i in range(1, len(parts))
        ):
            continue  # a stray file in a folder that is not a package
        if "__pycache__" in path.parts:
            continue
        names.append(".".join(parts))
    return sorted(set(names))


def module_summary(module: str) -> str:
    """First line of a module's docstring, read with :mod:`ast` (nothing is imported)."""
    parts = module.split(".")
    path = REPO.joinpath(*parts)
    path = path / "__init__.py" if path.is_dir() else path.with_suffix(".py")
    try:
        doc = ast.get_docstring(ast.parse(path.read_text()))
    except (OSError, SyntaxError, UnicodeDecodeError):
        return ""
    return (doc or "").strip().splitlines()[0] if doc else ""


def notebooks() -> list[Path]:
    """``notebooks/*.ipynb``, sorted by name."""
    return sorted(NOTEBOOKS.glob("*.ipynb")) if NOTEBOOKS.is_dir() else []


def executed_copy(path: Path) -> tuple[Path, str | None]:
    """The file a notebook's page renders: its executed copy, or the source and the reason.

    The copy in :data:`EXECUTED` is used when it holds the same cells as the source (same
    types and sources, in the same order) and records its provenance; otherwise the reason is
    returned with the source, which has no outputs.
    """
    from toolkit.commands.notebooks import PROVENANCE_KEY, source_mismatch

    copy = EXECUTED / path.name
    shown = copy.relative_to(REPO) if copy.is_relative_to(REPO) else copy
    regenerate = f"run `sacpid notebooks {path.stem}` from the repository root"
    if not copy.exists():
        return path, f"{path.name} has no executed copy in {shown.parent}; {regenerate}"
    try:
        source, executed = json.loads(path.read_text()), json.loads(copy.read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        return path, f"{shown} is not readable ({exc}); {regenerate}"
    why = source_mismatch(source, executed)
    if why is not None:
        return path, f"{shown} is stale: {why}; {regenerate}"
    if not isinstance(executed.get("metadata", {}).get(PROVENANCE_KEY), dict):
        return path, f"{shown} records no provenance; {regenerate}"
    return copy, None


def notebook_title(path: Path) -> str:
    """The first Markdown heading of a notebook, else its file name."""
    try:
        nb = json.loads(path.read_text())
        for cell in nb.get("cells", []):
            if cell.get("cell_type") == "markdown":
                src = "".join(cell.get("source", ""))
                for line in src.splitlines():
                    if line.startswith("#"):
                        return line.lstrip("#").strip()
    except (OSError, json.JSONDecodeError, AttributeError):
        pass
    return path.stem


def api_page(module: str) -> str:
    """The ``src_uri`` of a module's API page."""
    return f"{API_DIR}/{module}.md"


def _api_markdown(module: str) -> str:
    options = ""
    if module == "toolkit":
        # The package re-exports the curated API; its members are documented on their pages.
        options = "\n    options:\n      members: false\n"
    # mkdocstrings' root heading (level 1, see mkdocs.yml) is the page title.
    return f"::: {module}{options}\n"


# ----------------------------------------------------------------------------- events


def on_config(config, **kwargs):
    """Fill the nav's *Notebooks* and *API* sections from what exists on disk."""
    _ensure_path()
    nav = config.get("nav")
    if not nav:
        return config
    nb_entries = [{notebook_title(p): f"notebooks/{p.name}"} for p in notebooks()]
    _BUILD["nav_modules"] = public_modules()
    api_entries = [{m: api_page(m)} for m in _BUILD["nav_modules"]]

    def walk(items):
        out = []
        for item in items:
            if isinstance(item, dict):
                ((title, value),) = item.items()
                if value == "notebooks/index.md":
                    item = {title: ["notebooks/index.md", *nb_entries]}
                elif value == f"{API_DIR}/index.md":
                    item = {title: [f"{API_DIR}/index.md", *api_entries]}
                elif isinstance(value, list):
                    item = {title: walk(value)}
            out.append(item)
        return out

    config["nav"] = walk(nav)
    return config


@event_priority(100)  # before mkdocs-jupyter's on_files, so that it converts the notebooks
def on_files(files: Files, config, **kwargs) -> Files:
    """Add the API pages, notebooks, figures and results plots to the site."""
    _ensure_path()
    _BUILD["fingerprint"] = _toolkit_fingerprint()  # one per build: pages reuse the figures
    nav = _BUILD.get("nav_modules")
    modules = [m for m in public_modules() if nav is None or m in nav]
    _BUILD["modules"] = modules
    for module in modules:
        files.append(File.generated(config, api_page(module), content=_api_markdown(module)))
    for nb in notebooks():
        # The page is the executed copy in docs/notebooks/ (mkdocs found it there), unless it
        # is missing or stale: then the source, without outputs, and a warning.
        rendered, problem = executed_copy(nb)
        if problem:
            log.warning("notebook page without outputs: %s", problem)
        found = files.get_file_from_path(f"notebooks/{nb.name}")
        if found is not None:
            files.remove(found)
        files.append(
            File(
                f"notebooks/{nb.name}",
                src_dir=str(rendered.parents[1]),  # the repository (a source) or docs/ (a copy)
                dest_dir=config["site_dir"],
                use_directory_urls=config["use_directory_urls"],
            )
        )
    from docs_figures import FIGURES

    for name in FIGURES:
        png, prov = _figure(name)
        files.append(File.generated(config, f"{FIG_DIR}/{name}.png", content=png))
        text = json.dumps(prov, indent=2) + "\n"
        files.append(File.generated(config, f"{FIG_DIR}/{name}.json", content=text))
    _BUILD["result_pngs"] = sorted(RESULTS.rglob("*.png")) if RESULTS.is_dir() else []
    for png in _BUILD["result_pngs"]:
        rel = png.relative_to(RESULTS).as_posix()
        files.append(File.generated(config, f"results/{rel}", abs_src_path=str(png)))
    return files


def on_page_markdown(markdown: str, page, config, files, **kwargs) -> str:
    """Replace the ``<!-- sacpid:... -->`` markers of a page by generated content."""
    _ensure_path()
    src = page.file.src_uri

    def repl(m: re.Match) -> str:
        kind, arg = m.group(1), m.group(2)
        if kind == "figure":
            return _figure_markdown(arg, src)
        if kind == "cli-reference":
            from docs_cli import cli_markdown

            return cli_markdown()
        if kind == "refusals":
            from docs_refusals import refusals_markdown

            return refusals_markdown()
        if kind == "reproduction":
            from docs_results import reproduction_markdown

            return reproduction_markdown(RESULTS, REPO) + _results_plots(src)
        if kind == "switching-table":  # issue 14: the certificate's numbers, from the file
            from toolkit.commands.certify import switching_markdown

            return switching_markdown(REPO / "data" / "gainsets" / str(arg))
        if kind == "touchdown-table":  # issue 14: early/late touchdown the proof covers
            from toolkit.commands.certify import touchdown_markdown

            return touchdown_markdown(REPO / "data" / "gainsets" / str(arg))
        if kind == "api-index":
            return _api_index(src)
        if kind == "notebook-list":
            return _notebook_list(src)
        if kind == "command":
            return _command_note(arg, src)
        raise ValueError(f"{src}: unknown marker sacpid:{kind}")

    return MARKER.sub(repl, markdown)


def on_page_content(html: str, page, config, files, **kwargs) -> str:
    """Render the page's formulas to MathML at build time (no MathJax in the browser)."""
    _ensure_path()
    from docs_math import render_math

    return render_math(html, page.file.src_uri)


def on_post_page(output: str, page, config, **kwargs) -> str:
    """Drop the CDN loaders that mkdocs-jupyter's template writes into notebook pages."""
    _ensure_path()
    from docs_math import drop_external_loaders

    return drop_external_loaders(output)


# ----------------------------------------------------------------------------- helpers


def _toolkit_fingerprint() -> str:
    h = hashlib.sha256()
    for p in sorted(PACKAGE.rglob("*.py")) + sorted((REPO / "data").rglob("*.json")):
        st = p.stat()
        h.update(f"{p}:{st.st_mtime_ns}:{st.st_size}".encode())
    h.update((HOOKS / "docs_figures.py").read_bytes())
    return h.hexdigest()


def _figure(name: str) -> tuple[bytes, dict[str, Any]]:
    """A rendered figure, from the cache of the ``figures`` module while the code is unchanged.

    The cache lives in that module (imported once per process), not in this hook, which
    ``mkdocs serve`` reloads at every rebuild.
    """
    from docs_figures import CACHE as _FIGURE_CACHE
    from docs_figures import render

    if "fingerprint" not in _BUILD:
        _BUILD["fingerprint"] = _toolkit_fingerprint()
    key = (name, _BUILD["fingerprint"])
    if key not in _FIGURE_CACHE:
        png, prov = render(name)
        log.info("figure %s rendered in %.1f s", name, prov["seconds"])
        _FIGURE_CACHE[key] = (png, prov)
    return _FIGURE_CACHE[key]


def _rel(target: str, page_src: str) -> str:
    return posixpath.relpath(target, posixpath.dirname(page_src) or ".")


def _figure_markdown(name: str | None, page_src: str) -> str:
    from docs_figures import FIGURES

    if name not in FIGURES:
        raise ValueError(f"{page_src}: unknown figure {name!r}; known: {', '.join(FIGURES)}")
    _, prov = _figure(name)
    img = _rel(f"{FIG_DIR}/{name}.png", page_src)
    meta = _rel(f"{FIG_DIR}/{name}.json", page_src)
    funcs = ", ".join(f"`{f}`" for f in prov.get("functions", [])) or "none (schematic)"
    bits = [f"Computed and drawn by {funcs}"]
    for key in ("robot", "group", "gains", "config", "terrain", "gain_set"):
        if prov.get(key) is not None:
            bits.append(f"{key} `{prov[key]}`")
    bits.append(f"seed `{prov['seed']}`" if prov.get("seed") is not None else "no random seed")
    if prov.get("plant_hash"):
        bits.append(f"plant hash `{prov['plant_hash'][:12]}`")
    bits.append(f"sac-pid-toolkit {prov['toolkit_version']}")
    if prov.get("git_commit"):
        bits.append(f"commit `{prov['git_commit']}`")
    caption = (
        f"*Figure: {prov['title']}.* " + "; ".join(bits) + ". Regenerate: "
        f"`{prov['command']}` ([provenance]({meta}))."
    )
    return f'<figure markdown="span">\n![{prov["title"]}]({img})\n</figure>\n\n{caption}\n'


def _api_index(page_src: str) -> str:
    lines = ["| module | what it holds |", "| --- | --- |"]
    for m in _BUILD.get("modules", public_modules()):
        summary = re.sub(r":\w+:`~?([^`]+)`", r"`\1`", module_summary(m)).replace("|", "\\|")
        lines.append(f"| [`{m}`]({_rel(api_page(m), page_src)}) | {summary} |")
    return "\n".join(lines) + "\n"


#: The notebooks the project plans (issue 6); others found on disk are listed too.
PLANNED_NOTEBOOKS = {
    "01_gain_stability": "robot to certified set: linearise, margins of the hand-tuned gains, "
    "a margin map, certify a box, the report",
    "02_bode_and_margin_report": "Bode, Nyquist, sensitivity, step and margin-map plots inline, "
    "then the HTML report",
    "03_train_constrained_sac": "a tiny training run, then how to load the shipped policy",
    "04_energy_results": "reads data/results/: power, CoT and gain schedules against the "
    "paper's claims",
}


def _notebook_list(page_src: str) -> str:
    found = {p.stem: p for p in notebooks()}
    lines = ["| notebook | what it does |", "| --- | --- |"]
    for stem in sorted(set(PLANNED_NOTEBOOKS) | set(found)):
        what = PLANNED_NOTEBOOKS.get(stem, "")
        if stem in found:
            link = _rel(f"notebooks/{found[stem].name}", page_src)
            title = notebook_title(found[stem])
            cell = f"[`{stem}`]({link})" + (f": {title}" if title != stem else "")
        else:
            cell = f"`{stem}` (not in the repository yet)"
        lines.append(f"| {cell} | {what} |")
    return "\n".join(lines) + "\n"


def _command_note(name: str | None, page_src: str) -> str:
    """A link to a command's CLI reference, or a warning that this version lacks it."""
    from docs_cli import subcommands

    from toolkit.cli import build_parser

    names = [n for n, _ in subcommands(build_parser())]
    cli = _rel("reference/cli.md", page_src)
    if name in names:
        return f"*Reference: [`sacpid {name}`]({cli}#sacpid-{name}).*\n"
    return (
        f'!!! warning "Not in this version yet"\n'
        f"    `sacpid {name}` is not a command of this build of the CLI (it has "
        f"{', '.join(f'`{n}`' for n in names)}). The guide describes it as specified; "
        f"see the [CLI reference]({cli}) for what exists.\n"
    )


def _plot_provenance() -> dict[str, tuple[str, str]]:
    """``png path (relative to the repo) -> (results file, command)`` from the provenance of
    the results files that list their plots (``provenance.plots``, or ``provenance.plot`` for
    one, as ``sacpid falsify`` writes it)."""
    out: dict[str, tuple[str, str]] = {}
    for f in sorted(RESULTS.rglob("*.json")):
        try:
            prov = json.loads(f.read_text()).get("provenance") or {}
        except (OSError, UnicodeDecodeError, json.JSONDecodeError, AttributeError):
            continue
        plots = (prov.get("plots") or prov.get("plot")) if isinstance(prov, dict) else None
        for plot in plots if isinstance(plots, list) else [plots] if plots else []:
            path = Path(str(plot))
            path = path if path.is_absolute() else REPO / path
            key = path.resolve().as_posix()
            out[key] = (f.relative_to(REPO).as_posix(), str(prov.get("command", "-")))
    return out


def _results_plots(page_src: str) -> str:
    """The PNGs of ``data/results/`` (as found in ``on_files``), each with its provenance."""
    pngs = _BUILD.get("result_pngs") or []
    if not pngs:
        return ""
    prov = _plot_provenance()
    out = ["", "## Plots in `data/results/`", ""]
    for png in pngs:
        rel = png.relative_to(RESULTS).as_posix()
        src = prov.get(png.resolve().as_posix())
        note = (
            f"Produced by `{src[1]}` (provenance in `{src[0]}`)."
            if src
            else "No results file lists this plot in its provenance."
        )
        out += [
            f"![{rel}]({_rel('results/' + rel, page_src)})",
            "",
            f"`data/results/{rel}`: {note}",
            "",
        ]
    return "\n".join(out)
