"""The physical rigs that ``airsled train --rig KIND:ADDRESS`` can open, one line each.

A new rig is one file with a class that meets :class:`airsled.rig.Rig` (observe, step, place,
safe, close, and ``profile``) and a factory ``open_rig(spec, profile) -> Rig`` that takes the
whole ``KIND:ADDRESS`` text, plus one line here; docs/extending.md walks through it. Reading
this table imports nothing: a factory is imported when its rig is opened.
"""

from __future__ import annotations

import importlib
from typing import Any

__all__ = ["RIGS", "open_rig"]

#: KIND -> "module:factory"
RIGS: dict[str, str] = {
    "serial": "airsled.hardware.serial_rig:open_rig",  # the Arduino Nano rig (docs/protocol.md)
}


def open_rig(spec: str, profile: Any) -> Any:
    """Open the rig ``spec`` (``KIND:ADDRESS``) names with ``profile``."""
    kind = spec.split(":", 1)[0]
    module, _, attribute = RIGS[kind].partition(":")
    return getattr(importlib.import_module(module), attribute)(spec, profile)
