"""Semantic scene validation at load time.

Initial-field files, membrane targets, the CFL bounds of the schemes, output intervals,
unknown keys with suggestions.

Every rejection is a ``SceneError`` whose message names the key and the value; the
accepted neighbours of each rule still load.
"""

import math
import re
import warnings

import numpy as np
import pytest

from eulerian_vesicle.model.initial import PHASE_CLIP, distance_from_phase, initial_distance
from eulerian_vesicle.model.shapes import tanh_profile
from eulerian_vesicle.numerics.grid import Grid
from eulerian_vesicle.numerics.timestepping import RUNGE_KUTTA_SCHEMES, SCHEMES, etdrk4_coefficients
from eulerian_vesicle.run.scene import (
    MAX_CFL,
    PHASE_RANGE_TOLERANCE,
    SceneError,
    SceneWarning,
    load_scene,
    parse_scene,
)

from .test_scene import base

N = 16
BOX = (2 * math.pi) ** 3


def check_rejects(doc, *fragments):
    """Parse ``doc``; assert a SceneError whose message holds every fragment."""
    with pytest.raises(SceneError) as info:
        parse_scene(doc)
    message = str(info.value)
    for fragment in fragments:
        assert fragment in message, f"{fragment!r} not in {message!r}"
    return message


def _loads(doc):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", SceneWarning)
        return parse_scene(doc)


# --- Part A: initial-field files ----------------------------------------------------------


def _sphere_distance(radius=1.5):
    x, y, z = Grid.cube(N).coords
    return radius - np.sqrt(x**2 + y**2 + z**2)


def _file_scene(tmp_path, npz_name, field="distance", width=None, extra=""):
    lines = [
        "[grid]",
        f"n = {N}",
        "[time]",
        "t_end = 0.1",
        "dt = 0.01",
        "[fluid]",
        'model = "none"',
        "[shape]",
        'kind = "file"',
        f'path = "{npz_name}"',
    ]
    if field is not None:
        lines.append(f'field = "{field}"')
    if width is not None:
        lines.append(f"width = {width!r}")
    lines += [extra, "[backend]", 'name = "phasefield"']
    path = tmp_path / "scene.toml"
    path.write_text("\n".join(lines) + "\n")
    return path


@pytest.mark.parametrize(
    "shape, fragments",
    [
        ({"field": None}, ["'shape.field' is missing", '"distance"', '"phase"']),
        ({"field": "sdf"}, ["'shape.field' = 'sdf'", "must be one of distance, phase"]),
        ({"field": "phase"}, ["'shape.width' is missing", "tanh(d/(sqrt(2) eps))"]),
        ({"field": "phase", "width": -0.1}, ["'shape.width' = -0.1", "must be > 0"]),
        ({"field": "phase", "width": "thin"}, ["'shape.width' = 'thin'", "must be a float"]),
        ({"field": "distance", "width": 0.2}, ["'shape.width' = 0.2", 'only used with field = "phase"']),
        ({"field": "distance", "path": None}, ["'shape.path' is missing"]),
    ],
)
def test_file_shape_keys(shape, fragments):
    """A file shape says what it holds (field), and a phase file its width."""
    doc = base(shape__radius=None, shape__kind="file", shape__path="x.npz")
    for k, v in shape.items():
        if v is None:
            doc["shape"].pop(k, None)
        else:
            doc["shape"][k] = v
    check_rejects(doc, *fragments)


def _write_field_files(tmp_path):
    d = _sphere_distance()
    files = {
        "nan": {"field": np.where(d > 1.0, np.nan, d)},
        "inf": {"field": np.where(d > 1.0, np.inf, d)},
        "complex": {"field": d.astype(complex)},
        "bool": {"field": d > 0},
        "string": {"field": np.full(d.shape, "a")},
        "shape": {"field": d[:, :, :8]},
        "other": {"phi": d},
        "one_sign": {"field": np.abs(d) + 0.1},
        "huge": {"field": d * 1e3},
        "phase_range": {"field": np.tanh(d)},  # a distance-file check, then phase below
    }
    for name, arrays in files.items():
        np.savez(tmp_path / f"{name}.npz", **arrays)
    np.savez(tmp_path / "objects.npz", field=np.array([d, "x"], dtype=object))
    np.save(tmp_path / "bare.npy", d)
    (tmp_path / "text.npz").write_text("not an archive\n")
    (tmp_path / "folder.npz").mkdir()
    return d


