"""STUDY.md and the figures of ``airsled generalize``, from ``study.json``'s summary.

The command calls this module after the study has written its results; the study never
imports it. Every number in STUDY.md comes from ``study.json`` (and so from ``runs.jsonl``).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from airsled.studies.generalize.runs import CONDITION_LABELS, CONDITIONS

__all__ = ["draw_figures", "write_report"]

COLOURS = {
    "oracle": "#444444",
    "reset-free": "#d62728",
    "scheme": "#1f77b4",
    "scheme-updates": "#2ca02c",
}
MEASURES = (
    ("auc", "deployed AUC"),
    ("final_eval", "deployed, final"),
    ("continuing_avg_reward", "continuing avg. reward"),
    ("test_return", "in-place test return"),
    ("interventions", "interventions"),
)


def _slug(env_id: str) -> str:
    return env_id.replace("/", "-").replace(":", "-")


def draw_figures(out: Path, doc: dict[str, Any]) -> list[Path]:
    """``figures/<env>.png`` (the deployed policy's evaluation curves, mean and 95 % CI per
    condition, one panel per learner) and ``figures/gap.png`` (the closed share of the gap)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    figures = out / "figures"
    figures.mkdir(parents=True, exist_ok=True)
    paths: list[Path] = []
    envs = doc["summary"]["envs"]
    for env_id, learners in envs.items():
        n = len(learners)
        fig, axes = plt.subplots(1, n, figsize=(4.2 * n, 3.3), squeeze=False)
        for ax, (learner, ldoc) in zip(axes[0], learners.items(), strict=True):
            for condition in CONDITIONS:
                cell = ldoc["cells"].get(condition)
                if cell is None:
                    continue
                x = cell["eval_steps"]
                y = [float("nan") if v is None else v for v in cell["eval_mean"]]
                lo = [float("nan") if v is None else v for v in cell["eval_low"]]
                hi = [float("nan") if v is None else v for v in cell["eval_high"]]
                colour = COLOURS[condition]
                ax.plot(x, y, color=colour, label=CONDITION_LABELS[condition], lw=1.6)
                ax.fill_between(x, lo, hi, color=colour, alpha=0.15, lw=0)
            ax.set_title(f"{learner}", fontsize=10)
            ax.set_xlabel("steps on the env (training + exploration)")
            ax.grid(alpha=0.3)
        axes[0][0].set_ylabel("deployed policy return")
        axes[0][-1].legend(fontsize=7, loc="lower right")
        fig.suptitle(f"{env_id}: deployed policy from the standard starts", fontsize=11)
        fig.tight_layout()
        path = figures / f"{_slug(env_id)}.png"
        fig.savefig(path, dpi=110)
        plt.close(fig)
        paths.append(path)

    rows = []
    for env_id, learners in envs.items():
        for learner, ldoc in learners.items():
            for condition, c in ldoc["verdict"].get("closed", {}).items():
                if c.get("mean") is not None:
                    rows.append((f"{env_id} {learner}", condition, c))
    fig, ax = plt.subplots(figsize=(7.5, 0.45 * max(len(rows), 1) + 1.2))
    for k, (_, condition, c) in enumerate(rows):
        mean, lo, hi = c["mean"], c["low"], c["high"]
        err = [[mean - lo if lo is not None else 0], [hi - mean if hi is not None else 0]]
        ax.errorbar(mean, k, xerr=err, fmt="o", color=COLOURS[condition], capsize=3)
    ax.set_yticks(range(len(rows)), [f"{r[0]} ({r[1]})" for r in rows], fontsize=8)
    ax.axvline(0.0, color=COLOURS["reset-free"], lw=1, ls="--")
    ax.axvline(1.0, color=COLOURS["oracle"], lw=1, ls="--")
    ax.set_xlabel("share of the gap closed (0 = reset-free, 1 = oracle resets), 95 % CI")
    if not rows:
        ax.text(0.5, 0.5, "no env × learner with a gap to close", ha="center", va="center",
                transform=ax.transAxes)  # fmt: skip
    ax.grid(alpha=0.3, axis="x")
    fig.tight_layout()
    path = figures / "gap.png"
    fig.savefig(path, dpi=110)
    plt.close(fig)
    paths.append(path)
    return paths


