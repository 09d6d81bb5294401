"""Fit the rig's dynamics to its step logs: multiple shooting by nonlinear least squares.

The unknowns are the physical values of :class:`~airsled.identify.model.Physics` and, for every
window of 20 steps, the sled's state (x, v) at its start. The residuals are

* each measured position minus the model's prediction of it through the sensor chain's mean
  delay, divided by the measurement's expected spread (:func:`~airsled.identify.data.
  measurement_sigma`), and
* for consecutive windows of an episode, the first window's predicted end state minus the next
  window's start state, divided by what the thrust and wire noise can move the sled in a window.

This is multiple shooting (Bock 1983, "Recent advances in parameter identification techniques
for ODE"): each window's own start state keeps a wrong guess from one bounce off an end from
spoiling the whole episode, and the ties between windows use every step's information the way a
single long simulation would. The sum is minimised by ``scipy.optimize.least_squares`` (trust
region reflective, the Jacobian by finite differences over its sparsity pattern), with a soft-L1
loss so that a window the model cannot follow (a hard knock at an end) does not pull the fit.
The start states are first chosen per window from a grid, and re-chosen where the fit has left a
window in a worse basin than the grid finds.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np
import scipy.optimize
import scipy.sparse

from airsled.identify.data import IdentifyError, Structure, Windows, measurement_sigma
from airsled.identify.model import BOUNCE, GLOBALS, STOP, Physics, simulate
from airsled.params import RigProfile

__all__ = ["DynamicsFit", "fit_dynamics", "fitted_names", "BOUNDS"]

#: the soft-L1 loss's scale, in units of a measurement's expected spread
LOSS_SCALE = 3.0
#: the physical range each value may take during the fit (a value at an edge has not converged)
BOUNDS: dict[str, tuple[float, float]] = {
    "thrust_a_max": (0.01, 50.0),
    "thrust_tau": (0.5, 1e4),
    "gravity": (1e-3, 20.0),
    "wire_accel": (0.0, 20.0),
    "wire_zone": (0.005, math.inf),  # at most half the track: set by the structure
    "restitution": (0.01, 1.0),
}
#: rounds of re-choosing window start states from the grid
REGRID_ROUNDS = 3
#: a tie whose cost (in squared spreads, after the robust loss) passes this is broken: the
#: window's start state sits in another basin than its predecessor's end
BROKEN_TIE = 25.0


def fitted_names(structure: Structure) -> list[str]:
    """The continuous values the logs can tell apart on this model and end rule."""
    names = ["thrust_a_max", "thrust_tau", "gravity"]
    if structure.realistic:
        names += ["wire_accel", "wire_zone"]
    if structure.track_ends == BOUNCE:
        names.append("restitution")
    return names


def physics_of(profile: RigProfile) -> Physics:
    """The profile's values of the fitted quantities."""
    return Physics(
        thrust_a_max=profile.thrust_a_max,
        thrust_tau=profile.thrust_tau,
        gravity=profile.gravity,
        wire_accel=profile.wire_accel if profile.model == "realistic" else 0.0,
        wire_zone=profile.wire_zone,
        restitution=(
            profile.rig_restitution if profile.model == "realistic" else profile.restitution
        ),
        latency=profile.latency_steps if profile.model == "realistic" else 0,
    )


@dataclass
class DynamicsFit:
    """The result of one least-squares fit at one latency."""

    physics: Physics
    free: list[str]
    x0: np.ndarray
    v0: np.ndarray
    cost: float  # the minimised sum (robust loss), half the sum of squared pseudo-residuals
    residuals: np.ndarray  # pseudo-residuals (W*K measurement rows, then 2 per tie)
    raw: np.ndarray  # (W, K) measured minus predicted position (m)
    jac: scipy.sparse.csr_matrix
    row_episode: np.ndarray  # the episode of each residual row
    nfev: int
    n_links: int

    @property
    def n_globals(self) -> int:
        return len(self.free)

    def episode_costs(self, n_episodes: int) -> np.ndarray:
        return 0.5 * np.bincount(self.row_episode, self.residuals**2, minlength=n_episodes)


