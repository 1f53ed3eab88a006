"""The physics: the fluid, the interface backends' shared contract, their coupling, the energy.

Modules
-------
fluid, fluid_kernels, fluid_models
    The pseudo-spectral Navier–Stokes (or Stokes) solver and its compiled kernels.
outflow
    The outflow zone (a damping layer that absorbs what leaves the box).
backend
    The interface-backend protocol both ``phasefield`` and ``levelset`` satisfy, the
    membrane physics and the constraint specification, the backend registry.
coupling
    One coupled step: fluid, interface force, transport (Jacobi, energy-stable, staged).
ledger, energy_terms
    The energy ledger (every power booked, the residual) and the named energy terms.
shapes, initial, axisymmetric
    Analytic surfaces, the initial fields of a scene, the axisymmetric Helfrich
    shapes (an independent sharp-interface solver).

Imports only from :mod:`eulerian_vesicle.numerics` and the package's base modules
(``docs/architecture.md``).
"""
