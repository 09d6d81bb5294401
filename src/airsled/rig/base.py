"""The rig interface: what the scheme needs from any air-sled rig, simulated or physical.

The scheme never sees bytes, voltages or model internals (SenseAct's split): a rig turns an
action index into a measured state one control period later. :class:`SimulatedRig` and the
serial rig of :mod:`airsled.hardware` both implement it, so one scheme serves both.
"""

from __future__ import annotations

from typing import Protocol, runtime_checkable

from airsled.params import RigProfile


class RigError(RuntimeError):
    """The rig cannot go on (disconnect, device reset, too many missing readings)."""


@runtime_checkable
class Rig(Protocol):
    """An air-sled rig seen from the learner.

    ``observe`` returns the measured state (x in m, v in m/s) now; ``step`` applies ``action``
    (an index into ``profile.motor_values``) for one period ``profile.dt`` and returns the
    measured state at its end; ``safe`` sets the motor to its safe value (0) at once;
    ``close`` releases the rig. ``place`` moves the sled to a state: only a simulated rig can.
    """

    profile: RigProfile

    def observe(self) -> tuple[float, float]: ...

    def step(self, action: int) -> tuple[float, float]: ...

    def place(self, x: float, v: float = 0.0) -> None: ...

    def safe(self) -> None: ...

    def close(self) -> None: ...
