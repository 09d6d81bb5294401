"""What ships cites what a user has: the paper's sections, equations, tables and figures
(docs/paper.md) and the project's own docs pages, never the team's private notes or its issue
tracker, which a user of airsled does not have."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]

#: What a user reads: the package, its docs, the README, the changelog, the examples, the
#: benchmarks that docs/performance.md quotes and the firmware.
SHIPPED = ("src/airsled", "docs", "README.md", "CHANGELOG.md", "examples", "benchmarks", "firmware")
TEXT_SUFFIXES = {".py", ".md", ".toml", ".txt", ".json", ".csv", ".ino", ".c", ".h", ".cfg"}

#: Citations a user cannot follow: the team's working summary and its issue numbers.
FORBIDDEN = re.compile(r"SPEC §|SPEC\.md|issue #\d+", re.IGNORECASE)


def shipped_files() -> list[Path]:
    files: list[Path] = []
    for name in SHIPPED:
        root = REPO / name
        if root.is_file():
            files.append(root)
        elif root.is_dir():
            files += sorted(
                p
                for p in root.rglob("*")
                if p.is_file()
                and p.suffix in TEXT_SUFFIXES
                and "egg-info" not in str(p)
                and "__pycache__" not in p.parts
                and "build" not in p.relative_to(REPO).parts
            )
    return files


def test_the_shipped_tree_is_found() -> None:
    names = {p.relative_to(REPO).as_posix() for p in shipped_files()}
    assert {"README.md", "CHANGELOG.md", "src/airsled/params.py", "docs/paper.md"} <= names


@pytest.mark.parametrize("path", shipped_files(), ids=lambda p: p.relative_to(REPO).as_posix())
def test_no_citation_of_what_users_do_not_have(path: Path) -> None:
    text = path.read_text(encoding="utf-8", errors="replace")
    hits = [
        f"{path.relative_to(REPO)}:{text.count(chr(10), 0, m.start()) + 1}: {m.group(0)!r}"
        for m in FORBIDDEN.finditer(text)
    ]
    assert not hits, (
        "cite the paper (paper §3.1, eq. 4, Table 1; docs/paper.md) or a docs/ page instead:\n"
        + "\n".join(hits)
    )


def test_the_rule_catches_what_it_forbids() -> None:
    for bad in ("(SPEC §6)", "see SPEC.md", "issue #9", "Issue #12"):
        assert FORBIDDEN.search(bad), bad
    for fine in ("paper §3.3", "eq. 12", "Table 1", "docs/readings.md", "optuna/optuna#1092"):
        assert not FORBIDDEN.search(fine), fine


def test_the_readme_links_the_paper_page() -> None:
    assert "(docs/paper.md)" in (REPO / "README.md").read_text()
