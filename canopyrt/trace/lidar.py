"""The plans of lidar passes: each pulse of a lidar sensor is its own photon source (the laser),
traced with the scene's materials at the lidar's wavelengths, with peel-off toward the
co-located receiver binned in time (see :mod:`canopyrt.trace.peel`); :func:`canopyrt.trace.run.run`
runs them.

Pulses are independent runs of the engine with their own seed (derived from the scene seed,
the sensor and the pulse index), so a pulse's waveform does not depend on how many pulses the
scan has. Every tally is a fraction of the pulse's emitted energy.
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np

from .plan import PROFILE_LAYERS, SHARED_WITH_LIDAR, Effect, PeelTargets, Plan, crossing_table, engine_layout


def band_index(bands, wavelengths) -> list[int]:
    """Indices of ``wavelengths`` (nm) among ``bands`` (nm; each is one of them, see the scene's
    validation of lidar wavelengths)."""
    bands = np.asarray(bands, dtype=np.float64)
    return [int(np.argmin(np.abs(bands - w))) for w in wavelengths]


def lidar_layout(nb: int, ngroups: int, nt: int):
    """A lidar pass's tally row: the engine's blocks at the lidar's ``nb`` bands, then
    ``lidar/waveform`` (order class 1, 2, 3+ x hit class leaf, wood, ground x ``nt`` time bins x
    bands) and ``lidar/outside`` (what arrived outside the time window, per band)."""
    lay = engine_layout(nb, PROFILE_LAYERS, ngroups)
    lay.add("lidar/waveform", 3, 3, nt)
    lay.add("lidar/outside")
    return lay


def lidar_plan(plan: Plan, geo, sensor) -> Plan:
    """The plan of ``sensor``'s pulses (the laser of pulse 0 set; change ``laser`` per pulse)."""
    pulses = sensor.pulse_array()
    low = pulses[pulses[:, 2] <= plan.z_top]
    if low.size:
        raise ValueError(f"lidar '{sensor.name}': the laser at z = {low[0, 2]:g} m is not above the scene "
                         f"top ({plan.z_top:.4g} m): place it higher (airborne or spaceborne lidar)")
    idx = band_index(plan.wavelengths, sensor.wavelengths)
    t0, nt = sensor.time_window(plan.z_top)
    layout = lidar_layout(len(idx), plan.layout.ngroups, nt)
    peel = PeelTargets(np.zeros((0, 3)), np.zeros(0, np.int64), receiver=pulses[0].copy(),
                       area=sensor.receiver_area, cos_half_fov=math.cos(0.5 * sensor.fov), t0=t0,
                       bin=sensor.bin, nt=nt, wave_off=layout["lidar/waveform"].offset,
                       out_off=layout["lidar/outside"].offset)
    effects = [Effect("lidar_pass", f"lidar '{sensor.name}': {pulses.shape[0]} pulse(s) of {sensor.photons} photons at "
               f"{', '.join(f'{w:g}' for w in sensor.wavelengths)} nm, Gaussian beam of "
               f"{sensor.divergence:g} rad divergence, receiver of radius {sensor.receiver_radius:g} m "
               f"and field of view {sensor.fov:g} rad; peel-off toward the receiver at every "
               f"scattering event, {nt} time bins of {sensor.bin:g} ns from {t0:g} ns")]
    effects += [e for e in plan.effects if e.tag in SHARED_WITH_LIDAR]
    return replace(plan, elements=None, wavelengths=plan.wavelengths[idx], materials=plan.materials.bands(idx),
                   layout=layout, diffuse_fraction=0.0, crossings=crossing_table([], layout), effects=effects, peel=peel,
                   laser=pulses[0].copy(), laser_sigma=0.25 * sensor.divergence)


def pulse_seed(seed: int, sensor_index: int, pulse: int) -> int:
    """The seed of one pulse: a hash of the scene seed, the sensor and the pulse index."""
    ss = np.random.SeedSequence([int(seed), 0x1AD5, int(sensor_index), int(pulse)])
    return int(ss.generate_state(1, np.uint64)[0] >> np.uint64(1))


def pulse_plan(lp: Plan, row) -> Plan:
    """The lidar plan ``lp`` with the laser and receiver of one pulse ``(x, y, z, dx, dy, dz)``."""
    return replace(lp, laser=np.array(row, dtype=np.float64), peel=replace(lp.peel, receiver=np.array(row, dtype=np.float64)))
