"""The registry of the interface energy's terms: docs, CSV header and backends agree with it."""

from __future__ import annotations

import csv
import math
import subprocess
import sys
import warnings
from pathlib import Path

import pytest

from eulerian_vesicle.model import energy_terms as et
from eulerian_vesicle.run import Simulation
from eulerian_vesicle.run.columns import DIAGNOSTIC_COLUMNS
from eulerian_vesicle.run.scene import SceneWarning, load_scene

DOCS = Path(__file__).resolve().parent.parent / "docs" / "run_directory.md"

#: Small configurations that between them produce every term (and the multiplier case,
#: which produces none but the bending energy).
CONFIGURATIONS = {
    "phasefield, SAV, penalties": ("disc_in_jet", ['backend.name="phasefield"']),
    "phasefield, ETD2, penalties": ("disc_in_jet", ['backend.name="phasefield"', 'phasefield.scheme="etd2"']),
    "phasefield, energy-stable coupling": ("disc_in_jet", ['backend.name="phasefield"',
                                                           'time.coupling="energy-stable"']),
    "phasefield, multipliers": ("ellipsoid_relaxation", []),
    "levelset, penalties": ("disc_in_jet", ['backend.name="levelset"']),
    "levelset, multipliers": ("ellipsoid_relaxation", ['backend.name="levelset"']),
    "levelset, no stabilization": ("disc_in_jet", ['backend.name="levelset"',
                                                   'levelset.bending_stabilization="none"']),
}
#: Declared terms that no configuration above need produce: the level set's stabilized
#: bending step names ``bending_stabilization`` in its docstring and returned it while
#: being rewritten; drop it here and from the registry if it settles without one.
OPTIONAL = {"bending_stabilization"}
SMALL = ["grid.n=24", 'numerics.planner="FFTW_ESTIMATE"', "numerics.threads=1"]


def _scene(name, overrides, extra=()):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", SceneWarning)
        return load_scene(name, overrides=[*SMALL, *overrides, *extra])


def _level0_terms(name, overrides):
    sim = Simulation(_scene(name, overrides))
    return dict(sim.assembly.coupling.record(sim.state).interface_energy)


def test_docs_table_is_the_registry():
    """``docs/run_directory.md`` holds the registry's rendering, verbatim."""
    text = DOCS.read_text()
    assert et.docs_block() in text, (
        "run `python -m eulerian_vesicle.model.energy_terms` to regenerate the table"
    )
    assert text.count(et.DOCS_BEGIN) == 1 and text.count(et.DOCS_END) == 1
    for t in et.ENERGY_TERMS:
        assert f"| `{t.column}` | `{t.name}` |" in text


def test_update_docs_rewrites_a_stale_block(tmp_path):
    """An edited block is put back; an up-to-date one is left alone; a file without one is refused."""
    path = tmp_path / "run_directory.md"
    path.write_text(f"intro\n{et.DOCS_BEGIN}\n| stale |\n{et.DOCS_END}\noutro\n")
    assert et.update_docs(path) is True
    assert path.read_text() == f"intro\n{et.docs_block()}\noutro\n"
    assert et.update_docs(path) is False
    path.write_text("no block\n")
    with pytest.raises(ValueError, match="holds no block"):
        et.update_docs(path)


def test_csv_header_has_one_column_per_term_after_the_total():
    """The term columns follow ``interface_energy`` in the registry's order, each once."""
    i = DIAGNOSTIC_COLUMNS.index("interface_energy")
    n = len(et.ENERGY_TERMS)
    assert DIAGNOSTIC_COLUMNS[i + 1:i + 1 + n] == et.ENERGY_COLUMNS
    assert len(set(DIAGNOSTIC_COLUMNS)) == len(DIAGNOSTIC_COLUMNS)
    assert all(t.unit and t.meaning and t.label for t in et.ENERGY_TERMS)


def test_every_term_a_backend_returns_is_registered():
    """Each backend (and the energy-stable coupling) names only declared terms.

    And every declared term is named by one of them (no stale declaration).
    """
    seen = {}
    for label, (name, overrides) in CONFIGURATIONS.items():
        terms = _level0_terms(name, overrides)
        assert "bending" in terms, label
        assert et.unregistered(terms) == [], f"{label}: undeclared terms {et.unregistered(terms)}"
        for k in terms:
            seen.setdefault(k, []).append(label)
    declared = {t.name for t in et.ENERGY_TERMS}
    assert declared - OPTIONAL <= set(seen) <= declared
    assert seen["exchange_auxiliary"] == ["phasefield, energy-stable coupling"]
    assert "levelset, penalties" in seen["area_penalty"] and "levelset, penalties" in seen["volume_penalty"]
    assert "levelset, no stabilization" not in seen.get("bending_stabilization", [])
    assert not any(lab.endswith("multipliers") for k in ("area_penalty", "volume_penalty") for lab in seen[k])


def test_term_columns_and_lookup():
    """Declared names map to their columns; undeclared ones are left out and listed."""
    cols = et.term_columns({"bending": 2.0, "area_penalty": 0.5, "made_up": 1.0})
    assert cols == {"energy_bending": 2.0, "energy_area_penalty": 0.5}
    assert et.unregistered({"bending": 1.0, "made_up": 1.0}) == ["made_up"]
    assert et.term("sav_auxiliary").column == "energy_sav_auxiliary"
    with pytest.raises(KeyError, match="not declared"):
        et.term("made_up")


@pytest.mark.parametrize("backend", ["phasefield", "levelset"])
def test_diagnostics_rows_hold_the_terms(backend, tmp_path):
    """A run's rows: the term columns sum to ``interface_energy``; absent terms are empty."""
    short = ["time.t_end=0.0004", "time.output_interval=0.0002", "output.mesh_every=0", "output.ply=false"]
    scene = _scene("disc_in_jet", [f'backend.name="{backend}"'], short)
    assert Simulation(scene, tmp_path / "run", quiet=True).run().status == "completed"
    with open(tmp_path / "run" / "diagnostics.csv", newline="") as fh:
        rows = list(csv.DictReader(fh))
    assert tuple(rows[0]) == DIAGNOSTIC_COLUMNS and len(rows) == 3
    # the columns of the terms the backend names (penalties on both, the SAV auxiliary for
    # the phase field's default scheme, the stabilization term for the level set's)
    present = {et.term(k).column for k in _level0_terms("disc_in_jet", [f'backend.name="{backend}"'])}
    assert {"energy_bending", "energy_area_penalty", "energy_volume_penalty"} <= present
    assert ("energy_sav_auxiliary" in present) == (backend == "phasefield")
    for r in rows:
        assert {c for c in et.ENERGY_COLUMNS if r[c] != ""} == present
        total = sum(float(r[c]) for c in present)
        assert total == pytest.approx(float(r["interface_energy"]), rel=1e-13, abs=1e-13)
        assert math.isfinite(float(r["energy_bending"])) and float(r["energy_bending"]) > 0


def test_registry_is_light_to_import():
    """Importing the registry loads neither numpy nor the rest of the package."""
    code = ("import sys, eulerian_vesicle.model.energy_terms; "
            "heavy = [m for m in ('numpy', 'eulerian_vesicle.storage', 'eulerian_vesicle.run.scene') "
            "if m in sys.modules]; "
            "print(heavy); sys.exit(1 if heavy else 0)")
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert proc.returncode == 0, proc.stdout + proc.stderr
