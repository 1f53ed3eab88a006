"""Assemble ``studies/README.md`` from the studies' own summaries (no number typed by hand).

Each study writes ``summary.md`` (its findings as computed tables, the machine, the
command that regenerates it) next to its CSV and PNG files under ``studies/results/``;
this script strings them together with links to the figures.

Run: ``python studies/make_readme.py [--results studies/results]``
"""

from __future__ import annotations

import argparse
from pathlib import Path

#: The comparison studies (``studies/*.py``) and their result folders first, then the
#: per-backend calibrations (``studies/calibration/*.py``); other folders follow by name.
ORDER = ["paper_scene", "paper_scene_outflow", "equilibria", "energy_law", "curvature", "topology",
         "speed_accuracy_schemes", "speed_accuracy_relaxation", "speed_accuracy",
         "speed_accuracy_stabilization", "stability",
         "stability_energy_stable", "coupled_step",
         "time_schemes",
         "volume_leak", "phasefield_step_cost", "phasefield_epsilon_bias", "phasefield_stability",
         "levelset_stability"]
#: Where the studies live: the comparisons, then the calibrations.
STUDY_FOLDERS = ("", "calibration")
#: Results whose summary no longer matches the script that would regenerate it, with
#: why; printed under the section's title until the study is rerun at full size.
STALE = {
    "paper_scene": "**Stale**: written by the removed `studies/phasefield_paper_scene.py` (its own driver: "
                   "phase field only, a fixed step at CFL 0.1, the disc matched by Newton at start-up).  "
                   "Rerun `python studies/paper_scene.py` (both backends, the shipped `disc_in_jet`).",
    "paper_scene_outflow": "**Stale**: written by the removed `studies/phasefield_paper_scene.py "
                           "--outflow`.  Rerun `python studies/paper_scene.py --scene disc_in_jet_outflow`.",
    "phasefield_stability": "**Stale**: written before the phase field's default became SAV, by the "
                            "script's earlier hand-built loops; it now runs the scenes through the harness "
                            "(`python studies/calibration/phasefield_stability.py`).",
    "levelset_stability": "**Stale**: written by the script's earlier hand-built loops (noise added to ρ, "
                          "the flow (1, 0.6, 0.3)); it now runs scenes through the harness (noise in the "
                          "distance, the flow along z, the bending stabilization off): "
                          "`python studies/calibration/levelset_stability.py`.",
    "phasefield_epsilon_bias": "The script moved to `studies/calibration/phasefield_epsilon_bias.py` (its "
                               "numbers stand).",
    "speed_accuracy": "Written before the time-scheme axis (every run the default ETD3 step), and before the "
                      "level set's stages, its compiled reinitialization and its tension in the force; "
                      "`speed_accuracy_schemes` has both schemes, at N = 32, 48 against 64³.",
    "phasefield_step_cost": "The script moved to `studies/calibration/phasefield_step_cost.py` (its numbers "
                            "stand).",
}

INTRO = """# Studies: the two backends on the same scenes, measured with the same ruler

Each study is a script here (`--out DIR`, `--quick`): the comparisons of the two
backends in `studies/`, the per-backend calibrations (the step limits and biases a
backend's constants cite) in `studies/calibration/`; they share `studies/_common.py`
(arguments, summaries, one bisection, one fitted exponent, and the runs stopped at given
times).  Every study runs scenes through the run machinery (`eulerian_vesicle.run`,
through the harness or `Simulation.advance_to`) and reads its figures back from the run
directories.  `tests/test_studies.py` runs every one with `--quick`.  The sections below
are the studies' own `summary.md` files, written by the scripts from their results
(tables and figures under `studies/results/`); this page is assembled by
`python studies/make_readme.py`.  A study not yet run at full size says so; a summary
that its script would no longer write says so under its title.

The phase field's defaults changed on 2026-12-16: the time scheme is now the relaxed SAV
step (was ETD2) and the volume functional `∫(3φ − φ³)/2` (was `∫φ`); see
`docs/phasefield.md`.  Summaries written before that date ran the phase field with ETD2
and `∫φ` (reproducing them needs `phasefield.scheme = "etd2"` and
`phasefield.volume_functional = "bulk"` in their phase-field variants); `equilibria`,
`volume_leak` and `phasefield_step_cost` ran with the new defaults.  The paper's scene with every
combination is compared in `docs/phasefield.md` (the hole opens in the same output
interval).
"""


def main() -> None:
    """Assemble the page from the summaries under ``--results``."""
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--results", default=str(Path(__file__).resolve().parent / "results"))
    args = p.parse_args()
    results = Path(args.results)
    parts = [INTRO]
    names = [n for n in ORDER if (results / n).is_dir()] + sorted(
        d.name for d in results.iterdir() if d.is_dir() and d.name not in ORDER) if results.is_dir() else []
    for name in names:
        d = results / name
        summary = d / "summary.md"
        if not summary.exists():
            continue
        text = summary.read_text().strip().splitlines()
        title = text[0].lstrip("# ").strip() if text else name
        body = "\n".join(text[1:])
        figs = "\n".join(f"![{png.stem}](results/{name}/{png.name})" for png in sorted(d.glob("*.png")))
        note = f"\n{STALE[name]}\n" if name in STALE else ""
        parts.append(f"## {title} (`{name}`)\n{note}{body}\n\n{figs}\n")
    here = Path(__file__).resolve().parent
    for name in ORDER:
        script = next((Path(f) / f"{name}.py" for f in STUDY_FOLDERS if (here / f / f"{name}.py").exists()),
                      None)
        if name not in names and script is not None:
            parts.append(f"## `{name}`\n\nNot run at full size yet: `python {Path('studies') / script} "
                         f"--out studies/results/{name}`.\n")
    out = Path(__file__).resolve().parent / "README.md"
    out.write_text("\n".join(parts))
    print(out)


if __name__ == "__main__":
    main()
