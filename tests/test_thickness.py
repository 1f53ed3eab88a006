"""The thinnest-feature figure against exact widths of exact shapes.

Each case is a shape whose narrowest width inside and outside is known in closed form
(a tube's diameter, a torus's hole, the gap between two spheres or to a periodic
image, a slab across the periodic box); the ruler's figure must land within a fraction
of a grid spacing of it, on signed distances and on phase-field profiles alike.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from eulerian_vesicle.analysis import measure_surface
from eulerian_vesicle.analysis.measure import THICKNESS_CAP_CELLS
from eulerian_vesicle.analysis.thickness import thinnest_feature
from eulerian_vesicle.model import shapes
from eulerian_vesicle.numerics.grid import Grid

L = 2.0


def _cases(x, y, z):
    two = np.maximum(shapes.sphere(x, y, z, 0.4, (-0.46, 0, 0)), shapes.sphere(x, y, z, 0.4, (0.46, 0, 0)))
    # 0.3 thick, across the box
    slab = np.broadcast_to(0.15 - np.abs(z), np.broadcast_shapes(x.shape, y.shape, z.shape))
    return {
        # name: (field, exact inside width, exact outside width)
        # outside: the hole 2(R − r) = 0.96 or the gap L − 2(R + r) = 0.56 to the image
        "tube of a torus": (shapes.torus(x, y, z, 0.6, 0.12), 0.24, min(2 * (0.6 - 0.12), L - 2 * 0.72)),
        "gap between two spheres": (two, 0.8, 0.12),
        "sphere and its periodic image": (shapes.sphere(x, y, z, 0.8), 1.6, L - 1.6),
        "slab across the box": (slab, 0.3, L - 0.3),
    }


@pytest.mark.parametrize("n", [32, 64])
@pytest.mark.parametrize("name", ["tube of a torus", "gap between two spheres",
                                  "sphere and its periodic image", "slab across the box"])
@pytest.mark.parametrize("profile", ["identity", "tanh"])
def test_thinnest_feature_of_exact_shapes(n, name, profile):
    g = Grid.cube(n, L)
    h = L / n
    field, inside, outside = _cases(*g.coords)[name]
    if profile == "tanh":
        field = shapes.tanh_profile(field, 2.0 * h)
    m = measure_surface(field, g.spacing, g.origin, profile=profile)
    cap = THICKNESS_CAP_CELLS * h
    # within half a cell at 32³ and a tenth at 64³: the balls rest on vertices that
    # sample the surface at about a grid spacing, and the two spheres' field (the max of
    # two distances) has a kink one cell from each surface at 32³ that tilts the normals
    tol = (0.5 if n == 32 else 0.1) * h
    assert m.thinnest_inside == pytest.approx(min(inside, cap), abs=tol), (m.thinnest_inside / h, inside / h)
    assert m.thinnest_outside == pytest.approx(min(outside, cap), abs=tol), (
        m.thinnest_outside / h, outside / h
    )


def test_an_empty_surface_has_no_feature():
    g = Grid.cube(16, L)
    m = measure_surface(-np.ones(g.shape), g.spacing, g.origin)
    assert math.isinf(m.thinnest_inside) and math.isinf(m.thinnest_outside)
    assert thinnest_feature(np.zeros((0, 3)), np.zeros((0, 3), int), [L] * 3).thinnest == math.inf


def test_the_figure_converges_with_the_grid():
    """The error of a tube's diameter falls as the grid is refined (32 → 64 → 128)."""
    errors = []
    for n in (32, 64, 128):
        g = Grid.cube(n, L)
        m = measure_surface(shapes.torus(*g.coords, 0.6, 0.1), g.spacing, g.origin)
        errors.append(abs(m.thinnest_inside - 0.2))
    assert errors[2] < errors[0] and errors[2] < 0.02 * (L / 128), errors
