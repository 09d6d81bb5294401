"""Strict reading of the calibration CSV files: every problem names the file, the line and the fix.

The files are plain comma-separated text with one header row naming the columns. Lines whose first
field starts with ``#`` are comments (the shipped synthetic files use them to say so), blank lines
are skipped, and columns the reader does not know are ignored (a rig log may carry more). Every
value a reader asks for must be a finite number; :class:`CalibrationError` is raised on the first
problem, before anything is fitted or written.
"""

from __future__ import annotations

import csv
import math
import os
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from airsled.config import ConfigError

__all__ = ["CalibrationError", "Table", "read_table"]


class CalibrationError(ConfigError):
    """Calibration input is unusable: ``FILE:LINE: problem`` (the CLI exits with status 2).

    A subclass of :class:`~airsled.config.ConfigError`, so a caller that already turns
    configuration errors into exit status 2 handles it too.
    """

    def __init__(self, path: str | os.PathLike[str], line: int | None, problem: str) -> None:
        self.path = str(path)
        self.line = line
        self.problem = problem
        where = f"{self.path}:{line}" if line else self.path
        super().__init__(f"{where}: {problem}")


@dataclass(frozen=True)
class Table:
    """The numeric columns of a CSV file, with the file line of every row for later messages."""

    path: str
    columns: dict[str, np.ndarray]
    lines: np.ndarray  # int, the 1-based file line each row came from
    header_line: int

    def __len__(self) -> int:
        return int(self.lines.size)

    def __contains__(self, name: str) -> bool:
        return name in self.columns

    def __getitem__(self, name: str) -> np.ndarray:
        return self.columns[name]

    def get(self, name: str) -> np.ndarray | None:
        return self.columns.get(name)


def _number(text: str) -> float | None:
    try:
        return float(text)
    except ValueError:
        return None


def read_table(
    path: str | os.PathLike[str],
    required: Sequence[str | tuple[str, ...]],
    optional: Sequence[str] = (),
    expected: str = "",
) -> Table:
    """Read the named numeric columns of a CSV file.

    ``required`` lists column names; an entry that is a tuple means "exactly one of these" (for
    ``adc`` or ``volts``). ``optional`` columns are read when present. ``expected`` is the header
    to show in a message when columns are missing (e.g. ``"motor,force_n[,time_s]"``).
    """
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8-sig")
    except FileNotFoundError:
        raise CalibrationError(path, None, "no such file") from None
    except IsADirectoryError:
        raise CalibrationError(path, None, "is a folder, not a CSV file") from None
    except UnicodeDecodeError:
        raise CalibrationError(path, None, "not a text file (it is not UTF-8)") from None
    except OSError as exc:
        raise CalibrationError(path, None, f"cannot read ({exc.strerror})") from None

    header: list[str] | None = None
    header_line = 0
    wanted: dict[str, int] = {}
    values: dict[str, list[float]] = {}
    lines: list[int] = []
    # One record per physical line: a quoted field may not span lines, so an unclosed quote is
    # reported where it opens instead of swallowing the rest of the file.
    for line, raw in enumerate(text.splitlines(), start=1):
        if not raw.strip() or raw.lstrip().startswith("#"):
            continue
        try:
            row = next(csv.reader([raw], strict=True))
        except csv.Error as exc:
            raise CalibrationError(path, line, f"malformed CSV ({exc})") from None
        if header is None:
            header = [cell.strip().lower() for cell in row]
            header_line = line
            wanted = _resolve_columns(path, line, header, required, optional, expected)
            values = {name: [] for name in wanted}
            continue
        if len(row) != len(header):
            raise CalibrationError(
                path,
                line,
                f"{len(row)} fields, but the header (line {header_line}) names "
                f"{len(header)} columns",
            )
        for name, index in wanted.items():
            cell = row[index].strip()
            if not cell:
                raise CalibrationError(path, line, f"{name} is empty")
            value = _number(cell)
            if value is None:
                raise CalibrationError(path, line, f"{name} {cell!r} is not a number")
            if not math.isfinite(value):
                raise CalibrationError(path, line, f"{name} {cell!r} is not a finite number")
            values[name].append(value)
        lines.append(line)

    if header is None:
        raise CalibrationError(path, None, f"empty file: expected a header row {expected}".strip())
    if not lines:
        raise CalibrationError(path, header_line, "a header but no data rows")
    return Table(
        path=str(path),
        columns={name: np.asarray(v, dtype=np.float64) for name, v in values.items()},
        lines=np.asarray(lines, dtype=np.int64),
        header_line=header_line,
    )


def _resolve_columns(
    path: Path,
    line: int,
    header: list[str],
    required: Sequence[str | tuple[str, ...]],
    optional: Sequence[str],
    expected: str,
) -> dict[str, int]:
    want = f" (expected a header like {expected})" if expected else ""
    if all(_number(cell) is not None for cell in header):
        raise CalibrationError(
            path, line, f"no header row: the first line holds numbers, not column names{want}"
        )
    seen: set[str] = set()
    for cell in header:
        if cell and cell in seen:
            raise CalibrationError(path, line, f"column {cell!r} appears twice in the header")
        seen.add(cell)
    index = {name: i for i, name in enumerate(header)}
    found: dict[str, int] = {}
    for entry in required:
        names = (entry,) if isinstance(entry, str) else entry
        present = [n for n in names if n in index]
        if not present:
            hint = ""
            if len(header) == 1 and ";" in header[0]:
                hint = "; the file seems to use ';' between fields, write commas"
            missing = " or ".join(repr(n) for n in names)
            raise CalibrationError(
                path,
                line,
                f"missing column {missing}; the header has {', '.join(map(repr, header))}"
                f"{want}{hint}",
            )
        if len(present) > 1:
            raise CalibrationError(
                path, line, f"give only one of the columns {' or '.join(map(repr, present))}"
            )
        found[present[0]] = index[present[0]]
    for name in optional:
        if name in index:
            found[name] = index[name]
    return found
