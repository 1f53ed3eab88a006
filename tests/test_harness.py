"""The study harness: products of variants, parallel runs, reuse by scene hash."""

import time

from eulerian_vesicle.run.harness import Study, scene_hash, variant_grid

FIXED = ["grid.n=16", "time.t_end=0.04", "time.output_interval=0.02", "numerics.planner=FFTW_ESTIMATE",
         "output.ply=false"]


def test_variant_grid_is_the_product():
    vs = variant_grid(
        "sphere_at_rest",
        {"grid.n": [16, 24], "time.dt": [0.01, 0.005], "backend.name": ["phasefield"]},
        fixed=["time.t_end=0.1"],
    )
    assert len(vs) == 4
    assert vs[0].overrides == ("time.t_end=0.1", "grid.n=16", "time.dt=0.01", 'backend.name="phasefield"')
    assert vs[3].label == {"grid.n": 24, "time.dt": 0.005, "backend.name": "phasefield"}


def test_study_runs_in_parallel_and_reuses(tmp_path):
    study = Study(tmp_path / "s", workers=2, quiet=True)
    vs = variant_grid("ellipsoid_relaxation", {"phasefield.mobility": [1e-2, 2e-2]}, fixed=FIXED)
    assert study.run_dir(vs[0]) != study.run_dir(vs[1])
    rows = study.run(vs)
    assert [r["status"] for r in rows] == ["completed", "completed"]
    assert [r["reused"] for r in rows] == [False, False]
    assert rows[0]["steps"] == 4 and rows[0]["wall_time_s"] > 0 and rows[0]["peak_memory_bytes"] > 0
    # the faster mobility relaxes further
    assert float(rows[1]["final_interface_energy"]) < float(rows[0]["final_interface_energy"])
    t0 = time.perf_counter()
    again = study.run(vs)
    assert [r["reused"] for r in again] == [True, True]
    assert time.perf_counter() - t0 < 5
    assert again[0]["final_interface_energy"] == rows[0]["final_interface_energy"]
    path = study.write_table(rows, tmp_path / "s" / "table.csv")
    text = path.read_text().splitlines()
    assert text[0].startswith("phasefield.mobility,run_dir,status") and len(text) == 3
    assert len(Study.diagnostics(rows[0])) == 3


def test_hash_follows_the_resolved_scene():
    assert scene_hash({"a": 1, "b": {"c": 2}}) == scene_hash({"b": {"c": 2}, "a": 1})
    assert scene_hash({"a": 1}) != scene_hash({"a": 2})


def test_a_failing_variant_is_recorded_and_the_others_go_on(tmp_path, monkeypatch):
    """An exception inside one run (a bug, not a blow-up) must not take the study down.

    Its row says "failed" with the error, the other variant completes, and the failed
    one is tried again (not reused) by the next run of the study.
    """
    from eulerian_vesicle.run import simulation

    study = Study(tmp_path / "s", workers=1, quiet=True)
    vs = variant_grid("ellipsoid_relaxation", {"phasefield.mobility": [1e-2, 2e-2]}, fixed=FIXED)
    bad_dir = study.run_dir(vs[0])
    original = simulation.Simulation.run

    def run(self):
        if self.run_dir == bad_dir:
            raise RuntimeError("a bug in the measurement")
        return original(self)

    monkeypatch.setattr(simulation.Simulation, "run", run)
    rows = study.run(vs)
    assert [r["status"] for r in rows] == ["failed", "completed"]
    assert rows[0]["error"] == "RuntimeError: a bug in the measurement"
    assert "a bug in the measurement" in (bad_dir / "summary.json").read_text()
    monkeypatch.setattr(simulation.Simulation, "run", original)
    again = study.run(vs)
    assert (
        [r["status"] for r in again] == ["completed", "completed"]
        and [r["reused"] for r in again] == [False, True]
    )
