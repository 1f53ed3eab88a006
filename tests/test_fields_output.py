"""The fields observer: VTK image data that ParaView opens, read back here.

The ``.vti`` files are parsed by hand (the XML head with ElementTree, the raw appended
blocks by their offsets), independently of the writer, and with VTK's own reader where
the ``vtk`` package is installed.
"""

import csv
import xml.etree.ElementTree as ET

import numpy as np
import pytest

from eulerian_vesicle.run import Simulation
from eulerian_vesicle.run.scene import SceneError, load_scene
from eulerian_vesicle.run.vtk import write_vti

OVERRIDES = ["grid.n=16", 'numerics.planner="FFTW_ESTIMATE"', "time.t_end=0.1", "time.output_interval=0.02",
             "output.fields_every=2", "output.ply=false"]


def read_vti(path):
    """Parse a ``.vti`` file with raw appended data: ``(image attributes, {name: array})``.

    Arrays come back indexed ``[i, j, k]`` (``x`` first), vectors as ``(c, nx, ny, nz)``.
    """
    data = path.read_bytes()
    start = data.index(b"<AppendedData")
    head = ET.fromstring(data[:start] + b"</VTKFile>")
    assert head.get("type") == "ImageData" and head.get("byte_order") == "LittleEndian"
    assert head.get("header_type") == "UInt64"
    image = head.find("ImageData")
    extent = [int(v) for v in image.get("WholeExtent").split()]
    shape = tuple(extent[2 * a + 1] - extent[2 * a] + 1 for a in range(3))
    raw = data[data.index(b"_", start) + 1:]
    out = {}
    for arr in image.find("Piece").find("PointData").findall("DataArray"):
        assert arr.get("type") == "Float64" and arr.get("format") == "appended"
        offset, comps = int(arr.get("offset")), int(arr.get("NumberOfComponents"))
        nbytes = int(np.frombuffer(raw[offset:offset + 8], dtype="<u8")[0])
        values = np.frombuffer(raw[offset + 8:offset + 8 + nbytes], dtype="<f8")
        assert values.size == comps * np.prod(shape)
        # x fastest, the components of a point together
        values = values.reshape(shape[2], shape[1], shape[0], comps)
        values = values.transpose(3, 2, 1, 0)
        out[arr.get("Name")] = values[0] if comps == 1 else values
    assert raw.rstrip().endswith(b"</AppendedData>\n</VTKFile>") or raw.rstrip().endswith(b"</VTKFile>")
    time = image.find("FieldData")
    attrs = {"origin": [float(v) for v in image.get("Origin").split()],
             "spacing": [float(v) for v in image.get("Spacing").split()], "shape": shape,
             "time": None if time is None else float(time.find("DataArray").text)}
    return attrs, out


def read_pvd(path):
    """``[(time, file)]`` of a ``.pvd`` collection."""
    root = ET.parse(path).getroot()
    assert root.get("type") == "Collection"
    return [(float(ds.get("timestep")), ds.get("file")) for ds in root.find("Collection").findall("DataSet")]


def test_write_vti_layout(tmp_path):
    """``x`` varies fastest, vector components are interleaved, and geometry is kept."""
    i, j, k = np.meshgrid(np.arange(4), np.arange(3), np.arange(2), indexing="ij")
    scalar = i + 10.0 * j + 100.0 * k
    vector = np.stack([scalar, -scalar, scalar + 0.5])
    path = write_vti(tmp_path / "a.vti", {"s": scalar, "v": vector}, (0.5, 0.25, 2.0), (-1.0, -0.5, -2.0),
                     time=0.125)
    attrs, arrays = read_vti(path)
    assert attrs == {"origin": [-1.0, -0.5, -2.0], "spacing": [0.5, 0.25, 2.0], "shape": (4, 3, 2),
                     "time": 0.125}
    assert np.array_equal(arrays["s"], scalar) and np.array_equal(arrays["v"], vector)
    raw = path.read_bytes()
    first = raw[raw.index(b"_", raw.index(b"<AppendedData")) + 1:]
    assert np.array_equal(np.frombuffer(first[8:8 + 5 * 8], dtype="<f8"), [0, 1, 2, 3, 10])  # x first
    with pytest.raises(ValueError):
        write_vti(tmp_path / "b.vti", {"s": scalar, "bad": np.zeros((2, 2, 2))}, (1, 1, 1), (0, 0, 0))


