"""The package's layout (README, "Layout"): no import circles, and no upward arrows.

The import graph of ``src/airsled`` is built from the source with :mod:`ast`: every ``import``
and ``from ... import`` of an airsled module, at module level and inside functions (a command
imports its heavy modules there), ``TYPE_CHECKING`` blocks included. Two promises are held:

* there is no cycle in it: two modules that need each other want the shared part in a third;
* each part imports only the parts below it (the table :data:`MAY_IMPORT`, which the README's
  layout section states in words): the learning core never imports the bench, the studies, the
  tuner, the hardware or the command line; a study never imports another study; a report is
  imported only by its own command; only a command imports the command line's helpers.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

SRC = Path(__file__).parents[1] / "src"
PACKAGE = SRC / "airsled"

#: The learning core: the paper's system, learners and measures.
CORE = {
    "params",
    "jit",
    "rig",
    "features",
    "agents",
    "learners",
    "scheme",
    "metrics",
    "env",
    "_gym",
}
#: Files and configuration (``io`` holds the atomic writes and the folder lock).
FILES = {"io", "config"}
#: Tools every long command shares.
TOOLS = {"progress", "tensorboard"}
#: The command line's own modules: only commands import them.
CLI = {"cli", "cli_common", "cli_options", "train_run"}

#: part -> the parts it may import (each may import itself). A part is a top-level module or a
#: sub-package of airsled; ``airsled`` itself is the package's __init__ (the version, lazily).
MAY_IMPORT: dict[str, set[str]] = {
    "airsled": {"_gym"},
    "params": set(),
    "jit": set(),
    "rig": {"params", "jit"},
    "features": {"params", "jit"},
    "agents": {"params", "jit", "features"},
    # a learner is one file and one registry line (docs/extending.md); the paper's nine wrap agents
    "learners": {"params", "jit", "features", "agents"},
    "scheme": {"params", "jit", "rig", "features", "agents", "learners"},
    "metrics": {"params", "learners"},  # the labels of every registered learner
    "_gym": set(),
    "env": {"params", "jit", "rig", "_gym"},
    "io": set(),
    "config": {"airsled", "params", "io", "learners"},
    "progress": CORE | FILES,
    "tensorboard": CORE | FILES,
    "hardware": CORE | FILES | {"airsled"},
    "calibration": CORE | FILES | {"airsled", "hardware", "progress"},
    "experiments": CORE | FILES | TOOLS | {"airsled"},
    "control": CORE | FILES | {"experiments"},
    # a rig profile fitted to a run's step logs (airsled identify): a tool beside the studies
    "identify": CORE | FILES | TOOLS | {"airsled", "experiments"},
    # plan and Dyna's Python side (docs/model_based.md): the registry names it, the scheme calls it
    "model_based": CORE | {"control", "identify"},
    # the scheme on any Gymnasium env: a wrapper of the env, learners behind the contract
    "pseudo_episodic": CORE | {"learners"},
    "studies": CORE
    | FILES
    | TOOLS
    # model_based: the model-based study tests what a plan run deploys (docs/model_based.md)
    | {"airsled", "experiments", "control", "identify", "pseudo_episodic", "model_based"},
    "tune": CORE | FILES | TOOLS | {"airsled", "experiments"},
    "cli": CORE | FILES | TOOLS | {"airsled", "experiments", "hardware", "cli"},
}
#: Where a part's command modules are: they may also import the command line's helpers
#: (``cli_common``, ``cli_options``), but never ``airsled.cli`` itself (the app), and the output
#: rule that every command follows (:data:`FOR_COMMANDS`).
COMMAND_NAMES = ("command", "cli", "virtual_rig_cli", "run")  # run: what a command does
FOR_COMMANDS = {"airsled.experiments.outdir"}

#: Cycles allowed for now (none: the hardware one is gone).
KNOWN_CYCLES: set[frozenset[str]] = set()


def _modules() -> dict[str, Path]:
    out = {}
    for path in PACKAGE.rglob("*.py"):
        parts = list(path.relative_to(SRC).with_suffix("").parts)
        if parts[-1] == "__init__":
            parts.pop()
        out[".".join(parts)] = path
    return out


MODULES = _modules()


def _resolve(name: str) -> str | None:
    """The airsled module that ``import name`` loads (a name inside a module: the module)."""
    while name and name not in MODULES:
        name = name.rpartition(".")[0]
    return name or None


def imports_of(module: str) -> set[str]:
    """Every airsled module that ``module`` imports, anywhere in its source."""
    path = MODULES[module]
    package = module if path.name == "__init__.py" else module.rpartition(".")[0]
    found: set[str] = set()
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            found |= {_resolve(a.name) for a in node.names if a.name.startswith("airsled")}
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:  # relative: from the package, up level - 1
                up = package.split(".")[: len(package.split(".")) - node.level + 1]
                base = ".".join([*up, base] if base else up)
            if base != "airsled" and not base.startswith("airsled."):
                continue
            for alias in node.names:  # "from airsled.x import y": y may be a module
                full = f"{base}.{alias.name}"
                found.add(full if full in MODULES else _resolve(base))
    found.discard(None)
    found.discard(module)
    return found  # type: ignore[return-value]


GRAPH = {m: imports_of(m) for m in MODULES}


def cycles(graph: dict[str, set[str]]) -> list[set[str]]:
    """The strongly connected components of more than one module (Tarjan's algorithm)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    found: list[set[str]] = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        on_stack.add(v)
        for w in sorted(graph[v]):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on_stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            component = set()
            while True:
                w = stack.pop()
                on_stack.discard(w)
                component.add(w)
                if w == v:
                    break
            if len(component) > 1:
                found.append(component)

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return found


def part_of(module: str) -> str:
    """The part of the layout a module belongs to: its sub-package or top-level module."""
    parts = module.split(".")
    if len(parts) == 1:
        return "airsled"
    return "cli" if parts[1] in CLI else parts[1]


def is_command(module: str) -> bool:
    return module.rpartition(".")[2] in COMMAND_NAMES or part_of(module) == "cli"


# --------------------------------------------------------------------------------------
def test_the_graph_sees_imports_inside_functions_and_relative_ones(tmp_path):
    assert "airsled.experiments.runner" in GRAPH["airsled.cli"]  # imported inside train()
    assert "airsled.params" in GRAPH["airsled.scheme"]  # at module level
    assert cycles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [{"a", "b", "c"}]
    assert cycles({"a": {"b"}, "b": set()}) == []


def test_there_is_no_import_cycle():
    """Two modules never import each other, directly or through others."""
    found = [c for c in cycles(GRAPH) if frozenset(c) not in KNOWN_CYCLES]
    assert not found, "import cycles: " + "; ".join(" <-> ".join(sorted(c)) for c in found)


def test_every_part_of_the_package_is_in_the_layout():
    unknown = sorted({part_of(m) for m in MODULES} - set(MAY_IMPORT))
    assert not unknown, f"add {unknown} to MAY_IMPORT here and to the README's layout"


def test_no_upward_arrows():
    """Each part imports only the parts the layout puts below it (README, "Layout")."""
    wrong = []
    for module, deps in GRAPH.items():
        part = part_of(module)
        allowed = MAY_IMPORT[part] | {part}
        for dep in deps:
            target = part_of(dep)
            if is_command(module) and (
                (target == "cli" and dep != "airsled.cli") or dep in FOR_COMMANDS
            ):
                continue  # a command may use cli_common, cli_options and the output rule
            if target not in allowed:
                wrong.append(f"{module} -> {dep}")
    assert not wrong, "imports against the layout:\n" + "\n".join(sorted(wrong))


@pytest.mark.parametrize("core", sorted(CORE))
def test_the_core_never_imports_the_bench_studies_tuner_hardware_or_cli(core):
    outer = {"experiments", "studies", "tune", "hardware", "calibration", "cli"}
    for module, deps in GRAPH.items():
        if part_of(module) == core:
            assert not {part_of(d) for d in deps} & outer, f"{module} imports {deps}"


def test_nothing_imports_the_command_line_app():
    assert not [m for m, deps in GRAPH.items() if "airsled.cli" in deps]


def test_a_study_never_imports_another_study():
    """``studies/<name>/`` may use what the studies share (``studies/*.py``) and the bench, never
    another study's package: what two studies share moves beside them."""
    wrong = []
    for module, deps in GRAPH.items():
        parts = module.split(".")
        if parts[:2] != ["airsled", "studies"]:
            continue
        own = parts[2] if len(parts) > 3 else None  # None: a shared module of studies/
        for dep in deps:
            d = dep.split(".")
            if d[:2] == ["airsled", "studies"] and len(d) > 3 and d[2] != own:
                wrong.append(f"{module} -> {dep}")
            if (
                d[:2] == ["airsled", "studies"]
                and len(d) == 3
                and MODULES[dep].name == "__init__.py"
            ):
                wrong.append(f"{module} -> {dep} (a study package's __init__)")
    assert not wrong, "\n".join(wrong)


def test_a_report_is_imported_only_by_its_own_command():
    """The study never imports its report: the command runs the study, then the report."""
    wrong = []
    for module, deps in GRAPH.items():
        for dep in deps:
            package, _, name = dep.rpartition(".")
            if not name.startswith("report"):
                continue
            same = module.rpartition(".")[0] == package
            mine = module.rpartition(".")[2]
            if not same or not (mine in COMMAND_NAMES or mine.startswith("report")):
                wrong.append(f"{module} -> {dep}")
    assert not wrong, "\n".join(wrong)
