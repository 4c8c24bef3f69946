"""Per-step telemetry of a closed-loop run, kept as arrays in a :class:`RunResult`.

Like Corke's toolbox, a run keeps its whole history: ``result.plot()`` draws the paper-style figure,
``result.save(dir)`` writes CSV/JSON/NPZ telemetry and PNG figures.
"""

from __future__ import annotations

import csv
import io
import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

if TYPE_CHECKING:
    from matplotlib.figure import Figure

# name -> width of each per-step field
FIELDS: dict[str, int] = {
    "t": 1,
    "eps": 6,  # control error (12) (or the selected one); photometric VS: its law's step δ = −ξ/λ
    "eps_star": 6,  # planned error ε*(t) (24)/(26)
    "twist": 6,  # commanded camera twist (v, ω), camera frame
    "t_err": 3,  # ground truth: translation of T_c*c, m (telemetry only)
    "r_err": 3,  # ground truth: θu of T_c*c, rad (telemetry only)
    "t_err_norm": 1,
    "r_err_deg": 1,
    "cp_actual": 2,  # control point image position from the estimate
    "cp_planned": 2,  # planned control point image position
    "cp_true": 2,  # ground truth projection of the control point's 3-D point
    "rms": 1,  # RMS grey-level error of the registration
    "rms_floor": 1,  # start-of-run photometric floor of the RMS (sim/watch.py), NaN while measured
    "reg_iterations": 1,
    "reg_ms": 1,
    "render_ms": 1,
    "loop_ms": 1,
    "lambda_w": 1,
    "visible": 1,
}


def columns() -> list[str]:
    """Flat column names for CSV export (eps_0 ... eps_5, ...)."""
    out = []
    for name, width in FIELDS.items():
        out += [name] if width == 1 else [f"{name}_{i}" for i in range(width)]
    return out


def csv_table(arrays: dict[str, np.ndarray], first: int = 0) -> str:
    """Telemetry as CSV: a ``k`` column (the step, from ``first``) then :func:`columns`, one row per
    step, every value at full precision (``repr``, so the text reads back to the same floats)."""
    n = len(arrays["t"])
    buf = io.StringIO()
    w = csv.writer(buf)
    w.writerow(["k", *columns()])
    if n:
        M = np.column_stack([a.reshape(n, -1) for a in arrays.values()])
        w.writerows([i, *row] for i, row in zip(range(first, first + n), M.tolist(), strict=True))
    return buf.getvalue()


@dataclass
class Telemetry:
    """Growable per-step record; ``append`` one dict of FIELDS per step."""

    rows: list[np.ndarray] = field(default_factory=list)

    def append(self, **values: Any) -> None:
        """One step's row: each named field with its width of values; a field not given is NaN (not
        measured at that step).  A name that is not a field raises ValueError (a mistyped key would
        otherwise leave its field NaN without a word)."""
        unknown = sorted(set(values) - FIELDS.keys())
        if unknown:
            names = ", ".join(map(repr, unknown))
            raise ValueError(f"unknown telemetry field(s) {names}; the fields are {', '.join(FIELDS)}")
        row = []
        for name, width in FIELDS.items():
            v = np.asarray(values.get(name, np.full(width, np.nan)), dtype=float).reshape(-1)
            if v.size != width:
                raise ValueError(f"telemetry field {name!r} needs {width} values, got {v.size}")
            row.append(v)
        self.rows.append(np.concatenate(row))

    def __len__(self) -> int:
        return len(self.rows)

    def matrix(self, since: int = 0, until: int | None = None) -> np.ndarray:
        """Steps since..until-1 (to the last by default), one row each."""
        rows = self.rows[since:until]
        if not rows:
            return np.zeros((0, sum(FIELDS.values())))
        return np.vstack(rows)

    def arrays(self, since: int = 0, until: int | None = None) -> dict[str, np.ndarray]:
        M = self.matrix(since, until)
        out, i = {}, 0
        for name, width in FIELDS.items():
            block = M[:, i : i + width]
            out[name] = block[:, 0] if width == 1 else block
            i += width
        return out


@dataclass
class RunResult:
    """What a run leaves: telemetry arrays, images, the outcome and the scenario that made it."""

    scenario: dict[str, Any]
    arrays: dict[str, np.ndarray]
    status: str  # "converged" | "suspect" | "failed" | "budget" | "stopped" (only "converged" succeeds)
    reason: str
    steps: int
    wall_s: float
    reference: np.ndarray
    initial: np.ndarray
    final: np.ndarray
    template_box: tuple[int, int, int, int]
    control_point: tuple[float, float]
    meta: dict[str, Any] = field(default_factory=dict)

    @property
    def converged(self) -> bool:
        return self.status == "converged"

    @property
    def final_translation_mm(self) -> float:
        return float(self.arrays["t_err_norm"][-1] * 1000.0) if self.steps else float("nan")

    @property
    def final_rotation_deg(self) -> float:
        return float(self.arrays["r_err_deg"][-1]) if self.steps else float("nan")

    def summary(self) -> dict[str, Any]:
        a = self.arrays
        return {
            "scenario": self.scenario.get("name"),
            "status": self.status,
            "reason": self.reason,
            "steps": self.steps,
            "sim_time_s": float(a["t"][-1]) if self.steps else 0.0,
            "wall_s": round(self.wall_s, 3),
            "initial_translation_mm": float(a["t_err_norm"][0] * 1000.0) if self.steps else float("nan"),
            "initial_rotation_deg": float(a["r_err_deg"][0]) if self.steps else float("nan"),
            "final_translation_mm": self.final_translation_mm,
            "final_rotation_deg": self.final_rotation_deg,
            "final_eps_v": float(np.linalg.norm(a["eps"][-1, :3])) if self.steps else float("nan"),
            "final_eps_w": float(np.linalg.norm(a["eps"][-1, 3:])) if self.steps else float("nan"),
            "final_rms_grey": float(a["rms"][-1]) if self.steps else float("nan"),
            "rms_floor_grey": float(a["rms_floor"][-1]) if self.steps else float("nan"),
            "median_loop_ms": float(np.median(a["loop_ms"])) if self.steps else float("nan"),
            **self.meta,
        }

    def plot(self, path: str | Path | None = None) -> Figure:
        """The paper's Fig. 2 layout; returns the matplotlib Figure (saved to ``path`` if given)."""
        from .figures import paper_figure

        return paper_figure(self, path)

    def save(self, out_dir: str | Path, *, figures: bool = True) -> Path:
        """Write telemetry.csv, telemetry.npz, summary.json, scenario.json and PNG figures."""
        out = Path(out_dir)
        out.mkdir(parents=True, exist_ok=True)
        np.savez_compressed(out / "telemetry.npz", allow_pickle=True, **self.arrays)  # numpy's default
        with open(out / "telemetry.csv", "w", newline="") as fh:
            w = csv.writer(fh)
            w.writerow(columns())
            if self.steps:
                M = np.column_stack([v.reshape(len(v), -1) for v in self.arrays.values()])
                w.writerows(np.round(M, 9).tolist())
        (out / "summary.json").write_text(
            json.dumps(self.summary(), indent=2, default=float, ensure_ascii=False)
        )
        (out / "scenario.json").write_text(json.dumps(self.scenario, indent=2, ensure_ascii=False))
        if figures:
            from .figures import save_figures

            save_figures(self, out)
        return out
