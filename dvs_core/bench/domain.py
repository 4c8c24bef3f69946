"""``dvs bench domain``: convergence domains, side by side — the success rate of each method against
the initial displacement, on the same starts.

The methods (:data:`METHODS`): direct visual servoing with the nonmetric error (12) and with the
error (9) of Benhimane & Malis (both with the planned law (27)), photometric visual servoing
(Collewet & Marchand 2011, ViSP's Levenberg–Marquardt law), and the feature-based estimator (Blanco
et al. association) under the same control as DVS (12).

The starts (:data:`FAMILIES`), each drawn in a random direction with at least :data:`MIN_OVERLAP` of
the image overlap (below):

- ``translation``: a translation of 0–:data:`MAX_TRANSLATION_CM`, no rotation;
- ``rotation``: a rotation of 0–:data:`MAX_ROTATION_DEG` about a random axis, no translation;
- ``roll``: a rotation of 0–:data:`MAX_ROLL_DEG` about the optical axis alone.

Each start's image overlap is the share of the object's surface seen in I* that the initial camera
sees (ground truth); the rates are also given against it, over all starts.

The world: the shipped ``plane`` scenario at 320×240 (:func:`~dvs_core.scenarios.small_images`),
a photograph on the plane (:data:`TEXTURE`; the photometric law's basin on the procedural textures is
much smaller), K̂ = K (the displacement is what is measured here), sensor noise as shipped.

Two success rules, both reported:

- **ours**: the run's own verdict is "converged" and the true error is below 1 mm and 0.1°;
- **common** (the learned-servoing literature's): the final error is below 10 % of the initial one in
  translation and in rotation, or below 1 cm and 1°, whatever the run's verdict.

Output: a CSV of every run, a PNG of the success rate against each displacement (one curve per
method, the number of starts per bin on the axis), and the tables printed as Markdown.  Runs go to a
process pool, or to a Dask cluster with ``--dask ADDRESS``; a progress bar counts them.
"""

from __future__ import annotations

import csv
import sys
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from matplotlib.figure import Figure

from ..cli import Parser
from ..scenarios import Scenario, load_scenario, small_images
from ..sim.sweep import Outcome, run_jobs

__all__ = ["FAMILIES", "METHODS", "Start", "draw_starts", "main", "run_domain", "success_common"]

METHODS: dict[str, dict[str, Any]] = {
    "DVS (12)": {"method": "dvs", "control.error": "nonmetric"},
    "DVS (9)": {"method": "dvs", "control.error": "plane"},
    "photometric": {"method": "photometric"},
    "features": {"method": "dvs", "control.error": "nonmetric", "estimator.kind": "features"},
}
FAMILIES = ("translation", "rotation", "roll")
MAX_TRANSLATION_CM = 40.0
MAX_ROTATION_DEG = 60.0
MAX_ROLL_DEG = 120.0
TEXTURE = "astronaut"
MIN_OVERLAP = 0.6
"""Starts that see less of I*'s object are drawn again: both methods stop below half in view."""
BINS = {"translation": 8, "rotation": 6, "roll": 6, "overlap": 4}
"""Bins of each displacement axis in the tables and the plot."""


def base_scenario() -> Scenario:
    """The world every start is run in (module docstring)."""
    plane = load_scenario("plane")
    return plane.with_overrides({**small_images(250.0, 250.0), "world.texture": TEXTURE})


@dataclass(frozen=True)
class Start:
    """One start: its family, its displacement T_c*c (cm, θu in degrees), the value of the family's
    axis (cm or degrees), the image overlap, and the draws it took to keep the object in view."""

    sample: int
    family: str
    translation_cm: tuple[float, float, float]
    rotation_deg: tuple[float, float, float]
    magnitude: float
    overlap: float
    draws: int

    @property
    def overrides(self) -> dict[str, Any]:
        return {
            "initial.translation_cm": list(self.translation_cm),
            "initial.rotation_deg": list(self.rotation_deg),
        }


