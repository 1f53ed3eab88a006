"""A sharp Helfrich minimum stays at rest: the level set's area multiplier is a tension in the force.

Started from the axisymmetric Helfrich minimum (prolate, reduced volume 0.9; the
independent reference of ``eulerian_vesicle.model.axisymmetric``) in a Stokes fluid
(ν = 1), with area and volume held by multipliers:

* the tension the level set puts into its force matches the reference's Lagrange
  multiplier (``2σ``: the level set's ``F`` is ``2E``), closer on the finer grid;
* the spurious kinetic energy stays below 2e-5 of the bending energy at 32³, falls with
  the grid at better than second order (32³ → 48³), and decays after its peak instead of
  growing;
* without the tension (the area held by the projection alone) the same start moves:
  the kinetic energy reaches 1e-3 of the bending energy and keeps growing.

Measured (2-core VM, Δt = the bending bound, 80 steps): peak KE/E 1.04e-5 at 32³,
2.62e-6 at 48³ (rate 3.4), 6.9e-7 at 64³ by t = 0.12; without the tension 6.5e-3 at 32³
by t = 0.4 and rising.  σ = −1.875, −1.813, −1.798 at 32³, 48³, 64³ against 2σ_ref = −1.773.
"""

from __future__ import annotations

import math

import numpy as np

from eulerian_vesicle.model.initial import helfrich_shape
from eulerian_vesicle.run.assembly import assemble
from eulerian_vesicle.run.scene import load_scene

AREA = 18.0956  # the shipped scene's A (R0 = 1.2)


def _at_rest(n: int, tension: bool, steps: int):
    """Step the Helfrich minimum in a Stokes fluid; return (KE/E per step, σ per step)."""
    overrides = [f"grid.n={n}", "shape.reduced_volume=0.9", 'fluid.model="stokes"', "fluid.viscosity=1.0",
                 f"levelset.area_tension={'true' if tension else 'false'}", "numerics.planner=FFTW_ESTIMATE",
                 "time.dt=1e-3", "time.t_end=1.0", "time.output_interval=0.1"]
    a = assemble(load_scene("helfrich_relaxation", backend="levelset", overrides=overrides))
    s = a.initial_state()
    b = a.backend
    dt = min(b.max_stable_dt(s.interface, np.full((3, *a.grid.shape), 1e-9)), 5e-3)
    energy = b.energy(s.interface)["bending"]
    ke, sigma = [], []
    for i in range(steps):
        s, rec = a.coupling.step(s, dt, t_new=(i + 1) * dt)
        ke.append(rec.kinetic_energy / energy)
        sigma.append(s.interface.tension)
    return np.array(ke), np.array(sigma)


def test_the_tension_is_the_reference_multiplier_and_the_minimum_stays_at_rest():
    reference = 2.0 * helfrich_shape("prolate", 0.9, AREA).tension
    ke32, sigma32 = _at_rest(32, True, 80)
    ke48, sigma48 = _at_rest(48, True, 80)
    errors = [abs(sigma32[-1] - reference), abs(sigma48[-1] - reference)]
    assert errors[1] < errors[0] and errors[1] < 0.03 * abs(reference), (sigma32[-1], sigma48[-1], reference)
    assert ke32.max() < 2e-5, ke32.max()
    rate = math.log(ke32.max() / ke48.max()) / math.log(48 / 32)
    assert rate > 2.0, (ke32.max(), ke48.max(), rate)
    peak = int(np.argmax(ke32))
    assert peak < len(ke32) - 1 and ke32[-1] < 0.9 * ke32[peak], ke32  # it decays after its peak


def test_without_the_tension_the_minimum_moves():
    ke, sigma = _at_rest(32, False, 80)
    assert np.all(sigma == 0.0)
    assert ke[-1] > 1e-3 and ke[-1] > ke[len(ke) // 2], ke


def test_a_spheroid_relaxes_to_the_helfrich_minimum():
    """A spheroid relaxes in a Stokes fluid to the sharp Helfrich minimum of its area and volume.

    The prolate spheroid of the minimum's area and reduced volume (v = 0.9), in Stokes
    (ν = 1), relaxes to the sharp minimum: its mesh-measured ``∫½H²`` (the ruler, not the
    level set's own functional) ends within 1e-3 of the axisymmetric reference's, from
    2.2 % above it.  Measured at 32³: +2.6e-3 at t = 0.5, +3.1e-4 at t = 1, +5.6e-4 at
    t = 2 (the grid's own equilibrium), in 3 s.
    """
    from scipy.optimize import brentq

    from eulerian_vesicle.analysis import measure_surface

    reference = helfrich_shape("prolate", 0.9, AREA)
    r0 = math.sqrt(AREA / (4 * math.pi))
    volume = 0.9 * 4 / 3 * math.pi * r0**3

    def spheroid_area(a, c):
        e = math.sqrt(1 - a * a / (c * c))
        return 2 * math.pi * a * a * (1 + c / (a * e) * math.asin(e))

    a = brentq(lambda a: spheroid_area(a, volume / (4 / 3 * math.pi * a * a)) - AREA, 0.5 * r0, 0.965 * r0)
    c = volume / (4 / 3 * math.pi * a * a)
    overrides = ["grid.n=32", 'fluid.model="stokes"', "fluid.viscosity=1.0", "numerics.planner=FFTW_ESTIMATE",
                 f"shape.equatorial={a}", f"shape.polar={c}", "time.dt=1e-3", "time.t_end=2.0",
                 "time.output_interval=0.2"]
    asm = assemble(load_scene("ellipsoid_relaxation", backend="levelset", overrides=overrides))
    s, b, g = asm.initial_state(), asm.backend, asm.grid

    def mesh_energy(state):
        return measure_surface(b.indicator(state.interface), g.spacing, g.origin).bending_energy

    start = mesh_energy(s) / reference.energy - 1
    t = 0.0
    while t < 2.0 - 1e-12:
        dt = min(b.max_stable_dt(s.interface, s.fluid.u), 0.02, 2.0 - t)
        s, rec = asm.coupling.step(s, dt, t_new=t + dt)
        t += dt
    end = mesh_energy(s) / reference.energy - 1
    assert start > 0.02 and abs(end) < 1e-3, (start, end)
    assert rec.kinetic_energy < 1e-5 * reference.energy * 2  # at rest again (F = 2E)