def test_fields_observer_writes_what_the_state_holds(tmp_path):
    """Write every second output of a coupled run as the simulation holds it.

    The indicator and the velocity on the grid's nodes; the collection lists their times.
    """
    d = tmp_path / "run"
    result = Simulation(load_scene("sphere_at_rest", overrides=OVERRIDES), d, quiet=True).run()
    assert result.status == "completed" and result.steps == 10
    with open(d / "diagnostics.csv", newline="") as fh:
        times = [float(r["t"]) for r in csv.DictReader(fh)]
    entries = read_pvd(d / "fields.pvd")
    assert [t for t, _ in entries] == times[::2] and len(entries) == 3
    assert [f for _, f in entries] == [f"fields/fields_{s:07d}.vti" for s in (0, 4, 8)]
    sim = Simulation(load_scene("sphere_at_rest", overrides=OVERRIDES))
    sim.advance_to(times[4])
    attrs, arrays = read_vti(d / entries[2][1])
    g = sim.assembly.grid
    assert attrs["shape"] == g.shape and attrs["time"] == pytest.approx(times[4], rel=1e-15)
    assert attrs["origin"] == list(g.origin) and attrs["spacing"] == list(g.spacing)
    assert set(arrays) == {"indicator", "velocity"}  # no fluid model here has a pressure
    np.testing.assert_array_equal(arrays["indicator"], sim.assembly.backend.indicator(sim.state.interface))
    np.testing.assert_array_equal(arrays["velocity"], sim.state.fluid.u)
    assert np.abs(arrays["velocity"]).max() > 0


def test_fields_without_an_interface_or_without_a_fluid(tmp_path):
    """A fluid-only run writes the velocity alone; a run without a fluid, the indicator alone."""
    tg = load_scene("taylor_green", overrides=["grid.n=16", "time.t_end=0.2", "time.output_interval=0.1",
                                               "output.fields_every=1"])
    tg = Simulation(tg, tmp_path / "tg", quiet=True)
    assert tg.run().status == "completed"
    assert len(read_pvd(tmp_path / "tg" / "fields.pvd")) == 3
    assert set(read_vti(tmp_path / "tg" / "fields" / "fields_0000000.vti")[1]) == {"velocity"}
    el = load_scene("ellipsoid_relaxation", overrides=["grid.n=16", "time.t_end=0.02",
                                                       "time.output_interval=0.01", "output.fields_every=1"])
    el = Simulation(el, tmp_path / "el", quiet=True)
    assert el.run().status == "completed"
    assert set(read_vti(tmp_path / "el" / "fields" / "fields_0000000.vti")[1]) == {"indicator"}


def test_fields_are_off_by_default_and_validated(tmp_path):
    """No ``fields_every`` key, no fields; a negative one is refused."""
    scene = load_scene("sphere_at_rest", overrides=[*OVERRIDES[:4], "time.t_end=0.02"])
    assert scene.output.fields_every == 0
    Simulation(scene, tmp_path / "run", quiet=True).run()
    assert not (tmp_path / "run" / "fields").exists() and not (tmp_path / "run" / "fields.pvd").exists()
    with pytest.raises(SceneError, match=r"'output.fields_every' = -1: must be >= 0"):
        load_scene("sphere_at_rest", overrides=["output.fields_every=-1"])


def test_vtk_reads_the_fields(tmp_path):
    """VTK's own XML reader opens the files the observer writes."""
    pytest.importorskip("vtkmodules.vtkIOXML")
    from vtkmodules.util.numpy_support import vtk_to_numpy
    from vtkmodules.vtkIOXML import vtkXMLImageDataReader

    i, j, k = np.meshgrid(np.arange(5), np.arange(4), np.arange(3), indexing="ij")
    scalar = np.sin(i + 2.0 * j - k)
    vector = np.stack([scalar, 2 * scalar, i + 0.0])
    path = write_vti(tmp_path / "a.vti", {"indicator": scalar, "velocity": vector}, (0.5, 0.25, 2.0),
                     (-1.0, -0.5, -2.0), time=0.3)
    reader = vtkXMLImageDataReader()
    reader.SetFileName(str(path))
    reader.Update()
    image = reader.GetOutput()
    assert image.GetDimensions() == (5, 4, 3)
    assert image.GetOrigin() == (-1.0, -0.5, -2.0) and image.GetSpacing() == (0.5, 0.25, 2.0)
    pd = image.GetPointData()
    got = vtk_to_numpy(pd.GetArray("indicator")).reshape(3, 4, 5).transpose(2, 1, 0)
    np.testing.assert_array_equal(got, scalar)
    got = vtk_to_numpy(pd.GetArray("velocity")).reshape(3, 4, 5, 3).transpose(3, 2, 1, 0)
    np.testing.assert_array_equal(got, vector)
    assert pd.GetScalars().GetName() == "indicator" and pd.GetVectors().GetName() == "velocity"
    assert vtk_to_numpy(image.GetFieldData().GetArray("TimeValue"))[0] == 0.3
    # and a whole run's file
    d = tmp_path / "run"
    Simulation(load_scene("sphere_at_rest", overrides=OVERRIDES), d, quiet=True).run()
    reader.SetFileName(str(d / "fields" / "fields_0000004.vti"))
    reader.Update()
    ours = read_vti(d / "fields" / "fields_0000004.vti")[1]
    got = vtk_to_numpy(reader.GetOutput().GetPointData().GetArray("velocity")).reshape(16, 16, 16, 3)
    np.testing.assert_array_equal(got.transpose(3, 2, 1, 0), ours["velocity"])