def _unit(rng: np.random.Generator) -> np.ndarray:
    v = rng.normal(size=3)
    return v / np.linalg.norm(v)


def _draw(family: str, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray, float]:
    """(translation cm, rotation deg, magnitude) of one draw of ``family``."""
    if family == "translation":
        m = rng.uniform(0.0, MAX_TRANSLATION_CM)
        t = m * _unit(rng)
        t[2] = -abs(t[2])  # start further from the object than the reference, as in the paper
        return t, np.zeros(3), m
    if family == "rotation":
        m = rng.uniform(0.0, MAX_ROTATION_DEG)
        return np.zeros(3), m * _unit(rng), m
    m = rng.uniform(0.0, MAX_ROLL_DEG)
    return np.zeros(3), np.array([0.0, 0.0, m * rng.choice([-1.0, 1.0])]), m


def overlap(base: Scenario, translation_cm: np.ndarray, rotation_deg: np.ndarray) -> float:
    """GROUND TRUTH: the share of the object's surface seen in I* that the initial camera sees (the
    photometric loop's view check at step 0)."""
    from ..sim.photometric import PhotometricSimulation

    sc = base.with_overrides(
        {
            "method": "photometric",
            "initial.translation_cm": [float(x) for x in translation_cm],
            "initial.rotation_deg": [float(x) for x in rotation_deg],
        }
    )
    return PhotometricSimulation(sc).object_in_view()


def draw_starts(base: Scenario, per_family: int, seed: int, tries: int = 1000) -> list[Start]:
    """``per_family`` starts of each family, at least :data:`MIN_OVERLAP` of I*'s object in view,
    from ``seed``."""
    rng = np.random.default_rng(seed)
    starts: list[Start] = []
    for family in FAMILIES:
        for _ in range(per_family):
            draws = 0
            while True:
                draws += 1
                t, r, m = _draw(family, rng)
                seen = overlap(base, t, r)
                if seen >= MIN_OVERLAP:
                    break
                if draws == tries:
                    raise ValueError(f"no {family} start keeps the object in view ({tries} draws)")
            starts.append(
                Start(
                    len(starts),
                    family,
                    (float(t[0]), float(t[1]), float(t[2])),
                    (float(r[0]), float(r[1]), float(r[2])),
                    float(m),
                    seen,
                    draws,
                )
            )
    return starts


def success_common(o: Outcome, start: Start) -> bool:
    """The learned-servoing literature's rule (module docstring)."""
    t0, r0 = float(np.linalg.norm(start.translation_cm)) * 10.0, float(np.linalg.norm(start.rotation_deg))
    t, r = o.translation_mm, o.rotation_deg
    if not (np.isfinite(t) and np.isfinite(r)):
        return False
    return (t <= 0.1 * t0 and r <= 0.1 * r0) or (t < 10.0 and r < 1.0)


@dataclass(frozen=True)
class Row:
    """One run of one method from one start."""

    start: Start
    method: str
    outcome: Outcome

    @property
    def ours(self) -> bool:
        return self.outcome.success

    @property
    def common(self) -> bool:
        return success_common(self.outcome, self.start)


def run_domain(
    starts: list[Start],
    methods: list[str],
    *,
    workers: int | None = None,
    dask_address: str | None = None,
    progress: Callable[[Outcome], None] | None = None,
) -> list[Row]:
    """Every method from every start."""
    base = base_scenario().model_dump(mode="json")
    todo = [(base, s.overrides, s.sample, m, METHODS) for s in starts for m in methods]
    outcomes = run_jobs(todo, workers=workers, dask_address=dask_address, progress=progress)
    by_sample = {s.sample: s for s in starts}
    return [Row(by_sample[o.sample], o.variant, o) for o in outcomes]


