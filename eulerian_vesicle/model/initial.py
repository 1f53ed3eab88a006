"""Initial shapes (as signed distances) and initial or prescribed velocity fields.

Velocity fields are periodic and divergence-free on the box ``[-L/2, L/2)^3``:

``zero``
    ``u = 0``.
``jet``
    The paper's jet (§3): ``u = (0, 0, A exp(−s (x² + y²)))``, ``A = 50π``,
    ``s = 48/π²`` by default (its width, ``π/√48 ≈ 0.45``, is far below the box, so
    the Gaussian is periodic to round-off on the default box).
``shear``
    A periodic shear ``u_x = (rate L_y/2π) sin(2π y/L_y)``: rate ``rate`` at ``y = 0``
    (a linear shear is not periodic).
``extension``
    A periodic planar strain, the 2D Taylor–Green cell
    ``u = (rate/k)(sin kx cos ky, −cos kx sin ky, 0)``, ``k = 2π/L``, which is
    ``rate·(x, −y, 0)`` near the origin: stretching along x, compression along y.
``taylor-green``
    ``u = A (sin x cos y cos z, −cos x sin y cos z, 0)`` scaled to the box.
"""

from __future__ import annotations

import functools
import math
from typing import Any, Callable, Mapping

import numpy as np
from scipy import optimize

from ..numerics.grid import Grid
from . import shapes

__all__ = ["velocity_field", "initial_distance", "read_field_file", "disc_semi_axes", "oblate_area",
           "distance_from_phase", "helfrich_shape"]

#: Symmetry-axis names of a ``helfrich`` shape → coordinate index.
AXIS_INDEX = {"x": 0, "y": 1, "z": 2}
#: Helfrich minima kept by :func:`helfrich_shape` (a study loads a few per grid; the
#: scene check and the initial field then share one solve).
HELFRICH_CACHE_SIZE = 32

#: ``distance_from_phase`` clips ``φ`` to ``±(1 − PHASE_CLIP)`` before inverting the
#: profile (``artanh(±1)`` is infinite, and a stored tanh rounds to ``±1`` a few widths
#: out): the recovered distance saturates at ``±√2 ε artanh(1 − PHASE_CLIP)`` (≈ 10.3 ε),
#: far beyond the profiles both backends rebuild from it.  The scene module documents
#: the same value (``eulerian_vesicle.run.scene.PHASE_CLIP``).
PHASE_CLIP = 1e-6


def velocity_field(kind: str, params: Mapping[str, Any], grid: Grid) -> np.ndarray:
    """Return the velocity ``(3, *grid.local_shape)`` of a scene's ``[flow]`` table (this process's part)."""
    x, y, z = grid.coords
    zeros = np.zeros(grid.local_shape)
    kx, ky, kz = (2 * math.pi / length for length in grid.lengths)
    if kind == "zero":
        return np.zeros((3, *grid.local_shape))
    if kind == "jet":
        w = params["amplitude"] * np.exp(-params["sharpness"] * (x**2 + y**2)) + 0 * z
        return np.stack([zeros, zeros, w])
    if kind == "shear":
        ux = params["rate"] / ky * np.sin(ky * y) + 0 * x + 0 * z
        return np.stack([ux, zeros, zeros])
    if kind == "extension":
        r = params["rate"]
        ux = r / kx * np.sin(kx * x) * np.cos(ky * y) + 0 * z
        uy = -r / ky * np.cos(kx * x) * np.sin(ky * y) + 0 * z
        return np.stack([ux, uy, zeros])
    if kind == "taylor-green":
        a = params["amplitude"]
        ux = a * np.sin(kx * x) * np.cos(ky * y) * np.cos(kz * z)
        uy = -a * (kx / ky) * np.cos(kx * x) * np.sin(ky * y) * np.cos(kz * z)
        return np.stack([ux, uy, zeros + 0 * ux])
    raise ValueError(f"flow kind {kind!r} is unknown")