@pytest.mark.parametrize(
    "name, field, width, fragments",
    [
        ("missing", "distance", None, ["'shape.path'", "missing.npz", "the file does not exist"]),
        ("folder", "distance", None, ["'shape.path'", "folder.npz", "not a file"]),
        ("text", "distance", None, ["'shape.path'", "text.npz", "cannot read it as .npz without pickle"]),
        ("bare.npy", "distance", None, ["'shape.path'", "bare.npy", "a bare .npy array, not a .npz archive"]),
        (
            "objects",
            "distance",
            None,
            ["'shape.path'", "objects.npz", "cannot read its array 'field' without pickle"],
        ),
        ("other", "distance", None, ["'shape.path'", "other.npz", "holds ['phi'], not 'field'"]),
        ("complex", "distance", None, ["'shape.path'", "complex.npz", "dtype complex128", "real numbers"]),
        ("bool", "distance", None, ["'shape.path'", "bool.npz", "dtype bool"]),
        ("string", "distance", None, ["'shape.path'", "string.npz", "dtype <U1"]),
        (
            "shape",
            "distance",
            None,
            ["'shape.path'", "'field' has shape (16, 16, 8), the grid is (16, 16, 16)"],
        ),
        ("nan", "distance", None, ["'shape.path'", "nan.npz", "must be finite", "NaN or infinite", "nan"]),
        ("inf", "phase", 0.2, ["'shape.path'", "inf.npz", "must be finite", "inf"]),
        ("one_sign", "distance", None, ["'shape.field' = 'distance'", "one_sign.npz", "must change sign"]),
        ("one_sign", "phase", 0.2, ["'shape.field' = 'phase'", "one_sign.npz", "must change sign"]),
        ("huge", "distance", None, ["'shape.field' = 'distance'", "huge.npz", "at most its diagonal 10.88"]),
        (
            "huge",
            "phase",
            0.2,
            [
                "'shape.field' = 'phase'",
                "huge.npz",
                "must lie in [-1, 1]",
                f"tolerance {PHASE_RANGE_TOLERANCE:g}",
            ],
        ),
    ],
)
def test_field_file_rejections(tmp_path, name, field, width, fragments):
    """Each bad file is rejected at load, naming the key, the file and what is wrong."""
    _write_field_files(tmp_path)
    npz = name if "." in name else f"{name}.npz"
    scene = _file_scene(tmp_path, npz, field, width)
    with pytest.raises(SceneError) as info:
        load_scene(scene)
    for fragment in fragments:
        assert fragment in str(info.value), f"{fragment!r} not in {str(info.value)!r}"


def test_phase_within_tolerance_is_accepted_and_clipped(tmp_path):
    """A small overshoot of [-1, 1] loads; the distance stays finite, clipped."""
    d = _sphere_distance()
    phi = tanh_profile(d, 0.2) * (1 + 0.5 * PHASE_RANGE_TOLERANCE)  # a small overshoot
    np.savez(tmp_path / "over.npz", field=phi)
    s = load_scene(_file_scene(tmp_path, "over.npz", "phase", 0.2))
    d0 = initial_distance(s.shape.kind, s.shape.params, Grid.cube(N))
    assert np.all(np.isfinite(d0))
    assert np.abs(d0).max() <= math.sqrt(2) * 0.2 * math.atanh(1 - PHASE_CLIP) * (1 + 1e-12)


def test_a_distance_that_looks_like_a_phase_field_warns(tmp_path):
    """A tanh profile declared as a distance loads, with a warning."""
    np.savez(tmp_path / "tanh.npz", field=tanh_profile(_sphere_distance(), 0.05))
    with pytest.warns(SceneWarning, match='it looks like a phase field; if it is one, say field = "phase"'):
        s = load_scene(_file_scene(tmp_path, "tanh.npz", "distance"))
    assert any("looks like a phase field" in w for w in s.warnings)