def _axis(row: Row, axis: str) -> float | None:
    """The row's value on ``axis`` (None when its start is of another family)."""
    if axis == "overlap":
        return row.start.overlap
    return row.start.magnitude if row.start.family == axis else None


def _edges(axis: str) -> np.ndarray:
    top = {"translation": MAX_TRANSLATION_CM, "rotation": MAX_ROTATION_DEG, "roll": MAX_ROLL_DEG}
    if axis == "overlap":
        return np.linspace(MIN_OVERLAP, 1.0, BINS[axis] + 1)
    return np.linspace(0.0, top[axis], BINS[axis] + 1)


def binned(rows: list[Row], axis: str, rule: str) -> dict[str, list[tuple[int, int]]]:
    """Per method, (successes, starts) in each bin of ``axis`` under ``rule`` ("ours" or "common")."""
    edges = _edges(axis)
    out: dict[str, list[tuple[int, int]]] = {}
    for method in dict.fromkeys(r.method for r in rows):
        counts = [[0, 0] for _ in range(len(edges) - 1)]
        for r in rows:
            x = _axis(r, axis)
            if r.method != method or x is None or x < edges[0]:
                continue
            i = min(int(np.searchsorted(edges, x, side="right")) - 1, len(counts) - 1)
            counts[i][0] += int(getattr(r, rule))
            counts[i][1] += 1
        out[method] = [(a, b) for a, b in counts]
    return out


UNIT = {"translation": "cm", "rotation": "°", "roll": "°", "overlap": ""}