def _fmt(v: dict[str, Any] | None, digits: int = 1) -> str:
    if v is None or v.get("mean") is None:
        return "–"
    mean = f"{v['mean']:.{digits}f}"
    if v.get("low") is None or v.get("high") is None:
        return mean
    return f"{mean} [{v['low']:.{digits}f}, {v['high']:.{digits}f}]"


def _pct(v: dict[str, Any]) -> str:
    if v.get("mean") is None:
        return "–"
    lo = "?" if v.get("low") is None else f"{100 * v['low']:.0f}"
    hi = "?" if v.get("high") is None else f"{100 * v['high']:.0f}"
    return f"{100 * v['mean']:.0f} % [{lo}, {hi}]"


def verdict_line(env_id: str, learner: str, verdict: dict[str, Any]) -> str:
    """One sentence: the rule's verdict on one env × learner."""
    v = verdict["verdict"]
    if v == "not judged":
        return f"{learner}: not judged ({verdict.get('why', '')})"
    if v == "not learned":
        gain = _fmt(verdict.get("oracle_gain"))
        return (
            f"{learner}: **not learned** — with oracle resets the deployed return rose by "
            f"{gain} over the budget (CI reaches 0): too few steps to judge the scheme"
        )
    gap = _fmt(verdict.get("gap"))
    if v == "no gap":
        parts = []
        for condition, c in verdict.get("closed", {}).items():
            d = c.get("vs_reset_free")
            if d is not None:
                parts.append(f"{CONDITION_LABELS[condition]} {d:+.1f} vs reset-free")
        extra = f" ({'; '.join(parts)})" if parts else ""
        return f"{learner}: **no gap** — oracle − reset-free AUC {gap}{extra}"
    head = verdict["headline"]
    closed = verdict["closed"][head]
    others = [
        f"{CONDITION_LABELS[c]}: {_pct(e)}"
        for c, e in verdict["closed"].items()
        if c != head and e.get("mean") is not None
    ]
    extra = f"; {'; '.join(others)}" if others else ""
    return (
        f"{learner}: **{v}** — {CONDITION_LABELS[head]} closes {_pct(closed)} of the gap "
        f"(oracle − reset-free AUC {gap}){extra}"
    )


