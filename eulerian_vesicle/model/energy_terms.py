"""The named terms of the interface energy, declared once.

A backend's ``energy(state)`` returns its energy as named terms (a mapping such as
``{"bending": …, "area_penalty": …}``), and the coupling adds terms of its own
(:attr:`eulerian_vesicle.model.coupling.LevelRecord.interface_energy`).  Every name that may
appear there is declared here, with its meaning and unit.  The declaration produces:

* the columns of ``diagnostics.csv`` (``energy_<name>``, right after the total
  ``interface_energy``; :data:`eulerian_vesicle.run.columns.DIAGNOSTIC_COLUMNS`);
* the curves of ``eulerian-vesicle plot`` (:mod:`eulerian_vesicle.analysis.plotting`);
* the table of the terms in ``docs/run_directory.md`` (:func:`docs_block`;
  ``python -m eulerian_vesicle.model.energy_terms`` rewrites it, and a test checks it).

A term a run does not have (a constraint held by multipliers or switched off, a scheme
without an auxiliary variable) leaves its column empty.  A name a backend returns that
is not declared here still counts in ``interface_energy`` but gets no column (the run
warns, :class:`UnregisteredEnergyTerm`): declare it here.

This module imports nothing but the standard library.
"""

from __future__ import annotations

import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Iterable, Mapping

__all__ = [
    "EnergyTerm",
    "ENERGY_TERMS",
    "ENERGY_COLUMNS",
    "COLUMN_PREFIX",
    "UnregisteredEnergyTerm",
    "term",
    "term_columns",
    "unregistered",
    "markdown_table",
    "docs_block",
    "update_docs",
]

#: The prefix of a term's column in ``diagnostics.csv``.
COLUMN_PREFIX = "energy_"


@dataclass(frozen=True)
class EnergyTerm:
    """One named term of the interface energy.

    Attributes
    ----------
    name : str
        The key in ``backend.energy(state)`` and ``LevelRecord.interface_energy``.
    label : str
        A short label for legends.
    meaning : str
        What the term is (Markdown), and which runs have it.
    unit : str
        Its unit (``docs/run_directory.md``: energies in units of the bending modulus).
    """

    name: str
    label: str
    meaning: str
    unit: str = "energy"

    @property
    def column(self) -> str:
        """The term's column in ``diagnostics.csv``."""
        return COLUMN_PREFIX + self.name


#: Every term a backend or the coupling may put into the interface energy, in the order
#: of their columns.
ENERGY_TERMS: tuple[EnergyTerm, ...] = (
    EnergyTerm(
        "bending", "bending",
        "the bending energy: phase field `G_ε = (1/c₀)∫(ε/2)W²` (tends to `∫½H² dS` of the zero level); "
        "level set `F = ∫ w(ρ)\\|∇ρ\\|_δ H² dx`, a weighted mean over levels of `∫H² dS`, i.e. **twice** "
        "`∫½H² dS` per level (`docs/conventions.md`). Every run with an interface",
    ),
    EnergyTerm(
        "area_penalty", "area penalty",
        "`(M_A/2)(A − A₀)²` of an area held by a penalty (`membrane.area.constraint = \"penalty\"`, "
        "`M_A` its `stiffness`), `A` the backend's area functional (the column `area`), `A₀` its target",
    ),
    EnergyTerm(
        "volume_penalty", "volume penalty",
        "`(M_V/2)(V − V₀)²` of a volume held by a penalty (`membrane.volume.constraint = \"penalty\"`); "
        "`V` is the backend's volume functional: phase field `V(φ) = ∫g(φ)` (not the enclosed volume "
        "`(V + \\|Ω\\|)/2` of the column `volume`), level set the enclosed volume",
    ),
    EnergyTerm(
        "sav_auxiliary", "SAV auxiliary",
        "the phase field's SAV step (`phasefield.scheme = \"sav\"`, the default): the modified energy "
        "minus the true one (the scheme decreases their sum; 0 whenever the relaxation closes)",
    ),
    EnergyTerm(
        "bending_stabilization", "bending stabilization",
        "the level set's stabilized bending step (`levelset.bending_stabilization = \"smereka\"`, the "
        "default): minus the energy the stabilizing operator has moved since the start, `Σ −⟨μⁿ, δ_s⟩` "
        "(`levelset/backend.py`)",
    ),
    EnergyTerm(
        "exchange_auxiliary", "exchange auxiliary",
        "the energy-stable coupling (`time.coupling = \"energy-stable\"`): the exchange scalar's part "
        "`(S/2)(Q² − 1)` of the modified energy (`docs/coupling.md`)",
    ),
)

