"""Types: no new ``Any`` in the public signatures of the learning core.

mypy checks the core strictly (``make typecheck``, pyproject.toml's ``[tool.mypy]``), but
strict mode still accepts an explicit ``Any``. This test counts the public functions and
methods of the core whose signature names ``Any`` and holds each module to its count of
today: a new learner, rig or measure says what it takes and returns (a numpy array is
``airsled.params.FloatArray``, a learner's parameters their named tuple). Lower a ceiling
when you remove an ``Any``; a module that is not listed may have none.
"""

from __future__ import annotations

import ast
import tomllib
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PACKAGE = ROOT / "src" / "airsled"

#: the strict core (pyproject.toml's strict override), as paths under src/airsled
CORE = ("params.py", "rig", "agents", "scheme.py", "features.py", "metrics.py", "learners")

#: public signatures naming Any, per module (what is left is heterogeneous by nature)
ANY_CEILING: dict[str, int] = {
    "params.py": 4,  # replace(**changes) of mixed-type fields; describe()'s JSON rows
    "scheme.py": 5,  # checkpoint states, EpisodeRecord.row(), any registered learner
    "metrics.py": 3,  # the JSON summaries of metrics.json
    "learners/__init__.py": 1,  # the lazy module __getattr__
    "learners/base.py": 10,  # the Learner contract: an action of any space, checkpoint states
    "learners/registry.py": 1,  # make_learner: whatever learner the registry's factory makes
    "learners/spaces.py": 2,  # Gymnasium spaces of any kind, the learner made for them
}


def core_modules() -> list[Path]:
    out: list[Path] = []
    for name in CORE:
        path = PACKAGE / name
        out.extend(sorted(path.rglob("*.py")) if path.is_dir() else [path])
    return out


def _names_any(node: ast.expr | None) -> bool:
    if node is None:
        return False
    return any(
        (isinstance(n, ast.Name) and n.id == "Any")
        or (isinstance(n, ast.Attribute) and n.attr == "Any")
        or (isinstance(n, ast.Constant) and isinstance(n.value, str) and "Any" in n.value)
        for n in ast.walk(node)
    )


def _public(name: str) -> bool:
    return not name.startswith("_") or (name.startswith("__") and name.endswith("__"))


def public_signatures(tree: ast.Module) -> list[ast.FunctionDef | ast.AsyncFunctionDef]:
    """Module-level public functions and the public methods of module-level public classes."""
    out: list[ast.FunctionDef | ast.AsyncFunctionDef] = []
    for node in tree.body:
        if isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef) and _public(node.name):
            out.append(node)
        elif isinstance(node, ast.ClassDef) and not node.name.startswith("_"):
            out.extend(
                item
                for item in node.body
                if isinstance(item, ast.FunctionDef | ast.AsyncFunctionDef) and _public(item.name)
            )
    return out


def signature_uses_any(func: ast.FunctionDef | ast.AsyncFunctionDef) -> bool:
    a = func.args
    params = [*a.posonlyargs, *a.args, *a.kwonlyargs]
    params += [p for p in (a.vararg, a.kwarg) if p is not None]
    return _names_any(func.returns) or any(_names_any(p.annotation) for p in params)


def any_counts() -> dict[str, int]:
    counts: dict[str, int] = {}
    for path in core_modules():
        tree = ast.parse(path.read_text(encoding="utf-8"))
        n = sum(signature_uses_any(f) for f in public_signatures(tree))
        if n:
            counts[path.relative_to(PACKAGE).as_posix()] = n
    return counts


def test_no_new_any_in_the_public_signatures_of_the_core() -> None:
    counts = any_counts()
    over = {m: (n, ANY_CEILING.get(m, 0)) for m, n in counts.items() if n > ANY_CEILING.get(m, 0)}
    assert not over, (
        "public signatures of the strict core name Any (module: count, ceiling): "
        + ", ".join(f"{m}: {n} > {c}" for m, (n, c) in sorted(over.items()))
        + "; give them their real types (airsled.params.FloatArray and its kin for arrays)"
    )


def test_the_ceilings_are_today_s_counts() -> None:
    """A ceiling above its module's count would let an Any back in unnoticed: lower it."""
    counts = any_counts()
    stale = {m: c for m, c in ANY_CEILING.items() if counts.get(m, 0) < c}
    assert not stale, f"lower these ceilings to the modules' counts {counts}: {stale}"


def test_the_counter_sees_an_any() -> None:
    tree = ast.parse(
        "from typing import Any\n"
        "def f(x: Any) -> int: ...\n"
        "def g(x: int) -> 'dict[str, Any]': ...\n"
        "def _h(x: Any) -> None: ...\n"
        "class C:\n    def m(self, *a: typing.Any) -> None: ...\n"
        "def k(x: int) -> int: ...\n"
    )
    names = [f.name for f in public_signatures(tree) if signature_uses_any(f)]
    assert names == ["f", "g", "m"]


def test_mypy_checks_the_core_strictly() -> None:
    """pyproject.toml's strict override names every part of the core (a package with its
    modules), with the flags of mypy's --strict that apply per module."""
    config = tomllib.loads((ROOT / "pyproject.toml").read_text(encoding="utf-8"))["tool"]["mypy"]
    assert config["files"] == ["src/airsled"]
    strict = [o for o in config["overrides"] if o.get("disallow_untyped_defs")]
    assert len(strict) == 1
    modules = set(strict[0]["module"])
    for name in CORE:
        dotted = "airsled." + name.removesuffix(".py")
        assert dotted in modules, dotted
        if (PACKAGE / name).is_dir():
            assert dotted + ".*" in modules, dotted + ".*"
    flags = (
        "disallow_any_generics", "disallow_subclassing_any", "disallow_untyped_calls",
        "disallow_incomplete_defs", "check_untyped_defs", "disallow_untyped_decorators",
        "warn_return_any", "no_implicit_reexport", "strict_equality", "extra_checks",
    )  # fmt: skip
    for flag in flags:
        assert strict[0].get(flag, config.get(flag)) is True, flag
    for override in config["overrides"]:  # no module of the core relaxed elsewhere
        relaxed = set(
            override["module"] if isinstance(override["module"], list) else [override["module"]]
        )
        if override is not strict[0] and (
            "disable_error_code" in override or override.get("ignore_errors")
        ):
            assert not relaxed & modules, relaxed & modules
