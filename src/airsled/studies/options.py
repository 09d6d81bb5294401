"""The command-line grammar the study commands share, imported before anything heavy.

``--set KEY=VALUE`` takes a dotted key (``rig.track_ends=bounce``) and a TOML value.
"""

from __future__ import annotations

import tomllib
from typing import Any

__all__ = ["parse_value"]


def parse_value(text: str) -> Any:
    """A --set value: a TOML scalar (true, 0.5, 4, "x") or else the bare string."""
    try:
        return tomllib.loads(f"v = {text}")["v"]
    except tomllib.TOMLDecodeError:
        return text
