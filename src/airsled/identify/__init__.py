"""Identify a rig's model from its own step logs (``airsled identify``; docs/identify.md).

* :mod:`~airsled.identify.data`: the logs cut into windows; the sensor chain's delay.
* :mod:`~airsled.identify.model`: the rig kernels' physics over many windows, with derivatives.
* :mod:`~airsled.identify.fit`: the multiple-shooting least-squares fit.
* :mod:`~airsled.identify.uncertainty`: standard errors and the bootstrap over episodes.
* :mod:`~airsled.identify.noise`: the sensor noise, matched through the model's sensor chain.
* :mod:`~airsled.identify.estimate`: :func:`identify_profile`, the Python entry point.
* :mod:`~airsled.identify.predict`: k-step-ahead prediction on held-out episodes.
* :mod:`~airsled.identify.report`, :mod:`~airsled.identify.command`: the command and its figures.
"""

from typing import Any

# Imported on first use (numpy, scipy, numba): ``airsled identify --help`` imports this package.
_WHERE = {
    "Estimate": "estimate",
    "IdentifiedProfile": "estimate",
    "IdentifyError": "data",
    "identify_profile": "estimate",
    "prediction_errors": "predict",
    "cross_validate": "predict",
}
__all__ = sorted(_WHERE)


def __getattr__(name: str) -> Any:
    if name in _WHERE:
        import importlib

        return getattr(importlib.import_module(f"airsled.identify.{_WHERE[name]}"), name)
    raise AttributeError(f"module 'airsled.identify' has no attribute {name!r}")
