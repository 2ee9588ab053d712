"""The import structure: the analysis API loads no RL or physics stack, the module-level import
graph of ``toolkit/`` has no cycle, and the analysis core imports no higher stage."""

from __future__ import annotations

import ast
import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGE = ROOT / "toolkit"

#: Heavy stacks that the analysis API must not load.
HEAVY = ("gymnasium", "pybullet", "torch", "jax")

#: The analysis core: pure numerics over robot models, no simulation, RL, views or CLI.
CORE = (
    "toolkit.pid",
    "toolkit.margins",
    "toolkit.loops",
    "toolkit.plants",
    "toolkit.robots",
    "toolkit.gait",
    "toolkit.mimo",
    "toolkit.certify",
    "toolkit.errors",
    "toolkit._io",
    "toolkit._provenance",
)
#: Stages above the core, which it must not import.
HIGHER = (
    "toolkit.envs",
    "toolkit.rl",
    "toolkit.sim",
    "toolkit.commands",
    "toolkit.views",
    "toolkit.cli",
)


@pytest.mark.parametrize("module", ["toolkit", "toolkit.pid", "toolkit.margins", "toolkit.certify"])
def test_analysis_api_loads_no_rl_or_physics_stack(module: str) -> None:
    """In a fresh interpreter (nothing imported by other tests), importing ``module`` loads
    none of the heavy stacks, not even a submodule of one."""
    code = (
        "import sys, importlib\n"
        f"importlib.import_module({module!r})\n"
        f"heavy = {HEAVY!r}\n"
        "print(sorted(m for m in sys.modules if m.split('.')[0] in heavy))\n"
    )
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    out = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, env=env, cwd=ROOT, check=False
    )
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "[]", f"import {module} loaded {out.stdout.strip()}"


def _modules() -> dict[str, Path]:
    """Dotted name -> file of every module of the package (a package is its ``__init__``)."""
    mods = {}
    for path in PACKAGE.rglob("*.py"):
        parts = path.relative_to(ROOT).with_suffix("").parts
        if parts[-1] == "__init__":
            parts = parts[:-1]
        mods[".".join(parts)] = path
    return mods


def _is_type_checking(test: ast.expr) -> bool:
    return (isinstance(test, ast.Name) and test.id == "TYPE_CHECKING") or (
        isinstance(test, ast.Attribute) and test.attr == "TYPE_CHECKING"
    )


def _import_time_nodes(body: list[ast.stmt]):
    """Import statements that run when the module is imported: the module body, with its
    ``if``/``try``/``with`` blocks and class bodies, but not function bodies and not
    ``if TYPE_CHECKING:`` blocks."""
    for node in body:
        if isinstance(node, ast.Import | ast.ImportFrom):
            yield node
        elif isinstance(node, ast.If):
            if not _is_type_checking(node.test):
                yield from _import_time_nodes(node.body)
            yield from _import_time_nodes(node.orelse)
        elif isinstance(node, ast.Try):
            for block in (node.body, node.orelse, node.finalbody):
                yield from _import_time_nodes(block)
            for handler in node.handlers:
                yield from _import_time_nodes(handler.body)
        elif isinstance(node, ast.With | ast.ClassDef):
            yield from _import_time_nodes(node.body)


def _graph() -> dict[str, set[str]]:
    """Module -> the package modules it imports at module level."""
    mods = _modules()
    graph: dict[str, set[str]] = {}
    for name, path in mods.items():
        is_pkg = path.name == "__init__.py"
        deps: set[str] = set()
        for node in _import_time_nodes(ast.parse(path.read_text(), str(path)).body):
            if isinstance(node, ast.Import):
                targets = [a.name for a in node.names]
            else:
                base = node.module or ""
                if node.level:  # relative: from the module's own package upwards
                    pkg = name.split(".") if is_pkg else name.split(".")[:-1]
                    pkg = pkg[: len(pkg) - (node.level - 1)]
                    base = ".".join(pkg + ([base] if base else []))
                # ``from pkg import sub`` imports the submodule ``pkg.sub`` when there is one.
                subs = [f"{base}.{a.name}" for a in node.names if f"{base}.{a.name}" in mods]
                targets = subs or [base]
                if len(subs) < len(node.names):
                    targets.append(base)
            deps.update(t for t in targets if t in mods and t != name)
        graph[name] = deps
    return graph


def _cycle(graph: dict[str, set[str]]) -> list[str] | None:
    """One import cycle as a path ``[a, b, ..., a]``, or None."""
    state: dict[str, int] = {}  # 1 on the current path, 2 done
    path: list[str] = []

    def visit(node: str) -> list[str] | None:
        state[node] = 1
        path.append(node)
        for dep in sorted(graph[node]):
            if state.get(dep) == 1:
                return [*path[path.index(dep) :], dep]
            if dep not in state and (found := visit(dep)):
                return found
        path.pop()
        state[node] = 2
        return None

    for start in sorted(graph):
        if start not in state and (found := visit(start)):
            return found
    return None


def test_graph_sees_the_package() -> None:
    graph = _graph()
    assert {"toolkit", "toolkit.pid", "toolkit.certify.gainset", "toolkit.cli"} <= set(graph)
    # Known edges, so that a broken parser cannot pass the tests below vacuously.
    assert "toolkit.certify.proof" in graph["toolkit.certify.gainset"]
    assert "toolkit.certify.checker" in graph["toolkit.certify.proof"]
    assert "toolkit.errors" in graph["toolkit.pid"]
    assert "toolkit.margins.engine" in graph["toolkit.margins"]


def test_no_import_cycle_among_module_level_imports() -> None:
    cycle = _cycle(_graph())
    assert cycle is None, "import cycle: " + " -> ".join(cycle or [])


def test_cycle_finder_finds_a_cycle() -> None:
    assert _cycle({"a": {"b"}, "b": {"c"}, "c": {"a"}}) == ["a", "b", "c", "a"]
    assert _cycle({"a": {"b"}, "b": set()}) is None


def _in(name: str, prefixes: tuple[str, ...]) -> bool:
    return any(name == p or name.startswith(p + ".") for p in prefixes)


def test_analysis_core_imports_no_higher_stage() -> None:
    """Directly or through other modules, the core's module-level imports reach none of
    envs, rl, sim, commands, views or cli."""
    graph = _graph()
    core = sorted(m for m in graph if _in(m, CORE))
    assert len(core) > len(CORE)  # the packages' submodules are in
    for start in core:
        seen, stack, via = {start}, [start], {start: start}
        while stack:
            node = stack.pop()
            for dep in graph[node]:
                if dep in seen:
                    continue
                seen.add(dep)
                via[dep] = node
                stack.append(dep)
        bad = sorted(m for m in seen if _in(m, HIGHER))
        if bad:
            chain, node = [bad[0]], bad[0]
            while node != start:
                node = via[node]
                chain.append(node)
            pytest.fail(f"{start} imports {bad[0]}: " + " -> ".join(reversed(chain)))