def test_distance_and_phase_files_of_one_sphere_agree(tmp_path):
    """A distance file and a phase file of the same sphere give the same initial distance.

    ε = 0.1 is narrow enough that part of the box lies beyond the clipped band.

    Tolerance: φ = tanh(d/(√2ε)) is stored to a relative rounding ``u``, and
    ``d = √2ε artanh(φ)`` amplifies it by ``1/(1 − φ²)``, at most ``1/(1 − (1 − δ)²) ≈ 1/(2δ)``
    inside the band ``|φ| ≤ 1 − δ`` (δ = PHASE_CLIP): ``|Δd| ≤ c √2ε u/(2δ)`` with a few
    ulps of slack ``c = 8``.  Beyond the band, the phase file's distance is the clipped
    ``±√2ε artanh(1 − δ)`` and the true distance is at least that (less the same tolerance).
    """
    eps = 0.1
    d = _sphere_distance()
    np.savez(tmp_path / "distance.npz", field=d)
    np.savez(tmp_path / "phase.npz", field=tanh_profile(d, eps))
    grid = Grid.cube(N)
    sd = load_scene(_file_scene(tmp_path, "distance.npz", "distance"))
    sp = load_scene(_file_scene(tmp_path, "phase.npz", "phase", eps))
    assert sp.shape.params["field"] == "phase" and sp.shape.params["width"] == eps
    assert "width" not in sd.shape.params
    d_dist = initial_distance(sd.shape.kind, sd.shape.params, grid)
    d_phase = initial_distance(sp.shape.kind, sp.shape.params, grid)
    np.testing.assert_array_equal(d_dist, d)
    d_clip = math.sqrt(2) * eps * math.atanh(1 - PHASE_CLIP)
    tol = 8 * math.sqrt(2) * eps * np.finfo(float).eps / (1 - (1 - PHASE_CLIP) ** 2)
    band = np.abs(d) < d_clip
    assert band.any() and (~band).any()
    assert np.abs(d_phase - d)[band].max() <= tol
    np.testing.assert_allclose(d_phase[~band], np.sign(d[~band]) * d_clip, rtol=0, atol=tol)
    assert np.all(np.abs(d[~band]) >= d_clip - tol)
    # the zero level (what both backends build their profiles about) is the same
    assert np.array_equal(d_phase > 0, d > 0)


def test_distance_from_phase_inverts_the_tanh_profile():
    """``distance_from_phase`` is the inverse of ``tanh_profile`` inside the band."""
    d = np.linspace(-1.0, 1.0, 41)
    np.testing.assert_allclose(distance_from_phase(tanh_profile(d, 0.3), 0.3), d, rtol=0, atol=1e-12)
    with pytest.raises(ValueError, match="width must be > 0"):
        distance_from_phase(d, 0.0)


# --- Part B.1: membrane targets -------------------------------------------------------------


@pytest.mark.parametrize(
    "changes, fragments",
    [
        (
            {"membrane__area__constraint": "multipliers", "membrane__area__target": -5.0},
            ["'membrane.area.target' = -5.0", "must be > 0"],
        ),
        (
            {
                "membrane__area__constraint": "penalty",
                "membrane__area__stiffness": 10.0,
                "membrane__area__target": 0.0,
            },
            ["'membrane.area.target' = 0.0", "must be > 0"],
        ),
        (
            {"membrane__volume__constraint": "multipliers", "membrane__volume__target": 0.0},
            ["'membrane.volume.target' = 0.0", "must be in (-|Omega|, 0)", "V = int phi"],
        ),
        (
            {"membrane__volume__constraint": "multipliers", "membrane__volume__target": 14.1},
            ["'membrane.volume.target' = 14.1", "must be in (-|Omega|, 0)", "encloses"],
        ),
        (
            {"membrane__volume__constraint": "multipliers", "membrane__volume__target": -300.0},
            ["'membrane.volume.target' = -300.0", "must be in (-|Omega|, 0) = (-248.05"],
        ),
        (
            {
                "backend__name": "levelset",
                "membrane__volume__constraint": "multipliers",
                "membrane__volume__target": 0.0,
            },
            ["'membrane.volume.target' = 0.0", "must be in (0, |Omega|) = (0, 248.05"],
        ),
        (
            {
                "backend__name": "levelset",
                "membrane__volume__constraint": "penalty",
                "membrane__volume__stiffness": 1.0,
                "membrane__volume__target": -14.1,
            },
            ["'membrane.volume.target' = -14.1", "must be in (0, |Omega|)"],
        ),
        (
            {
                "backend__name": "levelset",
                "membrane__volume__constraint": "multipliers",
                "membrane__volume__target": 300.0,
            },
            ["'membrane.volume.target' = 300.0", "must be in (0, |Omega|)"],
        ),
        (
            {"membrane__area__target": 28.0},
            ["'membrane.area.target' = 28.0", "is only used with constraint", "'off'"],
        ),
        (
            {"membrane__volume__target": "big", "membrane__volume__constraint": "multipliers"},
            ["'membrane.volume.target' = 'big'", "must be a float"],
        ),
    ],
)
def test_membrane_targets(changes, fragments):
    """Targets are positive areas and volumes in each backend's own convention."""
    check_rejects(base(**changes), *fragments)


