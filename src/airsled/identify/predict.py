"""k-step-ahead prediction on held-out episodes: how well a profile forecasts the rig.

For a prediction made at step t of an episode, the sled's state is estimated from the
``HISTORY`` measurements before t alone (the profile's model fitted to them, its values held),
then the model is run forward under the logged actions and compared with the measurements of
the next ``k`` steps. The error of each horizon is the RMS over every prediction made, every
``STRIDE`` steps of every held-out episode.

:func:`cross_validate` holds each fold of episodes out in turn, identifies a profile from the
others (:func:`~airsled.identify.estimate.identify_profile` without the bootstrap) and scores it
on the held-out fold, beside the default profile (and the base profile when it differs).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from airsled.identify.data import Episode, IdentifyError, Structure, Windows, lead_steps
from airsled.identify.fit import Problem, physics_of
from airsled.identify.model import simulate
from airsled.params import RigProfile

__all__ = ["HORIZONS", "Prediction", "cross_validate", "prediction_errors"]

#: horizons reported, in steps (0.05 s to 1 s at 20 Hz)
HORIZONS = (1, 2, 5, 10, 20)
#: measurements the state estimate at a prediction's start is fitted to (1 s)
HISTORY = 20
#: steps between two predictions in an episode
STRIDE = 5


@dataclass
class Prediction:
    """RMS error (m) of the measured position ``k`` steps ahead, per horizon in ``horizons``."""

    horizons: tuple[int, ...]
    rmse: np.ndarray
    count: int

    def to_dict(self) -> dict[str, Any]:
        return {
            "horizons_steps": list(self.horizons),
            "rmse_mm": [float(1e3 * r) for r in self.rmse],
            "predictions": self.count,
        }


def prediction_errors(
    episodes: list[Episode],
    profile: RigProfile,
    horizons: tuple[int, ...] = HORIZONS,
    history: int = HISTORY,
    stride: int = STRIDE,
) -> Prediction:
    """The k-step-ahead errors of ``profile`` (its model, its values) on ``episodes``."""
    s = Structure.from_profile(profile)
    lead = lead_steps(s)
    k_max = max(horizons)
    ep_idx, starts = [], []
    for e, ep in enumerate(episodes):
        n = len(ep)
        for t0 in range(1, n - lead - history - k_max + 1, stride):
            ep_idx.append(e)
            starts.append(t0)
    if not starts:
        raise IdentifyError(
            f"the held-out episodes are too short to predict {k_max} steps ahead "
            f"(at least {1 + lead + history + k_max} steps each)"
        )
    n_w = len(starts)
    total = lead + history + k_max
    actions = np.empty((n_w, total + 1), dtype=np.int64)
    measured = np.empty((n_w, history + k_max))
    speed = np.empty((n_w, history))
    first = np.empty(n_w)
    for i, (e, t0) in enumerate(zip(ep_idx, starts, strict=True)):
        ep = episodes[e]
        actions[i] = ep.action[t0 - 1 : t0 + total]
        measured[i] = ep.x_next[t0 + lead : t0 + total]
        speed[i] = np.abs(np.gradient(ep.x_next[t0 + lead : t0 + lead + history]))
        first[i] = ep.x[t0]
    hist = Windows(
        episode=np.asarray(ep_idx),
        start=np.asarray(starts),
        actions=actions[:, : lead + history + 1],
        measured=measured[:, :history],
        speed=speed,
        first=first,
        next=np.full(n_w, -1),
        n_episodes=len(episodes),
    )
    phys = physics_of(profile)
    prob = Problem(hist, s, profile, [], lead)
    x0, v0 = prob.grid_starts(phys)
    result = prob.solve(np.r_[x0, v0], phys)
    _, x0, v0 = prob.split(result.x)
    seen, _, _ = simulate(phys, s, profile.kernel_params(), x0, v0, actions, lead)
    err = measured[:, history:] - seen[:, history:]
    rmse = np.array([np.sqrt(np.mean(err[:, k - 1] ** 2)) for k in horizons])
    return Prediction(tuple(horizons), rmse, n_w)


def cross_validate(
    episodes: list[Episode],
    base: RigProfile,
    folds: int = 5,
    *,
    fix: tuple[str, ...] = (),
    latency: int | None = None,
    short_data: str = "hold",
) -> dict[str, Any]:
    """Fit on all but one fold of episodes, predict the fold; for each profile, the errors over
    every fold's predictions (RMS). Returns {"identified": Prediction, "default": ..., "base":
    ... (when the base is not the default), "folds": n}."""
    from airsled.identify.estimate import identify_profile

    n = len(episodes)
    if n < 2:
        raise IdentifyError("a held-out prediction needs at least 2 episodes (one to fit on)")
    folds = min(folds, n)
    default = RigProfile(model=base.model)
    scored: dict[str, list[tuple[np.ndarray, int]]] = {"identified": [], "default": []}
    if base != default:
        scored["base"] = []
    for f in range(folds):
        held = [ep for i, ep in enumerate(episodes) if i % folds == f]
        train = [ep for i, ep in enumerate(episodes) if i % folds != f]
        fitted = identify_profile(
            _columns(train), base, fix=fix, latency=latency, n_boot=0, short_data=short_data
        ).profile
        for name, profile in (("identified", fitted), ("default", default), ("base", base)):
            if name in scored:
                p = prediction_errors(held, profile)
                scored[name].append((p.rmse, p.count))
    out: dict[str, Any] = {"folds": folds}
    for name, parts in scored.items():
        count = sum(c for _, c in parts)
        mse = sum(r**2 * c for r, c in parts) / count
        out[name] = Prediction(HORIZONS, np.sqrt(mse), count)
    return out


def _columns(episodes: list[Episode]) -> dict[str, np.ndarray]:
    """Episodes back as transition columns (for a fit on a subset)."""
    cols: dict[str, list[np.ndarray]] = {
        k: [] for k in ("algo", "episode", "step", "action", "x", "x_next")
    }
    for ep in episodes:
        n = len(ep)
        cols["algo"].append(np.full(n, ep.run))
        cols["episode"].append(np.full(n, ep.episode))
        cols["step"].append(np.arange(n))
        cols["action"].append(ep.action)
        cols["x"].append(ep.x)
        cols["x_next"].append(ep.x_next)
    return {k: np.concatenate(v) for k, v in cols.items()}
