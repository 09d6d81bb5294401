"""One table over several tune directories (one study per variant), and the shipped config.

    python -m airsled.tune.summary tuning/ideal --config-out configs/tuned-ideal.toml \
        --markdown tuning/ideal/SUMMARY.md

Each DIR/*/ holds an ``airsled tune`` directory (``heldout.json``, ``best.toml``, the study
file). The table gives every variant's held-out numbers for its tuned configuration and for the
paper's settings. The configuration shipped with ``--config-out`` is the variant whose study
chose the best value on its validation seeds (or, for a study reported without validation, the
best *in-search* value: search seeds, ``trials.csv``), so that the held-out numbers reported for
it were not used to choose it.
"""

from __future__ import annotations

import argparse
import csv
import json
import math
from pathlib import Path
from typing import Any

from airsled.config import atomic_write_text

__all__ = ["collect", "table", "main"]


def _best_in_search(d: Path) -> float:
    with (d / "trials.csv").open() as fh:
        values = [float(r["value"]) for r in csv.DictReader(fh) if r["state"] == "COMPLETE"]
    return max(values)


def _choice(doc: dict[str, Any], search_best: float) -> tuple[float, str]:
    """The value a study's configuration was chosen on, and on which seeds."""
    sel = doc.get("selection") or {}
    if sel.get("validation_seeds"):
        chosen = next(c for c in sel["candidates"] if c["number"] == sel["trial"])
        return float(chosen["validation_value"]), "validation"
    return search_best, "in-search"


def collect(root: Path) -> list[dict[str, Any]]:
    """Every tune directory under ``root``: its held-out results and in-search best value."""
    rows = []
    for d in sorted(p for p in root.iterdir() if (p / "heldout.json").exists()):
        doc = json.loads((d / "heldout.json").read_text())
        search_best = _best_in_search(d)
        choice, on = _choice(doc, search_best)
        for key, tuned in doc["tuned"].items():
            rows.append(
                {
                    "dir": d,
                    "variant": key,
                    "tuned": tuned,
                    "paper": doc["paper"][key],
                    "ceiling": doc.get("ceiling"),
                    "search_best": search_best,
                    "choice": choice,
                    "chosen_on": on,
                    "trials": sum(1 for _ in (d / "trials.csv").open()) - 1,
                }
            )
    return rows


def _f(x: float | None) -> str:
    return "–" if x is None or not math.isfinite(x) else f"{x:.2f}"


def _ci(p: list[float | None]) -> str:
    return f"[{_f(p[0])}, {_f(p[1])}]"


def table(rows: list[dict[str, Any]]) -> str:
    """Markdown: per variant, max avg. reward and control median (held-out) tuned vs paper."""
    from airsled.metrics import variant_label

    lines = [
        "| variant | trials | max avg. paper | max avg. tuned | control median paper | "
        "control median tuned | best seed tuned |",
        "|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        a, v = r["variant"].split("/")
        p, t = r["paper"], r["tuned"]
        lines.append(
            f"| {variant_label(a, v)} | {r['trials']} "
            f"| {_f(p['max_avg_reward'])} {_ci(p['max_avg_reward_ci'])} "
            f"| {_f(t['max_avg_reward'])} {_ci(t['max_avg_reward_ci'])} "
            f"| {_f(p['control_median'])} {_ci(p['control_median_ci'])} "
            f"| {_f(t['control_median'])} {_ci(t['control_median_ci'])} "
            f"| {_f(t['control_best'])} |"
        )
    better = sum(r["tuned"]["max_avg_reward"] > r["paper"]["max_avg_reward"] for r in rows)
    worst = min(rows, key=lambda r: r["tuned"]["control_median"])
    best = max(rows, key=lambda r: r["choice"])
    lines += [
        "",
        f"Tuned beats the paper's settings by max avg. reward (held-out) in {better} of "
        f"{len(rows)} variants. Worst tuned control median: {_f(worst['tuned']['control_median'])}"
        f" ({worst['variant']}). Best study by its {best['chosen_on']} value: {best['variant']} "
        "(held-out control "
        f"median {_f(best['tuned']['control_median'])}, best seed "
        f"{_f(best['tuned']['control_best'])}, max avg. {_f(best['tuned']['max_avg_reward'])}).",
    ]
    if rows and rows[0]["ceiling"] is not None:
        lines[-1] += f" Optimal controller: {_f(rows[0]['ceiling'])}."
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description="Summarise per-variant tune directories.")
    ap.add_argument("root", type=Path)
    ap.add_argument("--config-out", type=Path, help="copy the best study's best.toml here")
    ap.add_argument("--markdown", type=Path, help="write the table here")
    a = ap.parse_args(argv)
    rows = collect(a.root)
    if not rows:
        raise SystemExit(f"{a.root}: no tune directories with a report")
    text = table(rows)
    print(text)
    if a.markdown:
        atomic_write_text(a.markdown, text + "\n")
    if a.config_out:
        best = max(rows, key=lambda r: r["choice"])
        header = (
            f"# Shipped by `make tuned-configs` (docs/tuning.md): of the studies in {a.root}, "
            f"{best['variant']}'s chose\n# the best {best['chosen_on']} value "
            f"({_f(best['choice'])}). Held-out (seeds of this "
            f"file): control median {_f(best['tuned']['control_median'])}, max avg. "
            f"{_f(best['tuned']['max_avg_reward'])}.\n"
        )
        atomic_write_text(a.config_out, header + (best["dir"] / "best.toml").read_text())
        print(f"wrote {a.config_out} from {best['dir']}")


if __name__ == "__main__":
    main()
