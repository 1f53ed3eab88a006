"""Every study runs with ``--quick`` and writes its CSV, PNG and summary (so none rots).

The comparison studies are ``studies/*.py``, the per-backend calibrations
``studies/calibration/*.py``; ``_common.py`` and ``make_readme.py`` are not studies.
"""

import subprocess
import sys
from pathlib import Path

import pytest

STUDIES = Path(__file__).resolve().parent.parent / "studies"
SCRIPTS = sorted(p for folder in (STUDIES, STUDIES / "calibration") for p in folder.glob("*.py")
                 if not p.name.startswith("_") and p.name != "make_readme.py")


def test_the_studies_are_found():
    """Both folders are searched: the comparison of the paper's scene and a calibration are among them."""
    names = {p.relative_to(STUDIES).as_posix() for p in SCRIPTS}
    assert {"paper_scene.py", "calibration/phasefield_stability.py",
            "calibration/levelset_stability.py"} <= names
    assert "phasefield_paper_scene.py" not in names


@pytest.mark.parametrize("script", SCRIPTS, ids=lambda p: p.relative_to(STUDIES).with_suffix("").as_posix())
def test_study_quick(script, tmp_path):
    """The study completes with ``--quick`` and writes a CSV, a figure and its summary."""
    out = tmp_path / script.stem
    proc = subprocess.run([sys.executable, str(script), "--out", str(out), "--quick"],
                          capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert list(out.glob("*.csv")), "no CSV written"
    pngs = list(out.glob("*.png"))
    assert pngs and all(p.stat().st_size > 1000 for p in pngs), "no figure written"
    summary = out / "summary.md"
    assert summary.exists() and "Regenerate with" in summary.read_text()


def test_speed_accuracy_stabilization_quick(tmp_path):
    """``speed_accuracy.py --stabilization --quick`` runs every step; it writes a table, figure, summary."""
    out = tmp_path / "stabilization"
    proc = subprocess.run([sys.executable, str(STUDIES / "speed_accuracy.py"), "--stabilization", "--quick",
                           "--out", str(out)], capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr[-3000:]
    rows = (out / "stabilization.csv").read_text().splitlines()
    assert len(rows) == 1 + 9 and all(",completed," in r for r in rows[1:])
    assert (out / "stabilization.png").stat().st_size > 1000
    assert "Regenerate with" in (out / "summary.md").read_text()
