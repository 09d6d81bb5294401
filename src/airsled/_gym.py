"""Registering ``airsled/AirSled-v0`` with Gymnasium without importing Gymnasium early.

Gymnasium 1.x reads no plugin entry points, so the package registers its environment itself.
Importing Gymnasium (and numpy) costs a few tenths of a second, which the command line must not
pay for ``--help``; so ``import airsled`` registers at once only when Gymnasium is already
imported, and otherwise installs a one-shot import hook that registers right after Gymnasium
finishes importing. Either order works::

    import gymnasium as gym
    import airsled
    env = gym.make("airsled/AirSled-v0")
"""

from __future__ import annotations

import sys
import threading
from types import ModuleType
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:  # importlib.abc costs milliseconds of start-up; the hooks are duck-typed
    import importlib.machinery

__all__ = ["ENV_ID", "MAX_EPISODE_STEPS", "register_envs", "register_when_gymnasium_loads"]

ENV_ID = "airsled/AirSled-v0"
# A training episode of the paper is 400 steps (20 s at 20 Hz, paper §3.1 / SPEC §3).
MAX_EPISODE_STEPS = 400


def register_envs() -> None:
    """Register ``airsled/AirSled-v0`` with Gymnasium; calling it again does nothing."""
    import gymnasium

    if ENV_ID in gymnasium.registry:
        return
    gymnasium.register(
        id=ENV_ID,
        entry_point="airsled.env:AirSledEnv",
        max_episode_steps=MAX_EPISODE_STEPS,
    )


class _Loader:
    """Runs Gymnasium's own loader, then registers the environment (an importlib Loader)."""

    def __init__(self, inner: Any) -> None:
        self.inner = inner

    def create_module(self, spec: importlib.machinery.ModuleSpec) -> ModuleType | None:
        return self.inner.create_module(spec)

    def exec_module(self, module: ModuleType) -> None:
        self.inner.exec_module(module)
        register_envs()

    def __getattr__(self, name: str) -> Any:  # get_resource_reader, is_package, ...
        return getattr(self.inner, name)


class _Hook:
    """A meta-path finder that only wraps the loader of the top-level ``gymnasium`` package,
    once."""

    _lock = threading.Lock()

    def find_spec(
        self, fullname: str, path: Any = None, target: ModuleType | None = None
    ) -> importlib.machinery.ModuleSpec | None:
        if fullname != "gymnasium":
            return None
        with self._lock:
            if self in sys.meta_path:
                sys.meta_path.remove(self)
        for finder in sys.meta_path:
            find = getattr(finder, "find_spec", None)
            spec = find(fullname, path, target) if find is not None else None
            if spec is not None:
                if spec.loader is not None:
                    spec.loader = _Loader(spec.loader)
                return spec
        return None


def register_when_gymnasium_loads() -> None:
    """Register now if Gymnasium is imported, else as soon as it is (idempotent)."""
    if "gymnasium" in sys.modules:
        register_envs()
        return
    if not any(isinstance(f, _Hook) for f in sys.meta_path):
        sys.meta_path.insert(0, _Hook())