def oblate_area(a: float, c: float) -> float:
    """Area of the spheroid with equatorial semi-axis ``a`` and polar ``c`` (closed form)."""
    if abs(a - c) < 1e-12 * a:
        return 4 * math.pi * a * a
    if c < a:
        e = math.sqrt(1 - (c / a) ** 2)
        return 2 * math.pi * a * a * (1 + (1 - e * e) / e * math.atanh(e))
    e = math.sqrt(1 - (a / c) ** 2)
    return 2 * math.pi * a * a * (1 + c / (a * e) * math.asin(e))


def disc_semi_axes(area: float, volume: float) -> tuple[float, float]:
    """Semi-axes ``(a, c)``, ``c ≤ a``, of the oblate spheroid with this area and volume.

    Raises ``ValueError`` if the reduced volume ``v = V/((4π/3) R0³)``,
    ``R0 = √(A/4π)``, is not in ``(0, 1]`` (no spheroid has it).
    """
    if not (area > 0 and volume > 0):
        raise ValueError(f"area and volume must be > 0, got {area!r}, {volume!r}")
    r0 = math.sqrt(area / (4 * math.pi))
    v = volume / (4 * math.pi / 3 * r0**3)
    if v > 1 + 1e-12:
        raise ValueError(f"reduced volume {v:.4g} > 1: no surface has this area and volume")
    if v >= 1 - 1e-12:
        return r0, r0

    def residual(ratio: float) -> float:  # ratio = c/a; volume fixes a
        a = (volume / (4 * math.pi / 3 * ratio)) ** (1 / 3)
        return oblate_area(a, ratio * a) - area

    ratio = optimize.brentq(residual, 1e-6, 1.0 - 1e-12, xtol=1e-15, rtol=1e-15)
    a = (volume / (4 * math.pi / 3 * ratio)) ** (1 / 3)
    return a, ratio * a


def distance_from_phase(phi: np.ndarray, width: float, clip: float = PHASE_CLIP) -> np.ndarray:
    """Invert the phase-field profile: ``d = √2 ε artanh(φ)``, ``ε = width``.

    ``φ = tanh(d/(√2 ε))`` is :func:`eulerian_vesicle.model.shapes.tanh_profile` (positive
    inside).  ``φ`` is clipped to ``±(1 − clip)`` first, so
    ``|d| ≤ √2 ε artanh(1 − clip)``; inside that band the inversion is exact up to
    round-off, ``δd ≈ √2 ε δφ/(1 − φ²)``.
    """
    if not (width > 0 and math.isfinite(width)):
        raise ValueError(f"width must be > 0 and finite, got {width!r}")
    bound = 1.0 - clip
    return math.sqrt(2.0) * float(width) * np.arctanh(np.clip(np.asarray(phi, dtype=float), -bound, bound))


@functools.lru_cache(maxsize=HELFRICH_CACHE_SIZE)
def helfrich_shape(branch: str, reduced_volume: float, area: float):
    """Return the axisymmetric Helfrich minimum of a ``[shape] kind = "helfrich"`` (cached).

    :func:`eulerian_vesicle.model.axisymmetric.solve_shape` at the default number of modes:
    the minimum of ``E = ∫ ½ H² dA`` (``H = (k1 + k2)/2``) on ``branch`` at reduced volume
    ``v = V/((4π/3) R0³)``, ``R0 = √(A/4π)``, scaled to area ``A`` (length²), volume
    centroid at the origin, symmetry axis along the meridian's ``z``.  Cached because the
    scene's fit-in-box check and the initial field both need it.

    Raises
    ------
    RuntimeError
        If the optimizer finds no minimum on that branch (e.g. a stomatocyte at
        ``v ≳ 0.65``).
    """
    from .axisymmetric import solve_shape

    return solve_shape(float(reduced_volume), branch, area=float(area))