#: The columns of the terms in ``diagnostics.csv``, in order.
ENERGY_COLUMNS: tuple[str, ...] = tuple(t.column for t in ENERGY_TERMS)

_BY_NAME = {t.name: t for t in ENERGY_TERMS}
if len(_BY_NAME) != len(ENERGY_TERMS):  # pragma: no cover - a declaration error
    raise RuntimeError("energy_terms: a term is declared twice")


class UnregisteredEnergyTerm(UserWarning):
    """A backend returned an energy term that :data:`ENERGY_TERMS` does not declare."""


def term(name: str) -> EnergyTerm:
    """Return the declared term ``name``.

    Raises
    ------
    KeyError
        ``name`` is not declared.
    """
    try:
        return _BY_NAME[name]
    except KeyError:
        raise KeyError(f"energy term {name!r} is not declared in eulerian_vesicle.model.energy_terms "
                       f"(declared: {', '.join(_BY_NAME)})") from None


def unregistered(energy: Iterable[str]) -> list[str]:
    """Return the names in ``energy`` (a mapping or names) that are not declared."""
    return [k for k in energy if k not in _BY_NAME]


def term_columns(energy: Mapping[str, float]) -> dict[str, float]:
    """Return ``{column: value}`` of the declared terms in ``energy`` (undeclared ones left out)."""
    return {_BY_NAME[k].column: float(v) for k, v in energy.items() if k in _BY_NAME}


def markdown_table() -> str:
    """Return the terms as a Markdown table (column, meaning, unit)."""
    lines = ["| column | term | meaning | unit |", "|---|---|---|---|"]
    lines += [f"| `{t.column}` | `{t.name}` | {t.meaning} | {t.unit} |" for t in ENERGY_TERMS]
    return "\n".join(lines) + "\n"


#: The lines around the generated table in ``docs/run_directory.md``.
DOCS_BEGIN = ("<!-- energy terms: generated by `python -m eulerian_vesicle.model.energy_terms`; "
              "do not edit -->")
DOCS_END = "<!-- end of the energy terms -->"


def docs_block() -> str:
    """Return the generated block of ``docs/run_directory.md``, markers included."""
    return f"{DOCS_BEGIN}\n\n{markdown_table()}\n{DOCS_END}"


def _docs_path() -> Path:
    return Path(__file__).resolve().parent.parent / "docs" / "run_directory.md"


def update_docs(path: str | Path | None = None) -> bool:
    """Rewrite the generated block of ``docs/run_directory.md``; return whether it changed.

    Raises
    ------
    ValueError
        The file holds no block between :data:`DOCS_BEGIN` and :data:`DOCS_END`.
    """
    path = Path(path) if path is not None else _docs_path()
    text = path.read_text()
    begin, end = text.find(DOCS_BEGIN), text.find(DOCS_END)
    if begin < 0 or end < begin:
        raise ValueError(f"{path} holds no block between {DOCS_BEGIN!r} and {DOCS_END!r}")
    new = text[:begin] + docs_block() + text[end + len(DOCS_END):]
    if new != text:
        path.write_text(new)
    return new != text


if __name__ == "__main__":  # pragma: no cover - a maintenance command
    changed = update_docs(sys.argv[1] if len(sys.argv) > 1 else None)
    print("rewritten" if changed else "up to date")
