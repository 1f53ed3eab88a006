"""The ``[shape] kind = "helfrich"`` scene shape: the sharp axisymmetric Helfrich minima.

The shape is :func:`eulerian_vesicle.model.axisymmetric.solve_shape` placed by its volume
centroid, its signed distance evaluated with minimum-image coordinates.  Checked here:
it loads, its bad values are ``SceneError`` naming the key, and its zero level, measured
by the package's ruler (``measure_surface``) at 64³, has the requested area and reduced
volume ``v = V/((4π/3)R0³)``, ``R0 = √(A/4π)``, and the reference ``E/2π``
(``E = ∫½H² dA``, ``H = (k1 + k2)/2``).
"""

import math

import pytest

from eulerian_vesicle.analysis import measure_surface
from eulerian_vesicle.model.initial import helfrich_shape, initial_distance
from eulerian_vesicle.numerics.grid import Grid
from eulerian_vesicle.run.scene import SceneError, load_scene, parse_scene

#: Area of R0 = 1.2 (the study's prolate): fits the 2π box with room to its copy.
AREA = 4 * math.pi * 1.2**2
#: Grid of the measurement checks.
N = 64
#: Tolerances at 64³ on the exact signed distance, about 10x the measured errors
#: (prolate v = 0.75: area -1.4e-7, v -1.6e-7, E/2π -1.4e-6; oblate v = 0.7: -8.3e-7,
#: -2.1e-7, +4.7e-5; the oblate's rim, radius of curvature 0.2 R0, is the harder one).
AREA_RTOL = 1e-5
VOLUME_RTOL = 1e-5
ENERGY_RTOL = 5e-4


def _doc(**shape):
    return {
        "grid": {"n": N},
        "time": {"t_end": 1.0, "dt": 0.1},
        "fluid": {"model": "none"},
        "membrane": {"area": {"constraint": "multipliers"}, "volume": {"constraint": "multipliers"}},
        "shape": {"kind": "helfrich", "branch": "prolate", "reduced_volume": 0.75, "area": AREA, **shape},
        "backend": {"name": "phasefield"},
    }


def _drop(doc, key):
    del doc["shape"][key]
    return doc


def test_helfrich_scene_loads():
    """A helfrich shape parses with its keys and default axis; the shipped scene uses one."""
    s = parse_scene(_doc(axis="x", center=[0.5, 0.0, -1.0]))
    assert s.shape.kind == "helfrich"
    p = s.shape.params
    assert (p["branch"], p["reduced_volume"], p["area"], p["axis"]) == ("prolate", 0.75, AREA, "x")
    assert p["center"] == (0.5, 0.0, -1.0)
    assert parse_scene(_doc()).shape.params["axis"] == "z"  # the default
    shipped = load_scene("helfrich_relaxation")
    assert shipped.shape.kind == "helfrich" and shipped.membrane.area.mode == "multipliers"


@pytest.mark.parametrize(
    "doc, message",
    [
        (_doc(branch="discocyte"),
         r"'shape.branch' = 'discocyte': must be one of prolate, oblate, stomatocyte"),
        (_doc(branch=1), r"'shape.branch' = 1: must be a str"),
        (_doc(reduced_volume=1.2), r"'shape.reduced_volume' = 1.2: must be in \(0, 1\]"),
        (_doc(reduced_volume=0.0), r"'shape.reduced_volume' = 0.0: must be in \(0, 1\]"),
        (_doc(reduced_volume=True), r"'shape.reduced_volume' = True: must be a float"),
        (_doc(area=-2.0), r"'shape.area' = -2.0: must be > 0"),
        (_doc(area=math.inf), r"'shape.area' = inf: must be > 0 and finite"),
        (_doc(axis="w"), r"'shape.axis' = 'w': must be one of x, y, z"),
        (_doc(axis=2), r"'shape.axis' = 2: must be a str"),
        (_drop(_doc(), "branch"), r"'shape.branch' is missing"),
        (_drop(_doc(), "reduced_volume"), r"'shape.reduced_volume' is missing"),
        (_drop(_doc(), "area"), r"'shape.area' is missing"),
        (_doc(reduced_volum=0.7),
         r"unknown scene key 'shape.reduced_volum' \(did you mean 'shape.reduced_volume'\?\)"),
        (_doc(radius=1.0),
         r"unknown scene key 'shape.radius' .*in \[shape\]; "
         r"allowed here: area, axis, branch, center, kind, reduced_volume$"),
        # No stomatocyte minimum exists near the sphere (SBL; docs/axisymmetric_reference.md).
        (_doc(branch="stomatocyte", reduced_volume=0.9),
         r"'shape.branch' = 'stomatocyte', 'shape.reduced_volume' = 0.9: no stomatocyte Helfrich minimum"),
        # The v = 0.75 prolate of R0 = 2 is 7.0 long: not in the 2π box.
        (_doc(area=4 * math.pi * 4.0), r"a helfrich of extent 7.0\d* along axis z does not fit"),
        (_doc(area=4 * math.pi * 4.0, axis="y"), r"along axis y does not fit"),
    ],
)
def test_helfrich_bad_values_name_the_key(doc, message):
    """Each bad value is a SceneError that names the key, the value and what is allowed."""
    with pytest.raises(SceneError, match=message):
        parse_scene(doc)


@pytest.mark.parametrize(
    "branch, v, axis, center",
    [
        # Across the periodic seam in x and z: the minimum image must close it.
        ("prolate", 0.75, "x", (2.9, 0.4, -3.0)),
        ("oblate", 0.7, "y", (0.0, 0.0, 0.0)),
    ],
)
def test_helfrich_initial_field_has_the_reference_measures(branch, v, axis, center):
    """The zero level of the initial distance has the requested A and v and the reference E/2π."""
    grid = Grid((N,) * 3, (2 * math.pi,) * 3)
    d = initial_distance("helfrich", {"branch": branch, "reduced_volume": v, "area": AREA, "axis": axis,
                                      "center": center}, grid)
    m = measure_surface(d, grid.spacing, grid.origin)
    assert (m.components, m.genus, m.watertight) == (1, 0, True)
    assert m.area == pytest.approx(AREA, rel=AREA_RTOL)
    assert m.reduced_volume == pytest.approx(v, rel=VOLUME_RTOL)
    ref = helfrich_shape(branch, v, AREA).energy_normalized
    assert m.bending_energy / (2 * math.pi) == pytest.approx(ref, rel=ENERGY_RTOL)
