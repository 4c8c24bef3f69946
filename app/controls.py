"""The viser control panel: run buttons, scenario choice and every settings section, two-way bound
to the engine's Scenario.

A user's change posts an engine command; the engine's snapshot is the one source of truth, and
:meth:`Controls.sync` writes it back into the handles (so a REST change shows here too).  While
``sync`` assigns, the callbacks ignore the echo; a handle the user touched in the last
``HOLD_S`` seconds is left alone until the engine has had time to apply it.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable
from concurrent.futures import Future
from dataclasses import dataclass
from typing import Any

import numpy as np
import viser

from dvs_core.scenarios import list_scenarios

from .engine import Engine, Snapshot
from .settings import SECTIONS, bounds, choices, describe

HOLD_S = 0.5


@dataclass(frozen=True)
class Binding:
    """A GUI handle bound to one field of a settings section."""

    section: str
    field: str
    handle: Any
    to_gui: Callable[[Any], Any] = lambda v: v
    from_gui: Callable[[Any], Any] = lambda v: v


def _same(a: Any, b: Any) -> bool:
    if isinstance(a, tuple | list) and isinstance(b, tuple | list):
        return len(a) == len(b) and all(_same(x, y) for x, y in zip(a, b, strict=True))
    if isinstance(a, float | int) and isinstance(b, float | int) and not isinstance(a, bool):
        return abs(float(a) - float(b)) <= 1e-9 * max(1.0, abs(float(a)))
    return a == b


class Controls:
    """The panel on ``server.gui``, kept consistent with the engine: ``__init__`` adds the status
    line, the scenario choice and the run buttons; :meth:`add_settings` the settings folders (called
    where they should go, e.g. inside a tab)."""

    def __init__(self, server: viser.ViserServer, engine: Engine) -> None:
        self.engine = engine
        self.error = ""  # the last rejected GUI change, shown in the status line
        self._local = threading.local()
        self.gui = gui = server.gui
        self.status = gui.add_html("starting …")  # viewer.status_line
        names = list_scenarios()
        name = engine.snapshot.scenario.name
        self.scenario = gui.add_dropdown("Scenario", names, initial_value=name if name in names else names[0])
        self.run = gui.add_button_group("Run", ("Start", "Pause", "Step", "Reset"))
        self.run.on_click(lambda ev: self._post(ev.target.value.lower()))
        self.scenario.on_update(lambda _: self._echo_safe(self._select))
        self.bindings: list[Binding] = []

    def add_settings(self) -> None:
        gui = self.gui
        g = {s: SECTIONS[s].read(self.engine.snapshot.scenario) for s in SECTIONS}

        def number(section: str, field: str, label: str, **kw: Any) -> None:
            lo, hi = bounds(section, field)
            self._bind(
                section, field, gui.add_number(label, getattr(g[section], field), min=lo, max=hi, **kw)
            )

        def dropdown(section: str, field: str, label: str) -> None:
            opts = choices(section, field)
            self._bind(
                section, field, gui.add_dropdown(label, opts, initial_value=getattr(g[section], field))
            )

        def checkbox(section: str, field: str, label: str) -> None:
            self._bind(section, field, gui.add_checkbox(label, getattr(g[section], field)))

        with gui.add_folder("Gains (20), (28)"):
            for field, label in (("lambda_v", "λv"), ("lambda_w", "λω"), ("lam", "λ"), ("gamma", "γ")):
                number("gains", field, label)
        with gui.add_folder("Method (changes reset)"):
            self._bind(
                "method",
                "law",
                gui.add_checkbox("Path planning (24)/(26)", g["method"].law == "planned"),
                to_gui=lambda v: v == "planned",
                from_gui=lambda on: "planned" if on else "proportional",
            )
            number("method", "waypoints", "T (steps)", step=1)
            dropdown("method", "error", "Control error")
            dropdown("method", "parallax", "Parallax ρ*")
            dropdown("method", "photometric", "Photometric (30)")
            checkbox("method", "robust", "Robust weights")
            number("method", "pyramid_levels", "Pyramid levels", step=1)
        with gui.add_folder("Calibration K̂"):
            for field, label in (("au", "αu"), ("av", "αv"), ("u0", "u0"), ("v0", "v0")):
                number("calibration", field, label)
        li = g["lighting"]
        with gui.add_folder("Lighting"):
            self._bind("lighting", "gain", gui.add_slider("Gain", 0.0, 5.0, 0.01, li.gain))
            self._bind("lighting", "bias", gui.add_slider("Bias", -255.0, 255.0, 1.0, li.bias))
            colour = gui.add_vector3("Colour gain", li.color_gain, min=(0, 0, 0), max=(5, 5, 5), step=0.01)
            self._bind("lighting", "color_gain", colour)
            checkbox("lighting", "spot", "Spot light")
            self._bind(
                "lighting", "spot_position", gui.add_vector3("Spot position", li.spot_position, step=0.01)
            )
            self._bind(
                "lighting", "spot_strength", gui.add_slider("Strength", 0.0, 5.0, 0.01, li.spot_strength)
            )

    # ------------------------------------------------------------------ GUI → engine
    def _bind(self, section: str, field: str, handle: Any, **conv: Callable[[Any], Any]) -> None:
        b = Binding(section, field, handle, **conv)
        self.bindings.append(b)
        handle.on_update(lambda _: self._echo_safe(lambda: self._changed(b)))

    def _echo_safe(self, fn: Callable[[], None]) -> None:
        if not getattr(self._local, "syncing", False):
            fn()

    def _done(self, fut: Future) -> None:
        exc = fut.exception()
        self.error = "" if exc is None else f"rejected: {describe(exc)}"

    def _post(self, kind: str, arg: Any = None) -> None:
        self.engine.submit(kind, arg).add_done_callback(self._done)  # type: ignore[arg-type]

    def _select(self) -> None:
        self._post("select", (self.scenario.value, None))

    def _changed(self, b: Binding) -> None:
        section = SECTIONS[b.section]
        try:
            update = section.model(**{b.field: b.from_gui(b.handle.value)})
        except ValueError as exc:
            self.error = f"rejected: {describe(exc)}"
            return
        self._post("update", section.overrides(self.engine.snapshot.scenario, update))

    # ------------------------------------------------------------------ engine → GUI
    def sync(self, snap: Snapshot) -> None:
        """Write the snapshot's settings into every handle not touched by the user just now."""
        sc = snap.scenario
        values = {s: SECTIONS[s].read(sc) for s in SECTIONS}
        now = time.time()
        self._local.syncing = True
        try:
            if sc.name in self.scenario.options and self.scenario.value != sc.name:
                self.scenario.value = sc.name
            for b in self.bindings:
                want = b.to_gui(getattr(values[b.section], b.field))
                if now - b.handle.update_timestamp < HOLD_S or _same(b.handle.value, want):
                    continue
                b.handle.value = tuple(want) if isinstance(want, list | np.ndarray) else want
        finally:
            self._local.syncing = False

    def value(self, section: str, field: str) -> Any:
        """The GUI's current value of a settings field, in the section's units (for tests)."""
        b = next(b for b in self.bindings if (b.section, b.field) == (section, field))
        return b.from_gui(b.handle.value)

    def set_value(self, section: str, field: str, value: Any) -> None:
        """Assign a handle server-side as a user would (fires its callback)."""
        b = next(b for b in self.bindings if (b.section, b.field) == (section, field))
        b.handle.value = b.to_gui(value)
