"""The viser control panel: run buttons, scenario choice and every settings section, two-way bound
to the engine's Scenario.

A user's change posts an engine command; the engine's snapshot is the one source of truth, and
:meth:`Controls.sync` writes it back into the handles (so a REST change shows here too).  While
``sync`` assigns, the callbacks ignore the echo; a handle the user touched in the last
``HOLD_S`` seconds is left alone until the engine has had time to apply it.  A value the settings
model refuses (the REST API's own validation) changes nothing: the status line says why, with a
number's allowed interval, and the field shows the value in use again.

Every control carries a hint (viser's tooltip) naming its equation: a settings field's is its REST
description (:data:`app.settings.DOCS`), so the page and /docs say the same.  Beside the chooser,
the scenario's description; beside K̂, the true K that renders the images (ground truth, which the
method never sees).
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
from viser._gui_api import GuiApi

from dvs_core.scenarios import Scenario, list_scenarios
from dvs_core.sim.overrides import overrides_of

from .engine import Engine, Snapshot
from .settings import DOCS, ERROR_LABELS, SECTIONS, choices, describe, interval

HOLD_S = 0.5
RUN_HINT = (
    "Start plays the loop; Pause stops it; Step runs one control period: render I, register it "
    "with I* by (32), build ε (12) and command the law (27) (or (20)); Reset goes back to step 0."
)
SCENARIO_HINT = (
    "The task: the object, the true K and the assumed K̂ of (11), the start pose (R, t) of (2). "
    "Choosing one starts a new run."
)


@dataclass(frozen=True)
class Binding:
    """A GUI handle bound to one field of a settings section."""

    section: str
    field: str
    handle: Any
    to_gui: Callable[[Any], Any] = lambda v: v
    from_gui: Callable[[Any], Any] = lambda v: v
    allowed: str = ""  # a number's interval, stated when a value outside it is refused


def _same(a: Any, b: Any) -> bool:
    if isinstance(a, tuple | list) and isinstance(b, tuple | list):
        return len(a) == len(b) and all(_same(x, y) for x, y in zip(a, b, strict=True))
    if isinstance(a, float | int) and isinstance(b, float | int) and not isinstance(a, bool):
        return abs(float(a) - float(b)) <= 1e-9 * max(1.0, abs(float(a)))
    return a == b


class Controls:
    """The panel on ``gui`` (the server's scope, or one client's), kept consistent with the engine:
    ``__init__`` adds the status line, the scenario choice and the run buttons; :meth:`add_settings`
    the settings folders (called where they should go, e.g. inside a tab)."""

    def __init__(self, gui: GuiApi, engine: Engine) -> None:
        self.engine = engine
        self.error = ""  # the last rejected GUI change, shown in the status line
        self._local = threading.local()
        self.gui = gui
        self.status = gui.add_html("starting …")  # viewer.status_line
        names = list_scenarios()
        name = engine.snapshot.scenario.name
        self.scenario = gui.add_dropdown(
            "Scenario", names, initial_value=name if name in names else names[0], hint=SCENARIO_HINT
        )
        self.about = gui.add_markdown(about(engine.snapshot.scenario))
        self.run = gui.add_button_group("Run", ("Start", "Pause", "Step", "Reset"), hint=RUN_HINT)
        self.run.on_click(lambda ev: self._post(ev.target.value.lower()))
        self.scenario.on_update(lambda _: self._echo_safe(self._select))
        self.bindings: list[Binding] = []
        self.true_k: viser.GuiMarkdownHandle | None = None
        self._described: Scenario | None = None  # the scenario the description and true K are of

    def add_settings(self) -> None:
        gui = self.gui
        g = {s: SECTIONS[s].read(self.engine.snapshot.scenario) for s in SECTIONS}

        def current(section: str, field: str) -> Any:
            """The live value of a field (the sections' models are generated: fields read by name)."""
            return getattr(g[section], field)

        def number(section: str, field: str, label: str, **kw: Any) -> None:
            # No min/max for viser: its number input clamps a value outside them to the nearest bound
            # when it loses focus and sends that, which the run would then use as if it were typed.
            # The settings model refuses the value instead, and the refusal states the interval.
            allowed = interval(section, field)
            hint = f"{DOCS[field]} Allowed: {allowed}."
            handle = gui.add_number(label, current(section, field), hint=hint, **kw)
            self._bind(section, field, handle, allowed=allowed)

        def dropdown(section: str, field: str, label: str, names: dict[str, str] | None = None) -> None:
            names = names or {v: v for v in choices(section, field)}  # value -> what the GUI shows
            value = {shown: v for v, shown in names.items()}
            handle = gui.add_dropdown(
                label,
                tuple(names.values()),
                initial_value=names[current(section, field)],
                hint=DOCS[field],
            )
            self._bind(section, field, handle, to_gui=names.__getitem__, from_gui=value.__getitem__)

        def checkbox(section: str, field: str, label: str) -> None:
            self._bind(section, field, gui.add_checkbox(label, current(section, field), hint=DOCS[field]))

        def slider(field: str, label: str, lo: float, hi: float, step: float) -> None:
            value = current("lighting", field)
            self._bind("lighting", field, gui.add_slider(label, lo, hi, step, value, hint=DOCS[field]))

        with gui.add_folder("Gains (20), (28)"):
            for field, label in (("lambda_v", "λv"), ("lambda_w", "λω"), ("lam", "λ"), ("gamma", "γ")):
                number("gains", field, label)
            number("gains", "photometric_gain", "λ photometric")
        with gui.add_folder("Method (changes reset)"):
            dropdown("method", "method", "Method")
            dropdown("method", "photometric_law", "Photometric law")
            self._bind(
                "method",
                "law",
                gui.add_checkbox(
                    "Path planning (24)/(26)", current("method", "law") == "planned", hint=DOCS["law"]
                ),
                to_gui=lambda v: v == "planned",
                from_gui=lambda on: "planned" if on else "proportional",
            )
            number("method", "waypoints", "T (steps)", step=1)
            dropdown("method", "error", "Control error", ERROR_LABELS)
            dropdown("method", "parallax", "Parallax ρ* (29)")
            dropdown("method", "photometric", "Photometric (30)")
            checkbox("method", "robust", "Robust weights")
            number("method", "pyramid_levels", "Pyramid levels", step=1)
        with gui.add_folder("Calibration K̂ (11)"):
            for field, label in (("au", "αu"), ("av", "αv"), ("u0", "u0"), ("v0", "v0")):
                number("calibration", field, label)
            self.true_k = gui.add_markdown(true_k(self.engine.snapshot.scenario))
        with gui.add_folder("Lighting (30)"):
            slider("gain", "Gain", 0.0, 5.0, 0.01)
            slider("bias", "Bias", -255.0, 255.0, 1.0)
            gains = current("lighting", "color_gain")
            colour = gui.add_vector3(
                "Colour gain", gains, min=(0, 0, 0), max=(5, 5, 5), step=0.01, hint=DOCS["color_gain"]
            )
            self._bind("lighting", "color_gain", colour)
            checkbox("lighting", "spot", "Spot light")
            position = current("lighting", "spot_position")
            spot = gui.add_vector3("Spot position", position, step=0.01, hint=DOCS["spot_position"])
            self._bind("lighting", "spot_position", spot)
            slider("spot_strength", "Strength", 0.0, 5.0, 0.01)

    # ------------------------------------------------------------------ GUI → engine
    def _bind(self, section: str, field: str, handle: Any, **conv: Any) -> None:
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
        except ValueError as exc:  # the field shows the value in use again after HOLD_S (sync)
            allowed = f" (allowed: {b.allowed})" if b.allowed else ""
            self.error = f"rejected: {b.handle.label} = {b.handle.value!r}{allowed}: {describe(exc)}"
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
                self.scenario.value = sc.name  # type: ignore[misc]  # viser's setter, which mypy misses
            if sc != self._described:  # (the texts are remade only when the scenario changed)
                self._described = sc
                for handle, text in ((self.about, about(sc)), (self.true_k, true_k(sc))):
                    if handle is not None and handle.content != text:
                        handle.content = text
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


def about(sc: Scenario) -> str:
    """Markdown: the scenario's description (its file's ``description``), then what this run changed
    from that file (session defaults, a lesson's or the user's settings), so the text is never
    taken for the run's own figures."""
    changed = ", ".join(f"{k} = {v}" for k, v in overrides_of(sc.model_dump(mode="json")).items())
    text = f"_{sc.description.strip()}_" if sc.description.strip() else ""
    return text + (f"  \n**Changed from the scenario file:** {changed}" if changed else "")


def true_k(sc: Scenario) -> str:
    """Markdown: the true K beside K̂, marked as ground truth, with K̂'s relative focal errors."""
    K, K_hat = sc.camera.camera(), sc.assumed.camera(sc.camera)
    err = " · ".join(
        f"{n} {100.0 * (getattr(K_hat, a) / getattr(K, a) - 1.0):+.0f} %"
        for n, a in (("αu", "au"), ("αv", "av"))
    )
    return (
        f"**true K** (ground truth: renders the images; the method never sees it): αu {K.au:g} · "
        f"αv {K.av:g} · u0 {K.u0:g} · v0 {K.v0:g} px  \nK̂ against K: {err}"
    )