def table(rows: list[Row], axis: str, rule: str) -> str:
    """A Markdown table: one row per bin, one column per method, "rate (successes/starts)"."""
    edges = _edges(axis)
    data = binned(rows, axis, rule)
    head = f"| {axis} ({UNIT[axis] or 'share'}) | " + " | ".join(data) + " |"
    lines = [head, "|---" * (len(data) + 1) + "|"]
    for i in range(len(edges) - 1):
        cells = []
        for counts in data.values():
            a, b = counts[i]
            cells.append(f"{a / b:.0%} ({a}/{b})" if b else "—")
        lines.append(f"| {edges[i]:.3g}–{edges[i + 1]:.3g} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def totals(rows: list[Row]) -> str:
    """A Markdown table: per method, the success rate over every start under each rule."""
    lines = ["| method | starts | ours | common |", "|---|---|---|---|"]
    for method in dict.fromkeys(r.method for r in rows):
        mine = [r for r in rows if r.method == method]
        n, ours, common = len(mine), sum(r.ours for r in mine), sum(r.common for r in mine)
        lines.append(f"| {method} | {n} | {ours / n:.0%} ({ours}) | {common / n:.0%} ({common}) |")
    return "\n".join(lines)


def figure(rows: list[Row], path: Path | None = None) -> Figure:
    """Success rate against each displacement, one curve per method (solid: ours; dashed: common),
    the starts per bin under the axis."""
    fig = Figure(figsize=(14, 3.8), dpi=100, layout="constrained")
    axes = fig.subplots(1, 4)
    for ax, axis in zip(axes, ("translation", "rotation", "roll", "overlap"), strict=True):
        edges = _edges(axis)
        mid = 0.5 * (edges[:-1] + edges[1:])
        for k, rule in enumerate(("ours", "common")):
            for j, (method, counts) in enumerate(binned(rows, axis, rule).items()):
                rate = [a / b if b else np.nan for a, b in counts]
                ax.plot(mid, rate, "-o" if k == 0 else "--", color=f"C{j}", label=method if k == 0 else None)
        n = [b for _, b in next(iter(binned(rows, axis, "ours").values()))]
        ax.set_xticks(mid, [f"{m:.3g}\n(n={c})" for m, c in zip(mid, n, strict=True)], fontsize=7)
        ax.set_ylim(-0.05, 1.05)
        ax.set_xlabel(f"initial {axis} ({UNIT[axis] or 'share of I* in view'})")
        ax.grid(alpha=0.3)
    axes[0].set_ylabel("success rate (solid: ours; dashed: common)")
    axes[0].legend(fontsize=8)
    if path is not None:
        fig.savefig(path)
    return fig


CSV_FIELDS = (
    "sample",
    "family",
    "magnitude",
    "overlap",
    "translation_cm",
    "rotation_deg",
    "method",
    "status",
    "steps",
    "final_mm",
    "final_deg",
    "success_ours",
    "success_common",
    "reason",
)


def write_csv(rows: list[Row], path: Path) -> None:
    with path.open("w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(CSV_FIELDS)
        for r in rows:
            s, o = r.start, r.outcome
            w.writerow(
                [
                    s.sample,
                    s.family,
                    f"{s.magnitude:.4g}",
                    f"{s.overlap:.4f}",
                    " ".join(f"{x:.3f}" for x in s.translation_cm),
                    " ".join(f"{x:.3f}" for x in s.rotation_deg),
                    r.method,
                    o.status,
                    o.steps,
                    f"{o.translation_mm:.4f}",
                    f"{o.rotation_deg:.5f}",
                    int(r.ours),
                    int(r.common),
                    o.reason,
                ]
            )


def report(rows: list[Row], starts: list[Start]) -> str:
    draws = sum(s.draws for s in starts)
    parts = [
        f"{len(starts)} starts ({', '.join(f'{sum(s.family == f for s in starts)} {f}' for f in FAMILIES)}; "
        f"{draws} drawn to keep the object in view), {len(rows)} runs",
        totals(rows),
    ]
    for axis in ("translation", "rotation", "roll", "overlap"):
        for rule in ("ours", "common"):
            parts.append(f"success ({rule}) against the initial {axis}:\n\n{table(rows, axis, rule)}")
    return "\n\n".join(parts)


def main(argv: list[str]) -> int:
    p = Parser(prog="dvs bench domain", description=__doc__.split("\n\n")[0])
    p.add_argument("--per-family", type=int, default=70, help="starts of each family (default 70)")
    p.add_argument("--seed", type=int, default=0, help="seed of the starts (default 0)")
    p.add_argument("--methods", default=",".join(METHODS), help=f"comma-separated, of: {', '.join(METHODS)}")
    p.add_argument("--workers", type=int, default=None, help="worker processes (default: one per core)")
    p.add_argument("--dask", default=None, metavar="ADDRESS", help="run on the Dask scheduler at ADDRESS")
    p.add_argument("--out", type=Path, default=Path("artifacts/domain"), help="folder of the CSV and the PNG")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    args = p.parse_args(argv)
    methods = [m.strip() for m in args.methods.split(",") if m.strip()]
    unknown = [m for m in methods if m not in METHODS]
    if unknown or not methods:
        names = ", ".join(METHODS)
        print(
            f"dvs bench domain: --methods: unknown {unknown or 'none given'}; choose from {names}",
            file=sys.stderr,
        )
        return 2
    if args.per_family < 1:
        print(f"dvs bench domain: --per-family must be >= 1, got {args.per_family}", file=sys.stderr)
        return 2
    from tqdm import tqdm

    from ..cli import output_folder

    try:
        out = output_folder(args.out)
    except ValueError as exc:
        print(f"dvs bench domain: {exc}", file=sys.stderr)
        return 2
    starts = draw_starts(base_scenario(), args.per_family, args.seed)
    with tqdm(total=len(starts) * len(methods), disable=args.quiet, unit="run", desc="domain") as bar:
        rows = run_domain(
            starts, methods, workers=args.workers, dask_address=args.dask, progress=lambda _: bar.update()
        )
    write_csv(rows, out / "domain.csv")
    figure(rows, out / "domain.png")
    print(report(rows, starts))
    print(f"\nwritten: {out / 'domain.csv'}, {out / 'domain.png'}")
    return 0