def test_valid_targets_load():
    """Targets inside the allowed ranges load and are kept."""
    s = _loads(
        base(
            membrane__area__constraint="multipliers",
            membrane__area__target=28.0,
            membrane__volume__constraint="multipliers",
            membrane__volume__target=-200.0,
        )
    )
    assert s.membrane.area.target == 28.0 and s.membrane.volume.target == -200.0
    s = _loads(
        base(
            backend__name="levelset",
            membrane__volume__constraint="multipliers",
            membrane__volume__target=14.1,
        )
    )
    assert s.membrane.volume.target == 14.1
    assert BOX == pytest.approx(248.050213, rel=1e-8)  # the box the messages quote


# --- Part B.2: CFL against the scheme's bound ---------------------------------------------------


def test_max_cfl_table_matches_the_schemes():
    """One entry per scheme; the bounds are where the schemes stop damping ``iθ``.

    The etd3 bound is where AB3 stops damping an imaginary eigenvalue (θ = π·CFL), and
    etd1/etd2 amplify at any θ.
    """
    assert set(MAX_CFL) == set(SCHEMES) | set(RUNGE_KUTTA_SCHEMES)

    from tests.test_timestepping import imaginary_axis_growth

    def growth(scheme, theta):
        return imaginary_axis_growth(scheme, theta, steps=3000)

    theta = math.pi * MAX_CFL["etd3"]
    assert growth("etd3", theta) <= 1.0 < growth("etd3", 1.01 * theta)
    assert MAX_CFL["etd2"] == MAX_CFL["etd1"] == 0.0
    assert growth("etd2", 0.05) > 1.0 and growth("etd1", 0.05) > 1.0

    # etdrk4: one step of y' = iθ y through the scheme's own multipliers (zero symbol)
    # against the textbook RK4 polynomial, whose |g(iθ)| ≤ 1 ends at θ = 2√2
    def rk4_gain(theta):
        c = etdrk4_coefficients(np.zeros(1), 1.0)
        y = 1.0 + 0j
        n = lambda v: 1j * theta * v  # noqa: E731
        a = c.E_half * y + c.Q * n(y)
        b = c.E_half * y + c.Q * n(a)
        cc = c.E_half * a + c.Q * (2 * n(b) - n(y))
        return complex((c.E * y + c.F1 * n(y) + c.F2 * (n(a) + n(b)) + c.F3 * n(cc))[0])

    for theta in (0.3, 1.7, 2.8):
        z = 1j * theta
        assert rk4_gain(theta) == pytest.approx(1 + z + z**2 / 2 + z**3 / 6 + z**4 / 24, abs=1e-14)
    theta = math.pi * MAX_CFL["etdrk4"]
    assert theta == pytest.approx(2 * math.sqrt(2), rel=1e-15)
    assert abs(rk4_gain(theta)) <= 1.0 + 1e-14 < abs(rk4_gain(1.001 * theta))


