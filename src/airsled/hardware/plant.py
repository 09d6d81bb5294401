"""The rig model at an emulated device's pins: the kernels of :mod:`airsled.rig.kernels` composed
over one ADC sampling tick. Both emulated devices run it, the Python virtual rig
(:mod:`~airsled.hardware.virtual_nano`) once per tick and the firmware in simavr
(:mod:`~airsled.hardware.firmware_rig`) between the events of the harness: the project's one
rig model, nothing re-implemented.
"""

from __future__ import annotations

from airsled.jit import kernel
from airsled.rig import kernels

__all__ = ["rig_tick"]


@kernel
def rig_tick(state, p, motor, h, rng):
    """Advance the sled ``h`` seconds under ``motor``; return the ADC code sampled at the end.

    The kernels of :mod:`airsled.rig.kernels`, composed over one sampling tick: the propeller's
    noisy thrust over the tick and the wires' push, eq. 10-11 with the track's ends (the
    profile's ``track_ends``, speed limit included, at every tick), the IR sensor refreshing
    its output (with noise) every ``sensor_period`` at the sled's position of that instant,
    and the ADC converting the sensor's held output. Uses the slots X, V,
    SENSOR_V and SENSOR_PHASE of a kernels state vector.
    """
    x = state[kernels.X]
    v = state[kernels.V]
    a = kernels.thrust(p, motor, h, rng) - p.gravity + kernels.wire_accel(p, x, rng)
    to_refresh = p.sensor_period - state[kernels.SENSOR_PHASE]
    while to_refresh <= h + 1e-12:
        xs, vs = kernels.kinematics(x, v, a, to_refresh)
        xs, vs = kernels.track_ends(p, xs, vs)
        state[kernels.SENSOR_V] = (
            kernels.sensor_voltage(p, xs) + p.sensor_noise_std * rng.standard_normal()
        )
        to_refresh += p.sensor_period
    state[kernels.SENSOR_PHASE] = p.sensor_period - (to_refresh - h)
    x2, v2 = kernels.kinematics(x, v, a, h)
    x2, v2 = kernels.track_ends(p, x2, v2)
    state[kernels.X] = x2
    state[kernels.V] = v2
    return kernels.adc_code(p, state[kernels.SENSOR_V])
