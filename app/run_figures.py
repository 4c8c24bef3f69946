"""The two figures of a scripted run, as PNG bytes (app.runs, its worker processes, app.compare)."""

from __future__ import annotations

import io
from collections.abc import Callable
from typing import TYPE_CHECKING, Literal, get_args

from dvs_core.sim import RunResult

if TYPE_CHECKING:
    from matplotlib.figure import Figure

FigureName = Literal["figure", "errors"]  # paper_figure (Fig. 2 layout), error_figure (Fig. 3 (f)-(g) style)
FIGURES: tuple[FigureName, ...] = get_args(FigureName)


def render_figure(result: RunResult, name: str) -> bytes:
    """PNG bytes of figure ``name`` (one of FIGURES) of ``result``."""
    from dvs_core.sim.figures import error_figure, paper_figure

    make = {"figure": paper_figure, "errors": error_figure}[name]
    return png_of(lambda: make(result))


def png_of(draw: Callable[[], Figure]) -> bytes:
    """PNG bytes of the figure ``draw`` makes.  The figures are the Figure API's (no pyplot state):
    threads may draw their own at once."""
    buf = io.BytesIO()
    draw().savefig(buf, format="png", bbox_inches="tight")
    return buf.getvalue()