@pytest.mark.parametrize(
    "changes, fragments",
    [
        ({"time__cfl": 0.25}, ["'time.cfl' = 0.25", "must be in (0, 0.2303]", "etd3", "imaginary axis"]),
        ({"time__cfl": 0.0}, ["'time.cfl' = 0.0", "must be in (0, 0.2303]"]),
        ({"time__cfl": -0.1, "fluid__model": "navier-stokes"}, ["'time.cfl' = -0.1"]),
        (
            {"fluid__model": "navier-stokes", "backend__name": "levelset", "levelset__scheme": "etd2"},
            ["'levelset.scheme' = 'etd2'", "unstable on the imaginary axis at every CFL", 'use "etd3"'],
        ),
        (
            {
                "fluid__model": "prescribed",
                "flow__kind": "shear",
                "backend__name": "levelset",
                "levelset__scheme": "etd1",
            },
            ["'levelset.scheme' = 'etd1'", "unstable on the imaginary axis at every CFL"],
        ),
        (
            {"backend__name": "levelset", "levelset__cfl": 0.3},
            ["'levelset.cfl' = 0.3", "must be in (0, 0.2303]"],
        ),
        ({"backend__name": "levelset", "levelset__cfl": 0.0}, ["'levelset.cfl' = 0.0", "must be > 0"]),
        ({"phasefield__cfl": -0.2}, ["'phasefield.cfl' = -0.2", "must be > 0"]),
        (
            {"backend__name": "levelset", "levelset__scheme": "rk4"},
            ["'levelset.scheme' = 'rk4'", "must be one of etd1, etd2, etd3"],
        ),
        ({"phasefield__scheme": 2}, ["'phasefield.scheme' = 2", "must be a string"]),
    ],
)
def test_cfl_and_scheme_bounds(changes, fragments):
    """CFL numbers above their scheme's bound, and unstable schemes with a flow, are errors."""
    check_rejects(base(**changes), *fragments)


def test_cfl_at_the_bound_and_schemes_without_advection_load():
    """CFL at the bound loads; an AB2 level set with nothing to advect loads."""
    s = _loads(base(time__cfl=0.23, fluid__model="navier-stokes"))
    assert s.time.cfl == 0.23
    s = _loads(base(backend__name="levelset", levelset__scheme="etd2"))  # fluid "none": nothing is advected
    assert s.backend.params["scheme"] == "etd2"
    _loads(base(backend__name="levelset", levelset__cfl=0.2, fluid__model="stokes"))


def test_phasefield_scheme_warnings():
    """The phase field's ETD1 with a flow warns; its ETD2 does not; an unoffered scheme is refused.

    A scheme the backend does not offer (ETD3) is refused at load time, before the numerics are
    imported.
    """
    with pytest.raises(SceneError, match="'phasefield.scheme' = 'etd3': must be one of sav, etd2, etd1"):
        parse_scene(base(phasefield__scheme="etd3"))
    with pytest.warns(
        SceneWarning, match="'phasefield.scheme' = 'etd1'.*unstable on the imaginary axis at every CFL"
    ):
        parse_scene(base(phasefield__scheme="etd1", fluid__model="stokes"))
    with warnings.catch_warnings():
        warnings.simplefilter("error", SceneWarning)
        parse_scene(base(phasefield__scheme="etd2", fluid__model="navier-stokes"))  # its designed scheme


# --- Part B.3: output interval and the fixed step ------------------------------------------------


@pytest.mark.parametrize(
    "changes, fragments",
    [
        (
            {"time__output_interval": 0.025},
            [
                "'time.output_interval' = 0.025",
                "time.dt = 0.01",
                "2.5 steps",
                "nearest valid intervals are 0.02 or 0.03",
            ],
        ),
        ({"time__output_interval": 0.004}, ["'time.output_interval' = 0.004", "time.dt = 0.01", "are 0.01"]),
        (
            {"time__t_end": 0.1, "time__dt": 0.03, "time__output_interval": 0.1},
            ["'time.output_interval' = 0.1", "time.dt = 0.03", "0.09"],
        ),
        ({"time__dt_max": 0.02}, ["'time.dt_max' = 0.02", "applies to the adaptive step only"]),
    ],
)
def test_output_interval_must_be_a_multiple_of_a_fixed_step(changes, fragments):
    """An interval that is no whole number of fixed steps is an error with the nearest valid ones."""
    check_rejects(base(**changes), *fragments)


def test_output_intervals_that_load():
    """Whole multiples (to round-off), the aligned default and any adaptive interval load."""
    s = _loads(base(time__output_interval=0.05))  # 0.05/0.01 = 5.000000000000001
    assert s.time.output_interval == 0.05
    s = _loads(base(time__dt=0.03, time__t_end=0.3))  # default: a tenth of the run, in whole steps
    assert s.time.output_interval == pytest.approx(0.03)
    s = _loads(base(time__dt=0.03, time__t_end=1.0))
    assert s.time.output_interval == pytest.approx(0.09)
    s = _loads(base(time__cfl=0.2, time__output_interval=0.025))  # adaptive: any interval
    assert s.time.output_interval == 0.025
    s = _loads(base(time__t_end=0.3, time__dt=0.1, time__output_interval=0.3))  # 0.3/0.1 = 2.9999999999999996
    assert s.time.output_interval == 0.3


