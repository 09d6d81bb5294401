"""Controllers planned on a rig model: the latency-aware DP, PID and LQR (docs/control.md).

``plan_controller(profile, kind)`` gives a :class:`Controller` acting on what the rig measures;
``control_test(controller, profile, seeds)`` runs the paper's control test (§5, Fig. 6) on it;
``realistic_ceiling()`` is the realistic model's ceiling. They load on first use (numba, scipy).
"""

from __future__ import annotations

from typing import Any

__all__ = ["Controller", "control_test", "plan_controller", "realistic_ceiling"]

_HOME = {
    "Controller": "airsled.control.controller",
    "control_test": "airsled.control.controller",
    "plan_controller": "airsled.control.planner",
    "realistic_ceiling": "airsled.control.planner",
}


def __getattr__(name: str) -> Any:
    if name in _HOME:
        import importlib

        return getattr(importlib.import_module(_HOME[name]), name)
    raise AttributeError(f"module 'airsled.control' has no attribute {name!r}")
