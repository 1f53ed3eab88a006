"""Shared plumbing of the study scripts: arguments, output folder, backends, summaries.

Every study takes ``--out DIR`` and ``--quick`` (tiny sizes, about a minute, still
writing its CSV, PNG and summary) and ``--workers`` (parallel runs through
:class:`eulerian_vesicle.harness.Study`).  Numbers in the summaries are computed, never
typed in.
"""

from __future__ import annotations

import argparse
import datetime as _dt
import importlib.util
import io
import os
import platform
from pathlib import Path
from typing import Iterable, Sequence

from eulerian_vesicle.outputs import atomic_write_bytes, atomic_write_text


def parse_args(description: str, default_out: str, extra=()) -> argparse.Namespace:
    p = argparse.ArgumentParser(description=description)
    for name, kw in extra:
        p.add_argument(name, **kw)
    p.add_argument("--out", default=default_out, help="output folder (CSV, PNG, summary.md, runs/)")
    p.add_argument("--quick", action="store_true", help="tiny sizes: about a minute, same outputs")
    p.add_argument("--workers", type=int, default=os.cpu_count() or 1, help="parallel runs")
    args = p.parse_args()
    args.out = Path(args.out)
    args.out.mkdir(parents=True, exist_ok=True)
    return args


def available_backends() -> list[str]:
    """The registered backends whose modules are importable."""
    from eulerian_vesicle.backend import BACKENDS

    return [name for name, target in BACKENDS.items() if importlib.util.find_spec(target.split(":")[0])]


def machine() -> str:
    return f"{platform.machine()}, {os.cpu_count()} cores, {platform.system()} {platform.release()}, python {platform.python_version()}"


def figure(nrows: int = 1, ncols: int = 1, size=(6.4, 4.2)):
    """A matplotlib Figure on the Agg canvas (no pyplot: headless and side-effect free)."""
    from matplotlib.figure import Figure

    fig = Figure(figsize=(size[0] * ncols, size[1] * nrows), dpi=110)
    axes = fig.subplots(nrows, ncols, squeeze=False)
    return fig, axes


def save_figure(fig, path: Path) -> Path:
    buf = io.BytesIO()
    fig.tight_layout()
    fig.savefig(buf, format="png")
    atomic_write_bytes(path, buf.getvalue())
    return path


def markdown_table(rows: Sequence[dict], columns: Sequence[str], fmt: dict | None = None) -> str:
    fmt = fmt or {}
    head = "| " + " | ".join(columns) + " |\n|" + "---|" * len(columns) + "\n"
    body = ""
    for r in rows:
        cells = []
        for c in columns:
            v = r.get(c, "")
            if isinstance(v, float):
                v = format(v, fmt.get(c, ".4g"))
            cells.append(str(v))
        body += "| " + " | ".join(cells) + " |\n"
    return head + body


def write_summary(out: Path, title: str, command: str, sections: Iterable[str]) -> Path:
    text = f"# {title}\n\nMachine: {machine()}. Written {_dt.datetime.now().isoformat(timespec='seconds')}.\n\n"
    text += f"Regenerate with:\n\n```bash\n{command}\n```\n\n" + "\n\n".join(sections) + "\n"
    path = out / "summary.md"
    atomic_write_text(path, text)
    return path


def floats(rows, key):
    out = []
    for r in rows:
        v = r.get(key, "")
        out.append(float(v) if v not in ("", None) else float("nan"))
    return out