# --- Part B.4: unknown keys, named first, with a suggestion --------------------------------------


@pytest.mark.parametrize(
    "changes, fragments",
    [
        (
            {"time__t_end": None, "time__t_ned": 1.0},
            ["unknown scene key 'time.t_ned' (did you mean 'time.t_end'?)"],
        ),
        (
            {"grid": None, "gird": {"n": 16}},
            ["unknown scene key 'gird' (did you mean 'grid'?) in the top level"],
        ),
        (
            {"grid__n": None, "grid__nn": 16},
            ["unknown scene key 'grid.nn' (did you mean 'grid.n'?) in [grid]"],
        ),
        ({"fluid__modle": "stokes"}, ["unknown scene key 'fluid.modle' (did you mean 'fluid.model'?)"]),
        (
            {"membrane__spontaneous_curvatur": 1.0},
            [
                "unknown scene key 'membrane.spontaneous_curvatur' "
                "(did you mean 'membrane.spontaneous_curvature'?)"
            ],
        ),
        (
            {"membrane__area__constrant": "penalty", "membrane__area__stiffness": 1.0},
            ["unknown scene key 'membrane.area.constrant' (did you mean 'membrane.area.constraint'?)"],
        ),
        (
            {"membrane__volume__targt": -10.0},
            ["unknown scene key 'membrane.volume.targt' (did you mean 'membrane.volume.target'?)"],
        ),
        (
            {"shape__radius": None, "shape__radus": 1.5},
            [
                "unknown scene key 'shape.radus' (did you mean 'shape.radius'?) in [shape]; "
                "allowed here: center, kind, radius"
            ],
        ),
        (
            {"shape__kind": None, "shape__knd": "sphere"},
            ["unknown scene key 'shape.knd' (did you mean 'shape.kind'?)"],
        ),
        (
            {"shape__major": 2.0},
            ["unknown scene key 'shape.major' in [shape]; allowed here: center, kind, radius"],
        ),
        (
            {"fluid__model": "prescribed", "flow__kind": "jet", "flow__amplitud": 3.0},
            ["unknown scene key 'flow.amplitud' (did you mean 'flow.amplitude'?)"],
        ),
        (
            {"backend__name": None, "backend__nmae": "phasefield"},
            ["unknown scene key 'backend.nmae' (did you mean 'backend.name'?)"],
        ),
        (
            {"phasefield__mobilty": 1e-3},
            ["unknown scene key 'phasefield.mobilty' (did you mean 'phasefield.mobility'?)"],
        ),
        ({"levelset__cfll": 0.1}, ["unknown scene key 'levelset.cfll' (did you mean 'levelset.cfl'?)"]),
        ({"outflow__axs": "z"}, ["unknown scene key 'outflow.axs' (did you mean 'outflow.axis'?)"]),
        (
            {"output__mesh_evry": 2},
            ["unknown scene key 'output.mesh_evry' (did you mean 'output.mesh_every'?)"],
        ),
        ({"numerics__thread": 2}, ["unknown scene key 'numerics.thread' (did you mean 'numerics.threads'?)"]),
        ({"time__foo": 1, "time__bar": 2}, ["unknown scene keys 'time.bar', 'time.foo' in [time]"]),
    ],
)
def test_unknown_keys_are_named_first(changes, fragments):
    """Every table names its unknown keys first, with a suggestion where one is close."""
    check_rejects(base(**changes), *fragments)


def test_unknown_key_messages_quote_what_is_allowed():
    """The message lists the allowed keys and does not stop at the missing one."""
    message = check_rejects(base(time__t_ned=1.0, time__t_end=None),
                            "allowed here: cfl, coupling, dt, dt_max, dt_min,")
    assert "missing" not in message
    assert re.search(r"did you mean 'time\.t_end'\?", message)


# --- Part B.5: other accepted-but-wrong values ------------------------------------------------