def read_field_file(path, shape: tuple[int, ...]) -> np.ndarray:
    """Read the array ``field`` of an initial-field file (``[shape] kind = "file"``) as floats.

    The scene checked the file when it was loaded (``scene._check_field_file``); this
    read checks again what the run relies on, since the file may have changed since.

    Raises
    ------
    SceneError
        The file is gone, not a pickle-free ``.npz`` holding ``field``, not of real
        numbers, not of the grid's shape, or not finite (the message names the file).
    """
    import zipfile
    import zlib

    from ..errors import SceneError

    where = f"scene key 'shape.path' = {str(path)!r}"
    try:
        with open(path, "rb") as fh, np.load(fh, allow_pickle=False) as data:
            if not isinstance(data, np.lib.npyio.NpzFile) or "field" not in data.files:
                raise SceneError(f"{where}: not a .npz archive holding the array 'field'")
            field = data["field"]
    except SceneError:
        raise
    except FileNotFoundError:
        raise SceneError(f"{where}: the file does not exist (any more)") from None
    except (OSError, ValueError, EOFError, KeyError, zipfile.BadZipFile, zlib.error) as exc:
        raise SceneError(f"{where}: cannot be read as .npz without pickle ({exc})") from None
    if field.dtype.kind not in "iuf":
        raise SceneError(f"{where}: 'field' has dtype {field.dtype}; it must hold real numbers")
    if field.shape != tuple(shape):
        raise SceneError(f"{where}: 'field' has shape {field.shape}, the grid is {tuple(shape)}")
    field = np.array(field, dtype=float)
    if not np.all(np.isfinite(field)):
        raise SceneError(f"{where}: 'field' holds NaN or infinite values")
    return field


def initial_distance(kind: str, params: Mapping[str, Any], grid: Grid) -> np.ndarray:
    """Signed distance (positive inside) of a scene's ``[shape]`` on the periodic grid.

    Each shape is evaluated with minimum-image coordinates about its centre, so it may
    cross the box boundary.  A ``file`` holds the array ``field``: a signed distance
    (``params["field"] = "distance"``, the default) or a phase field (``"phase"``,
    converted by :func:`distance_from_phase` with ``params["width"]``).  A ``helfrich``
    shape is the signed distance of :func:`helfrich_shape`, its volume centroid at
    ``center`` and its symmetry axis along ``params["axis"]`` (``"z"`` by default).
    """
    x, y, z = grid.coords
    L = grid.lengths
    c = params.get("center", (0.0, 0.0, 0.0))

    def periodic(fn: Callable, *args: float, center=c) -> np.ndarray:
        image = shapes.periodic_image(x, y, z, L, fn, *args, center=center)
        return np.broadcast_to(image, grid.local_shape).copy()

    if kind == "sphere":
        return periodic(shapes.sphere, params["radius"])
    if kind == "spheroid":
        return periodic(shapes.spheroid, params["equatorial"], params["polar"])
    if kind == "torus":
        return periodic(shapes.torus, params["major"], params["minor"])
    if kind == "disc":
        a, cc = disc_semi_axes(params["area"], params["volume"])
        return periodic(shapes.spheroid, a, cc)
    if kind == "two-spheres":
        offset = np.zeros(3)
        offset[params["axis"]] = params["separation"] / 2
        c0 = np.asarray(c) - offset
        c1 = np.asarray(c) + offset
        return shapes.union(periodic(shapes.sphere, params["radius"], center=c0),
                            periodic(shapes.sphere, params["radius"], center=c1))
    if kind == "helfrich":
        shape = helfrich_shape(params["branch"], params["reduced_volume"], params["area"])
        axis = AXIS_INDEX[params.get("axis", "z")]
        return periodic(lambda px, py, pz: shape.signed_distance(px, py, pz, axis=axis))
    if kind == "file":
        field = read_field_file(params["path"], grid.shape)[grid.decomposition.real_slices(grid.shape)]
        holds = params.get("field", "distance")
        if holds == "distance":
            return field
        if holds == "phase":
            return distance_from_phase(field, params["width"])
        raise ValueError(f"file field {holds!r} is neither 'distance' nor 'phase'")
    raise ValueError(f"shape kind {kind!r} is unknown")
