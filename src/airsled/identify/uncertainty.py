"""How sure the fit is: standard errors and bootstrap intervals that resample episodes.

An episode's windows are tied to each other and to no other episode's, so the fit's normal
equations split into one block per episode once its windows' start states are eliminated (the
Schur complement): ``S_e`` (the information an episode gives about the physical values) and
``b_e`` (its share of the gradient, which sums to zero at the fit). From these:

* the model-based covariance ``s^2 (sum_e S_e)^-1``, trusting the residuals' assumed spreads;
* the cluster-robust (sandwich) covariance over episodes, which does not;
* a bootstrap that resamples episodes with replacement and takes one Gauss-Newton step from
  the full fit for each resample: ``theta_b = theta - (sum_e c_e S_e)^-1 sum_e c_e b_e`` with
  ``c_e`` the episode's count in the resample (the one-step bootstrap of Davidson & MacKinnon
  1999, "Bootstrap testing in nonlinear models"): thousands of resamples in milliseconds,
  exact where the model is linear in the values near the fit. (Refitting each resample would
  not do better here: the fit's cost has kinks where the sled meets an end, and a refit started
  at the full fit stays at its kink; the Gauss-Newton step sees the curvature instead.)

Ten episodes are few clusters: the interval reported is the bootstrap's 2.5-97.5 percentiles,
widened where needed to the estimate ± t(E - 1, 0.975) bootstrap standard errors (Student's t
with E - 1 degrees of freedom, the small-sample allowance for E resampled units).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from airsled.identify.data import Windows
from airsled.identify.fit import DynamicsFit

__all__ = [
    "EpisodeBlocks",
    "bootstrap",
    "episode_blocks",
    "interval",
    "resample_counts",
]


@dataclass
class EpisodeBlocks:
    """Per-episode information ``S`` (E, g, g) and gradient ``b`` (E, g) about the free values,
    the residual sum of squares and the degrees of freedom."""

    S: np.ndarray
    b: np.ndarray
    sum_squares: float
    dof: int

    @property
    def n_episodes(self) -> int:
        return len(self.S)

    def model_cov(self) -> np.ndarray:
        s2 = self.sum_squares / max(self.dof, 1)
        return s2 * _pinv(self.S.sum(axis=0))

    def robust_cov(self) -> np.ndarray:
        """The sandwich over episodes, with the small-sample factor E / (E - 1)."""
        e = self.n_episodes
        h_inv = _pinv(self.S.sum(axis=0))
        meat = np.einsum("ei,ej->ij", self.b, self.b) * (e / max(e - 1, 1))
        return h_inv @ meat @ h_inv

    def standard_errors(self) -> np.ndarray:
        """The larger of the model-based and (with three or more episodes) the robust standard
        error of each free value: an error the residuals' assumed spreads understate is not
        hidden, and a robust one from too few episodes is not trusted alone."""
        model = np.sqrt(np.clip(np.diag(self.model_cov()), 0, None))
        if self.n_episodes < 3:
            return model
        robust = np.sqrt(np.clip(np.diag(self.robust_cov()), 0, None))
        return np.maximum(model, robust)


def _pinv(a: np.ndarray) -> np.ndarray:
    return np.linalg.pinv(a, rcond=1e-12, hermitian=True)


def episode_blocks(fit: DynamicsFit, windows: Windows) -> EpisodeBlocks:
    """Eliminate each episode's window states from the fit's Gauss-Newton normal equations."""
    g = fit.n_globals
    n = windows.n
    jac = fit.jac
    r = fit.residuals
    e_count = windows.n_episodes
    S = np.zeros((e_count, g, g))
    b = np.zeros((e_count, g))
    for e in range(e_count):
        rows = np.flatnonzero(fit.row_episode == e)
        if len(rows) == 0:
            continue
        own = np.flatnonzero(windows.episode == e)
        cols = np.r_[np.arange(g), g + own, g + n + own]
        j = jac[rows][:, cols].toarray()
        a = j.T @ j
        grad = j.T @ r[rows]
        a_gg, a_gw, a_ww = a[:g, :g], a[:g, g:], a[g:, g:]
        ridge = 1e-12 * max(float(np.trace(a_ww)), 1.0)
        solve = np.linalg.solve(a_ww + ridge * np.eye(len(a_ww)), np.c_[a_gw.T, grad[g:]])
        S[e] = a_gg - a_gw @ solve[:, :g]
        b[e] = grad[:g] - a_gw @ solve[:, g]
    n_rows, n_cols = jac.shape
    return EpisodeBlocks(S, b, float(r @ r), n_rows - n_cols)


def bootstrap(values: np.ndarray, blocks: EpisodeBlocks, counts: np.ndarray) -> np.ndarray:
    """One-step bootstrap replicates of the free values: one row per resample of ``counts``
    (resamples, E) episode counts. A resample whose information is singular (it holds no
    episode that tells a value) gives NaN for that resample."""
    out = np.full((len(counts), len(values)), np.nan)
    for i, c in enumerate(counts):
        h = np.einsum("e,eij->ij", c, blocks.S)
        grad = c @ blocks.b
        try:
            step = np.linalg.solve(h, grad)
        except np.linalg.LinAlgError:
            continue
        if np.linalg.cond(h) > 1e12:
            continue
        out[i] = values - step
    return out


def resample_counts(n_episodes: int, n_boot: int, rng: np.random.Generator) -> np.ndarray:
    """(n_boot, E): how often each episode is drawn in each resample (with replacement)."""
    return rng.multinomial(n_episodes, np.full(n_episodes, 1.0 / n_episodes), size=n_boot)


def interval(value: float, replicates: np.ndarray, n_episodes: int) -> tuple[float, float, float]:
    """(low, high, standard error): the replicates' 2.5-97.5 percentiles, widened to
    ``value`` ± t(E - 1, 0.975) × their standard deviation where that is wider."""
    import scipy.stats

    ok = replicates[np.isfinite(replicates)]
    se = float(np.std(ok, ddof=1)) if len(ok) > 1 else float("inf")
    lo, hi = np.percentile(ok, [2.5, 97.5]) if len(ok) else (value, value)
    t = float(scipy.stats.t.ppf(0.975, max(n_episodes - 1, 1)))
    return float(min(lo, value - t * se)), float(max(hi, value + t * se)), se
