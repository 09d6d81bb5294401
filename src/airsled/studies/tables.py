"""What the studies' reports share: Markdown tables, csv tables and small figures.

Every report of :mod:`airsled.studies` (REPORT.md, READINGS.md) is written with these, so that
their tables look alike and their figures stay small enough to check into docs/.
"""

from __future__ import annotations

import csv
import io
import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from airsled.io import atomic_write_bytes, atomic_write_text

__all__ = ["FIGURE_DPI", "md_table", "shrink_png", "write_csv"]

FIGURE_DPI = 100  # the reports' figures (checked into docs/reproduction/)


def md_table(header: Sequence[str], rows: Sequence[Sequence[str]], align: str = "") -> list[str]:
    """A Markdown table's lines; ``align`` is one letter per column, l or r (default: the first
    column left, the others right)."""
    align = align or "l" + "r" * (len(header) - 1)
    rule = ["---:" if a == "r" else "---" for a in align]
    lines = ["| " + " | ".join(header) + " |", "| " + " | ".join(rule) + " |"]
    lines += ["| " + " | ".join(r) + " |" for r in rows]
    return lines


def shrink_png(path: Path, dpi: float = FIGURE_DPI) -> None:
    """Resample a figure to ``dpi`` and store it with a 256-colour palette (about 3x smaller):
    the report's figures are checked into docs/, so they are kept small."""
    from PIL import Image

    with Image.open(path) as im:
        src_dpi = float(im.info.get("dpi", (dpi, dpi))[0]) or dpi
        rgb = im.convert("RGB")
    if src_dpi > dpi:
        w, h = rgb.size
        rgb = rgb.resize(
            (round(w * dpi / src_dpi), round(h * dpi / src_dpi)), Image.Resampling.LANCZOS
        )
    small = rgb.quantize(colors=256, method=Image.Quantize.MEDIANCUT, dither=Image.Dither.NONE)
    buf = io.BytesIO()
    small.save(buf, format="PNG", optimize=True, dpi=(dpi, dpi))
    atomic_write_bytes(path, buf.getvalue())


def write_csv(path: Path, header: Sequence[str], rows: Sequence[Sequence[Any]]) -> None:
    """A csv table (atomically); a missing or non-finite number is an empty cell."""
    buf = io.StringIO()
    writer = csv.writer(buf, lineterminator="\n")
    writer.writerow(header)
    for row in rows:
        writer.writerow(["" if v is None or (isinstance(v, float) and not math.isfinite(v))
                         else v for v in row])  # fmt: skip
    atomic_write_text(path, buf.getvalue())