@pytest.mark.parametrize(
    "changes, fragments",
    [
        ({"phasefield__mobility": "fast"}, ["'phasefield.mobility' = 'fast'", "must be a number"]),
        (
            {"phasefield__constraint_projection": 1},
            ["'phasefield.constraint_projection' = 1", "must be a boolean"],
        ),
        (
            {"phasefield__interface_width_cells": True},
            ["'phasefield.interface_width_cells' = True", "must be a number"],
        ),
        (
            {"phasefield__interface_width": 0.9, "phasefield__interface_width_cells": 2.5},
            ["'phasefield.interface_width' = 0.9", "'phasefield.interface_width_cells' = 2.5", "not both"],
        ),
        (
            {"backend__name": "levelset", "levelset__reinitialize_every": 2.5},
            ["'levelset.reinitialize_every' = 2.5", "must be an integer"],
        ),
        ({"backend__name": "levelset", "levelset__energy": 3}, ["'levelset.energy' = 3", "must be a string"]),
    ],
)
def test_backend_values_are_typed_at_load(changes, fragments):
    """Backend values must have their keyword's type; exclusive keywords are not both given."""
    check_rejects(base(**changes), *fragments)


# --- Part C: the remaining semantic checks (and the load-time checks that keep bad input fast) --------------


def test_backend_configs_declare_the_constructors_keywords():
    """Each backend's configuration class declares exactly its constructor's keywords, with the same defaults.

    A scene's table is validated from the declaration, before the backend is imported, and a
    keyword the constructor adds must be declared.
    """
    import dataclasses
    import importlib
    import inspect

    from eulerian_vesicle.model.backend import BACKENDS, backend_spec

    for name in BACKENDS:
        spec = backend_spec(name)
        module, cls = spec.target.split(":")
        real = getattr(importlib.import_module(module), cls)
        expected = {p: v.default for p, v in inspect.signature(real.__init__).parameters.items()
                    if p not in ("self", "grid", "transform", "physics")}
        declared = {f.name: f.default for f in dataclasses.fields(spec.config)}
        assert declared == expected, name


#: (backend, key, a value the rule refuses, the value at the rule's edge that it accepts)
RANGE_CASES = [
    ("phasefield", "mobility", 0.0, 1e-6),
    ("phasefield", "stabilization", 0.99, 1.0),
    ("phasefield", "sav_relaxation", 1.01, 1.0),
    ("phasefield", "scheme", "etd3", "etd2"),
    ("phasefield", "volume_functional", "ball", "bulk"),
    ("levelset", "localization_half_width_cells", 0.0, 0.5),
    ("levelset", "localization_power", 0, 1),
    ("levelset", "gradient_regularization", -1e-3, 0.0),
    ("levelset", "filter", "gauss", "none"),
    ("levelset", "filter_order", 1, 2),
    ("levelset", "filter_strength", 0.0, 1.0),
    ("levelset", "profile_width_cells", 0.0, 3.0),
    ("levelset", "reinitialize_every", -1, 0),
    ("levelset", "reinitialization_tolerance", -0.1, 0.0),
    ("levelset", "reinitialization", "fast-marching", "closest-point"),
    ("levelset", "energy", "global", "all-levels"),
    ("levelset", "bending_stabilization", "implicit", "none"),
]


@pytest.mark.parametrize("backend, key, bad, good", RANGE_CASES, ids=[f"{c[0]}.{c[1]}" for c in RANGE_CASES])
def test_backend_ranges_at_load_agree_with_the_backends(backend, key, bad, good, transform_factory):
    """Each load-time rule refuses what the backend refuses and accepts its edge.

    The load-time rules are those of the backend's configuration class.
    """
    from eulerian_vesicle.model.backend import BackendConfigError, make_backend

    doc = base(backend__name=backend, **{f"{backend}__{key}": bad})
    check_rejects(doc, f"'{backend}.{key}' = {bad!r}")
    good_scene = _loads(base(backend__name=backend, **{f"{backend}__{key}": good}))
    grid = Grid((N,) * 3, (2 * math.pi,) * 3)
    T = transform_factory((N,) * 3)
    with pytest.raises(BackendConfigError):
        make_backend(backend, grid, T, good_scene.membrane, {**good_scene.backend.params, key: bad})
    make_backend(backend, grid, T, good_scene.membrane, good_scene.backend.params)