class Problem:
    """One least-squares problem: the windows, the structure, which values are free."""

    def __init__(
        self,
        windows: Windows,
        structure: Structure,
        profile: RigProfile,
        free: list[str],
        lead: int,
    ) -> None:
        self.w = windows
        self.s = structure
        self.free = list(free)
        self.lead = lead
        self.kp = profile.kernel_params()
        self.actions = np.ascontiguousarray(windows.actions, dtype=np.int64)
        self.weight = 1.0 / measurement_sigma(profile, structure, windows)
        self.links = np.flatnonzero(windows.next >= 0)
        self.sigma_x, self.sigma_v = _tie_sigmas(profile, structure, windows)
        self.bounds = {n: BOUNDS[n] for n in self.free}
        if "wire_zone" in self.bounds:
            self.bounds["wire_zone"] = (BOUNDS["wire_zone"][0], structure.track_length / 2)
        self._rows, self._cols, self._shape = self._structure()
        n_w = windows.n
        k = windows.measured.shape[1]
        self.row_episode = np.r_[
            np.repeat(windows.episode, k), np.repeat(windows.episode[self.links], 2)
        ]
        del n_w

    # ------------------------------------------------------------------ vector <-> values
    def physics(self, vec: np.ndarray, base: Physics) -> Physics:
        return replace(base, **{n: float(vec[i]) for i, n in enumerate(self.free)})

    def split(self, vec: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        g = len(self.free)
        n = self.w.n
        return vec[:g], vec[g : g + n], vec[g + n :]

    # ------------------------------------------------------------------ residuals
    def predict(self, phys: Physics, x0: np.ndarray, v0: np.ndarray):
        return simulate(phys, self.s, self.kp, x0, v0, self.actions, self.lead)

    def residuals(self, vec: np.ndarray, base: Physics) -> np.ndarray:
        g, x0, v0 = self.split(vec)
        phys = self.physics(vec, base)
        seen, x_end, v_end = self.predict(phys, x0, v0)
        r_meas = ((self.w.measured - seen) * self.weight).ravel()
        i = self.links
        nxt = self.w.next[i]
        r_tie = np.empty(2 * len(i))
        r_tie[0::2] = (x_end[i] - x0[nxt]) / self.sigma_x[i]
        r_tie[1::2] = (v_end[i] - v0[nxt]) / self.sigma_v[i]
        return _soft(np.r_[r_meas, r_tie])

    def _structure(self) -> tuple[np.ndarray, np.ndarray, tuple[int, int]]:
        """Rows and columns of the Jacobian's non-zeros, in the order :meth:`jacobian` fills
        them: each measurement depends on the free values and its window's start state; each
        tie on those, its window's start state and the next window's start x (or v)."""
        g = len(self.free)
        n = self.w.n
        k = self.w.measured.shape[1]
        win = np.repeat(np.arange(n), k)
        meas_rows = np.repeat(np.arange(n * k), g + 2)
        meas_cols = np.concatenate(
            [np.broadcast_to(np.arange(g), (n * k, g)), (g + win)[:, None], (g + n + win)[:, None]],
            axis=1,
        ).ravel()
        i = self.links
        nxt = self.w.next[i]
        c = len(i)
        tie_rows = np.repeat(n * k + np.arange(2 * c), g + 3)
        own = np.broadcast_to(np.arange(g), (c, g))
        x_cols = np.concatenate(
            [own, (g + i)[:, None], (g + n + i)[:, None], (g + nxt)[:, None]], 1
        )
        v_cols = np.concatenate(
            [own, (g + i)[:, None], (g + n + i)[:, None], (g + n + nxt)[:, None]], 1
        )
        tie_cols = np.stack([x_cols, v_cols], axis=1).ravel()
        shape = (n * k + 2 * c, g + 2 * n)
        return np.r_[meas_rows, tie_rows], np.r_[meas_cols, tie_cols], shape

    def jacobian(self, vec: np.ndarray, base: Physics) -> scipy.sparse.csr_matrix:
        """The Jacobian of :meth:`residuals`, from the model's forward sensitivities."""
        _, x0, v0 = self.split(vec)
        phys = self.physics(vec, base)
        seen, x_end, v_end, dseen, dx_end, dv_end = simulate(
            phys, self.s, self.kp, x0, v0, self.actions, self.lead, derivatives=True
        )
        cols = [GLOBALS.index(n) for n in self.free] + [6, 7]
        raw_meas = (self.w.measured - seen) * self.weight
        d_meas = -dseen[:, :, cols] * self.weight[:, :, None]  # (W, K, g + 2)
        i = self.links
        nxt = self.w.next[i]
        sx = self.sigma_x[i][:, None]
        sv = self.sigma_v[i][:, None]
        raw_tie = np.empty(2 * len(i))
        raw_tie[0::2] = (x_end[i] - x0[nxt]) / self.sigma_x[i]
        raw_tie[1::2] = (v_end[i] - v0[nxt]) / self.sigma_v[i]
        d_x = np.concatenate([dx_end[i][:, cols] / sx, -1.0 / sx], axis=1)
        d_v = np.concatenate([dv_end[i][:, cols] / sv, -1.0 / sv], axis=1)
        scale = _soft_slope(np.r_[raw_meas.ravel(), raw_tie])
        n_meas = raw_meas.size
        vals = np.r_[
            (d_meas.reshape(n_meas, len(cols)) * scale[:n_meas, None]).ravel(),
            (
                np.stack([d_x, d_v], axis=1).reshape(2 * len(i), len(cols) + 1)
                * scale[n_meas:, None]
            ).ravel(),
        ]
        return scipy.sparse.csr_matrix((vals, (self._rows, self._cols)), shape=self._shape)

    # ------------------------------------------------------------------ start states
    def local_costs(
        self,
        phys: Physics,
        x0: np.ndarray,
        v0: np.ndarray,
        now_x0: np.ndarray,
        now_v0: np.ndarray,
    ) -> np.ndarray:
        """Each window's share of the cost if it started at (``x0``, ``v0``) while its
        neighbours keep their current starts (``now_x0``, ``now_v0``): its measurements, the
        tie from the window before it and the tie to the one after."""
        seen, x_end, v_end = self.predict(phys, x0, v0)
        cost = (_soft((self.w.measured - seen) * self.weight) ** 2).sum(axis=1)
        _, prev_x, prev_v = self.predict(phys, now_x0, now_v0)
        nxt = self.w.next
        out = nxt >= 0
        cost[out] += (
            _soft((x_end[out] - now_x0[nxt[out]]) / self.sigma_x[out]) ** 2
            + _soft((v_end[out] - now_v0[nxt[out]]) / self.sigma_v[out]) ** 2
        )
        w = nxt[out]  # windows with a window before them, and those before
        before = np.flatnonzero(out)
        cost[w] += (
            _soft((prev_x[before] - x0[w]) / self.sigma_x[before]) ** 2
            + _soft((prev_v[before] - v0[w]) / self.sigma_v[before]) ** 2
        )
        return cost

    def tie_in_costs(self, phys: Physics, x0: np.ndarray, v0: np.ndarray) -> np.ndarray:
        """Each window's cost of the tie from the window before it (0 for an episode's first)."""
        _, x_end, v_end = self.predict(phys, x0, v0)
        cost = np.zeros(self.w.n)
        out = np.flatnonzero(self.w.next >= 0)
        w = self.w.next[out]
        cost[w] = (
            _soft((x_end[out] - x0[w]) / self.sigma_x[out]) ** 2
            + _soft((v_end[out] - v0[w]) / self.sigma_v[out]) ** 2
        )
        return cost

    def chained_starts(
        self, phys: Physics, x0: np.ndarray, v0: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        """Each window started where the window before it ends (its own start where it is an
        episode's first): the candidate that honours the tie, when a window's own data are
        also fitted by a state on the wrong side of a bounce."""
        _, x_end, v_end = self.predict(phys, x0, v0)
        cx, cv = x0.copy(), v0.copy()
        out = self.w.next >= 0
        cx[self.w.next[out]] = np.clip(x_end[out], 0.0, self.s.track_length)
        cv[self.w.next[out]] = v_end[out]
        return cx, cv

    def grid_starts(
        self, phys: Physics, n_speed: int = 41, offsets: tuple[float, ...] = (-2, -1, 0, 1, 2)
    ) -> tuple[np.ndarray, np.ndarray]:
        """For each window, the best start state of a grid: speeds over ±speed_limit, positions
        the measured one moved back by the speed and shifted by ``offsets`` cm."""
        s = self.s
        speeds = np.linspace(-s.speed_limit, s.speed_limit, n_speed)
        off = 0.01 * np.repeat(np.asarray(offsets, dtype=float), n_speed)
        v = np.tile(speeds, len(offsets))
        c = len(v)
        x0 = (self.w.first[:, None] - v[None, :] * max(s.dt - s.delay, 0.0) + off).ravel()
        x0 = np.clip(x0, 0.0, s.track_length)
        v0 = np.tile(v, self.w.n)
        seen, _, _ = simulate(
            phys, s, self.kp, x0, v0, np.repeat(self.actions, c, axis=0), self.lead
        )
        meas = np.repeat(self.w.measured, c, axis=0)
        wgt = np.repeat(self.weight, c, axis=0)
        cost = (_soft((meas - seen) * wgt) ** 2).sum(axis=1).reshape(self.w.n, c)
        best = cost.argmin(axis=1)
        rows = np.arange(self.w.n)
        return x0.reshape(self.w.n, c)[rows, best], v0.reshape(self.w.n, c)[rows, best]

    # ------------------------------------------------------------------ solve
    def solve(self, start: np.ndarray, base: Physics, tol: float = 1e-8):
        g = len(self.free)
        n = self.w.n
        s = self.s
        # a window starts on the track (a start beyond an end, moving into it, is the mirror
        # image of one inside that the end rule turns into the same measurements, and would
        # break the tie to the previous window) and, where the end rule limits the speed, at
        # most at that speed
        v_max = s.speed_limit if s.track_ends != STOP else 2.0 * s.speed_limit
        lo = np.r_[[self.bounds[k][0] for k in self.free], np.zeros(n), np.full(n, -v_max)]
        hi = np.r_[
            [self.bounds[k][1] for k in self.free],
            np.full(n, s.track_length),
            np.full(n, v_max),
        ]
        start = np.clip(start, lo, hi)
        del g
        return scipy.optimize.least_squares(
            self.residuals,
            start,
            jac=self.jacobian,
            bounds=(lo, hi),
            x_scale="jac",
            method="trf",
            args=(base,),
            ftol=tol,
            xtol=tol,
            gtol=tol,
        )


def _soft(r: np.ndarray) -> np.ndarray:
    """Pseudo-residuals whose squares are the soft-L1 loss of ``r`` (scale :data:`LOSS_SCALE`),
    2 c^2 (sqrt(1 + (r/c)^2) - 1): r for small r, growing as sqrt(|r|) for large ones. Least
    squares on them is the robust fit, and their Jacobian is the one the bootstrap's
    Gauss-Newton step needs. (Written as r sqrt(2 / (1 + q)), q = sqrt(1 + (r/c)^2), which
    does not lose small residuals to rounding.)"""
    q = np.sqrt(1.0 + (r / LOSS_SCALE) ** 2)
    return r * np.sqrt(2.0 / (1.0 + q))


def _soft_slope(r: np.ndarray) -> np.ndarray:
    """d _soft(r) / dr."""
    c2 = LOSS_SCALE**2
    q = np.sqrt(1.0 + r**2 / c2)
    return np.sqrt(2.0 / (1.0 + q)) * (1.0 - r**2 / (2.0 * c2 * q * (1.0 + q)))


def _tie_sigmas(
    profile: RigProfile, structure: Structure, windows: Windows
) -> tuple[np.ndarray, np.ndarray]:
    """What the noise can move the sled from the model's path over one window: (x, v) spreads.

    The thrust noise of one step (the mean of ``dt * thrust_sample_rate`` raw samples) and the
    wires' variance where the window's measured positions lie in an end zone, with a floor of
    1 mm/s^2 for what the model leaves out; integrated over the window's K steps as a random
    walk of the velocity (sigma_v = sigma_a dt sqrt(K), sigma_x = sigma_a dt^2 K^1.5 / sqrt(3)).
    """
    dt = structure.dt
    k = windows.measured.shape[1]
    n_samples = max(1, round(dt * profile.thrust_sample_rate))
    thrust_std = 0.0 if profile.thrust_noise == "none" else profile.thrust_noise_std
    sa2 = (thrust_std / profile.mass) ** 2 / n_samples
    if structure.realistic:
        zone = profile.wire_zone
        x = windows.measured
        depth = np.where(
            x < zone,
            (zone - x) / zone,
            np.where(
                x > structure.track_length - zone, (x - structure.track_length + zone) / zone, 0
            ),
        )
        sa2 = sa2 + profile.wire_accel_std**2 * (np.clip(depth, 0, 1) ** 2).mean(axis=1)
    sa = np.sqrt(sa2 + 1e-3**2) * np.ones(windows.n)
    return sa * dt * dt * k**1.5 / math.sqrt(3.0), sa * dt * math.sqrt(k)


def fit_dynamics(
    windows: Windows,
    structure: Structure,
    profile: RigProfile,
    start: Physics,
    free: list[str],
    lead: int,
    states: tuple[np.ndarray, np.ndarray] | None = None,
) -> DynamicsFit:
    """Least-squares fit of the ``free`` values (the others held at ``start``) at
    ``start.latency``. ``states``: the windows' start states to begin from (a fit of the same
    episodes already made them); without, a grid search chooses them, and chooses again where
    the fit leaves a window worse than the grid. Raises :class:`IdentifyError` when the solver
    does not converge."""
    if windows.n == 0:
        raise IdentifyError("the step log has no episode long enough to fit (at least 23 steps)")
    prob = Problem(windows, structure, profile, free, lead)
    x0, v0 = prob.grid_starts(start) if states is None else states
    vec = np.r_[[getattr(start, n) for n in free], x0, v0]
    result = prob.solve(vec, start)
    nfev = result.nfev
    for _ in range(REGRID_ROUNDS if states is None else 0):
        if result.status <= 0:
            break
        phys = prob.physics(result.x, start)
        _, x_now, v_now = prob.split(result.x)
        best_x, best_v = x_now.copy(), v_now.copy()
        best = prob.local_costs(phys, x_now, v_now, x_now, v_now)
        gx, gv = prob.grid_starts(phys, n_speed=81, offsets=(-2, -1, -0.5, 0, 0.5, 1, 2))
        cost = prob.local_costs(phys, gx, gv, x_now, v_now)
        take = cost < best - 1e-6 * np.maximum(best, 1.0)
        best_x = np.where(take, gx, best_x)
        best_v = np.where(take, gv, best_v)
        # a window whose start breaks the tie from the one before (its own measurements fitted
        # from the mirror image of a bounce, say) starts where that one ends: its measurements
        # then fit worse at first, which the solve that follows puts right
        cx, cv = prob.chained_starts(phys, x_now, v_now)
        broken = prob.tie_in_costs(phys, x_now, v_now) > BROKEN_TIE
        best_x = np.where(broken, cx, best_x)
        best_v = np.where(broken, cv, best_v)
        if np.array_equal(best_x, x_now) and np.array_equal(best_v, v_now):
            break
        trial = np.r_[result.x[: len(free)], best_x, best_v]
        again = prob.solve(trial, start)
        nfev += again.nfev
        if again.status <= 0 or again.cost >= result.cost:
            break
        result = again
    if result.status <= 0 or not np.isfinite(result.x).all() or not math.isfinite(result.cost):
        raise IdentifyError(
            f"the fit did not converge ({result.message.rstrip('.')}); the logs may hold too "
            "little motion, or the base profile's sensor curve may not be this rig's"
        )
    phys = prob.physics(result.x, start)
    _, x0, v0 = prob.split(result.x)
    seen, _, _ = prob.predict(phys, x0, v0)
    return DynamicsFit(
        physics=phys,
        free=list(free),
        x0=x0.copy(),
        v0=v0.copy(),
        cost=float(result.cost),
        residuals=result.fun.copy(),
        raw=windows.measured - seen,
        jac=scipy.sparse.csr_matrix(result.jac),
        row_episode=prob.row_episode,
        nfev=nfev,
        n_links=len(prob.links),
    )


def at_bound(fit: DynamicsFit, structure: Structure) -> list[str]:
    """The free values that ended on an edge of their allowed range (a fit gone astray)."""
    out = []
    for name in fit.free:
        lo, hi = BOUNDS[name]
        if name == "wire_zone":
            hi = structure.track_length / 2
        if name == "restitution" or name == "wire_accel":
            continue  # e = 1 (elastic) and no wires are physical values, not a failure
        value = getattr(fit.physics, name)
        if value <= lo * (1 + 1e-6) + 1e-12 or value >= hi * (1 - 1e-6):
            out.append(name)
    return out
