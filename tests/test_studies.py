"""Every study runs with ``--quick`` and writes its CSV, PNG and summary (so none rots)."""

import subprocess
import sys
from pathlib import Path

import pytest

STUDIES = Path(__file__).resolve().parent.parent / "studies"
SCRIPTS = sorted(p for p in STUDIES.glob("*.py") if not p.name.startswith("_") and p.name != "make_readme.py")


@pytest.mark.parametrize("script", SCRIPTS, ids=lambda p: p.stem)
def test_study_quick(script, tmp_path):
    out = tmp_path / script.stem
    proc = subprocess.run([sys.executable, str(script), "--out", str(out), "--quick"],
                          capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert list(out.glob("*.csv")), "no CSV written"
    pngs = list(out.glob("*.png"))
    assert pngs and all(p.stat().st_size > 1000 for p in pngs), "no figure written"
    summary = out / "summary.md"
    assert summary.exists() and "Regenerate with" in summary.read_text()