@pytest.mark.parametrize("changes, fragments", [
    ({"name": "../../etc"}, ["'name' = '../../etc'", "runs/<name>-<backend>"]),
    ({"name": "a/b"}, ["'name' = 'a/b'"]),
    ({"name": ""}, ["'name' = ''"]),
    ({"name": ".hidden"}, ["'name' = '.hidden'"]),
    ({"grid__length": 1e300}, ["'grid.length'", "1e+12"]),
    ({"grid__length": 1e-20}, ["'grid.length'"]),
    ({"time__dt": 1e-12}, ["'time.dt' = 1e-12", "1e+11 steps", "at most 1e+09"]),
    ({"time__output_interval": 1e-7, "time__dt": 1e-7}, ["'time.output_interval' = 1e-07", "outputs"]),
    ({"time__dt": None, "time__cfl": 0.1, "time__dt_max": 1e-12}, ["'time.dt_max' = 1e-12", "steps"]),
    ({"numerics__threads": 5000}, ["'numerics.threads' = 5000", "<= 1024"]),
    ({"membrane__spontaneous_curvature": 3.0}, ["'membrane.spontaneous_curvature' = 3.0", "|κ| h < 1"]),
    ({"phasefield__cfl": 0.25}, ["'phasefield.cfl' = 0.25", "0.2303", "Adams-Bashforth 3"]),
    ({"backend__name": "levelset", "membrane__spontaneous_curvature": 0.5},
     ["'membrane.spontaneous_curvature' = 0.5", "must be 0 with the level set"]),
    ({"backend__name": "levelset", "fluid__model": "prescribed", "flow__kind": "shear", "levelset__cfl": 1.5},
     ["'levelset.cfl' = 1.5", "must be > 0 and <= 1"]),
])
def test_values_a_run_cannot_use(changes, fragments):
    check_rejects(base(**changes), *fragments)


def test_edges_that_load():
    """The edges of the rules above load: a name from a file stem with spaces is made safe."""
    assert _loads(base(name="disc_in_jet-2.v1+x")).name == "disc_in_jet-2.v1+x"
    assert _loads(base(membrane__spontaneous_curvature=2.0)).membrane.spontaneous_curvature == 2.0
    assert _loads(base(phasefield__cfl=0.23)).backend.params["cfl"] == 0.23
    assert _loads(base(phasefield__scheme="etd2", phasefield__cfl=0.2)).backend.params["cfl"] == 0.2
    with pytest.warns(SceneWarning, match="'phasefield.cfl' = 0.3"):
        parse_scene(base(phasefield__scheme="etd2", phasefield__cfl=0.3))
    assert parse_scene(base(), origin="/tmp/my scene (2).toml").name == "my_scene__2_"


def test_per_backend_time_table():
    """``[time.<backend>]`` sets the running backend's step numerics; an override of a common key wins.

    The shipped paper scene runs the level set in the coupled ETDRK4 step and the phase
    field in the default one; the resolved scene keeps the merged table only.
    """
    from eulerian_vesicle.run.scene import BACKEND_TIME_KEYS

    pf = load_scene("disc_in_jet_outflow")
    ls = load_scene("disc_in_jet_outflow", backend="levelset")
    assert (pf.time.scheme, pf.time.cfl) == ("etd3", 0.2)
    assert (ls.time.scheme, ls.time.cfl) == ("etdrk4", 0.8)
    assert not any(isinstance(v, dict) for v in ls.raw["time"].values())
    assert parse_scene(ls.raw).time == ls.time  # the resolved scene reads back as an equal one
    over = load_scene("disc_in_jet_outflow", backend="levelset", overrides=["time.cfl=0.1"])
    assert (over.time.scheme, over.time.cfl) == ("etdrk4", 0.1)
    assert "cfl" in BACKEND_TIME_KEYS and "t_end" not in BACKEND_TIME_KEYS
    with pytest.raises(SceneError, match=r"\[time\.levelst\]"):
        load_scene("disc_in_jet_outflow", overrides=["time.levelst.cfl=0.5"])
    with pytest.raises(SceneError, match="time.levelset.t_end"):
        load_scene("disc_in_jet_outflow", overrides=["time.levelset.t_end=1.0"])