def write_report(out: Path, doc: dict[str, Any]) -> Path:
    """Write ``STUDY.md`` and the figures; returns the report's path."""
    from airsled.config import atomic_write_text

    draw_figures(out, doc)
    lines: list[str] = ["# Does the pseudo-episodic scheme generalise?", ""]
    if doc["quick"]:
        lines += [
            f"> **Quick run** (`--quick`): {len(doc['seeds'])} seeds and budgets far too small "
            "to learn in. It",
            "> checks the machinery; its numbers and verdicts mean nothing.",
            "",
        ]
    lines += [
        "The scheme of Haughn et al. (2022, §3.1) on other tasks and learners, at an equal "
        "budget of steps on each env (training and exploration together), against episodic "
        "training with oracle resets and naive reset-free training. Measures after EARL "
        "(Sharma et al. 2021); the rule and the measures are in docs/generalize.md.",
        "",
        f"- command: `{doc['command']}`",
        f"- seeds per cell: {len(doc['seeds'])} ({doc['seeds'][0]}–{doc['seeds'][-1]}); "
        f"runs: {doc['runs']}; executor: {doc['executor']}",
        f"- wall time {doc['wall_s'] / 60:.1f} min, CPU time {doc['cpu_s'] / 60:.1f} min "
        f"({doc['machine']}); written {doc['written']}, airsled {doc['version']}",
        "",
    ]
    if doc["diverged"]:
        lines += [
            f"**{len(doc['diverged'])} run(s) diverged** (non-finite returns or weights): "
            + ", ".join("/".join(k) for k in doc["diverged"]),
            "",
        ]
    lines += [
        "## Verdicts",
        "",
        "By the rule fixed before the runs (docs/generalize.md): the gap is the oracle's "
        "deployed-policy AUC minus reset-free training's; the scheme's share of it is "
        "(AUC(scheme) − AUC(reset-free)) / gap, 95 % bootstrap CI over seeds; **closes most** "
        "when the CI's lower end is ≥ 50 %, **closes part** when it is > 0, **none shown** "
        "when the CI holds 0, **widens** when it lies below 0; **no gap** when the gap's own "
        "CI reaches 0 or below; **not learned** when even the oracle's deployed return is "
        "not shown to rise over the budget.",
        "",
    ]
    envs = doc["summary"]["envs"]
    for env_id, why in doc.get("skipped_tasks", {}).items():
        reasons = "; ".join(f"{k}: {v}" for k, v in why.items())
        lines.append(f"- **{env_id}**: not run, no learner of it is installed ({reasons})")
    for env_id, learners in envs.items():
        lines.append(f"- **{env_id}**")
        for learner, ldoc in learners.items():
            lines.append(f"  - {verdict_line(env_id, learner, ldoc['verdict'])}")
    lines += ["", "![share of the gap closed](figures/gap.png)", ""]
    tasks = {t["env_id"]: t for t in doc["tasks"]}
    for env_id, learners in envs.items():
        t = tasks.get(env_id, {})
        lines += [f"## {env_id}", ""]
        if t:
            lines += [
                f"{t['note']}. Training episodes of {t['train_steps']} steps, exploration "
                f"episodes of {t['explore_steps']}; budget {t['budget']:,} steps per run; the "
                f"deployed policy evaluated every {t['eval_every']:,} steps on "
                f"{t['eval_episodes']} episode(s) from the standard starts"
                + (f"; safety override: {t['safety']}" if t["safety"] else "")
                + ".",
                "",
            ]
            for name, why in t.get("skipped", {}).items():
                lines.append(f"- not run: {name} ({why})")
            if t.get("skipped"):
                lines.append("")
        lines += [f"![{env_id}](figures/{_slug(env_id)}.png)", ""]
        for learner, ldoc in learners.items():
            lines += [
                f"### {learner}",
                "",
                "| condition | " + " | ".join(label for _, label in MEASURES) + " |",
                "|---|" + "---|" * len(MEASURES),
            ]
            for condition in CONDITIONS:
                cell = ldoc["cells"].get(condition)
                if cell is None:
                    continue
                cells = []
                for key, _ in MEASURES:
                    digits = 3 if key == "continuing_avg_reward" else 1
                    cells.append(_fmt(cell[key], digits))
                lines.append(f"| {CONDITION_LABELS[condition]} | " + " | ".join(cells) + " |")
            lines += ["", verdict_line(env_id, learner, ldoc["verdict"]), ""]
    lines += [
        "## Reading the tables",
        "",
        "- *deployed AUC*: the mean return of the greedy policy over the evaluation curve "
        "(trapezoid area over the steps, divided by the budget), from the env's standard "
        "start distribution on a separate evaluation instance;",
        "- *deployed, final*: the same at the end of the budget;",
        "- *continuing avg. reward*: the reward per step over every step the system took, "
        "exploration included;",
        "- *in-place test return*: the paper's test episodes (every second training episode, "
        "paper §3.3), from wherever the system stood, mean of each run's last quarter;",
        "- *interventions*: real resets after the set-up (every episode for oracle resets; "
        "terminal states otherwise).",
        "",
        "Every cell: mean over seeds [95 % bootstrap CI]. Raw runs: `runs.jsonl`; tables: "
        "`tables/cells.csv`, `tables/verdicts.csv`.",
        "",
    ]
    path = out / "STUDY.md"
    atomic_write_text(path, "\n".join(lines))
    return path
