"""Guided experiments ("lessons"): validated YAML data files in ``assets/lessons``, beside the scenarios.

A lesson names a scenario and its overrides, then a few steps.  Each step has a text (markdown: what
to look at and why, citing the paper's equations) and an optional action:

* ``{kind: set, overrides: {control.lam: 5}}`` — change settings (dotted scenario keys; live keys
  change the running loop, others start a new run);
* ``{kind: start}``, ``{kind: pause}``, ``{kind: reset}``;
* ``{kind: compare, variants: [{name: ..., overrides: {...}}, ...]}`` — run 2–4 variants of the
  current task side by side (:mod:`dvs_core.sim.compare`).

Loading validates everything a teacher could get wrong before a class: the scenario exists, every
override names a real field with a valid value (applied in order), every comparison is well formed.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, Literal

from pydantic import BaseModel, ConfigDict, Field, model_validator

from .scenarios import Scenario, load_named_yaml, load_scenario
from .shipped import asset_dir
from .sim.compare import ComparisonSpec, Variant

LESSON_DIR = asset_dir("lessons")


class _Model(BaseModel):
    model_config = ConfigDict(extra="forbid")


class Action(_Model):
    """What a step does when the user reaches it."""

    kind: Literal["set", "start", "pause", "reset", "compare"]
    overrides: dict[str, Any] = Field(default={}, description="kind 'set': dotted scenario keys")
    variants: list[Variant] = Field(default=[], description="kind 'compare': 2 to 4 variants")

    @model_validator(mode="after")
    def _fields_match_kind(self) -> Action:
        if self.kind == "set" and not self.overrides:
            raise ValueError("a 'set' action needs overrides")
        if self.kind != "set" and self.overrides:
            raise ValueError(f"overrides belong to a 'set' action, not {self.kind!r}")
        if self.kind == "compare":
            ComparisonSpec(variants=self.variants)  # 2-4 variants, distinct names, same start
        elif self.variants:
            raise ValueError(f"variants belong to a 'compare' action, not {self.kind!r}")
        return self

    @property
    def comparison(self) -> ComparisonSpec:
        if self.kind != "compare":
            raise ValueError(f"a {self.kind!r} action has no comparison")
        return ComparisonSpec(variants=self.variants)


class Step(_Model):
    text: str = Field(min_length=1, description="markdown: what to look at and why (cite the equations)")
    action: Action | None = None


class Lesson(_Model):
    name: str
    title: str = Field(min_length=1)
    summary: str = Field(min_length=1)
    scenario: str
    overrides: dict[str, Any] = {}
    steps: list[Step] = Field(min_length=1)

    def base(self, defaults: dict[str, Any] | None = None) -> Scenario:
        """The lesson's scenario with ``defaults`` (e.g. a session's image size) then its overrides."""
        return load_scenario(self.scenario).with_overrides({**(defaults or {}), **self.overrides})

    def settings_at(self, index: int, base: Scenario) -> dict[str, Any]:
        """Every key some 'set' step of the lesson changes, with its value once step ``index`` is
        reached (the base scenario's value before the step that sets it): going back restores."""
        keys = {
            k: scenario_value(base, k)
            for s in self.steps
            if s.action and s.action.kind == "set"
            for k in s.action.overrides
        }
        for step in self.steps[: index + 1]:
            if step.action and step.action.kind == "set":
                keys.update(step.action.overrides)
        return keys

    def served_runs(self, defaults: dict[str, Any] | None = None) -> list[tuple[int, str, Scenario]]:
        """(step index, name, scenario) of every run the lesson makes the class watch, in step order:
        the live run of each 'start' step (named "live") and each variant of each 'compare' step,
        at the lesson's settings and those its 'set' steps made by then (what the view serves, and
        what the lesson's text is checked against)."""
        base = self.base(defaults)
        runs: list[tuple[int, str, Scenario]] = []
        for i, step in enumerate(self.steps):
            a = step.action
            if a is None or a.kind not in ("start", "compare"):
                continue
            task = base.with_overrides(self.settings_at(i, base))
            if a.kind == "start":
                runs.append((i, "live", task))
            else:
                spec = a.comparison
                runs += [(i, n, sc) for n, sc in zip(spec.names, spec.scenarios(task), strict=True)]
        return runs

    @model_validator(mode="after")
    def _check(self) -> Lesson:
        sc = self.base()
        for i, step in enumerate(self.steps):
            a = step.action
            if a is None:
                continue
            try:
                if a.kind == "set":
                    sc = sc.with_overrides(a.overrides)
                elif a.kind == "compare":
                    a.comparison.scenarios(sc)
            except ValueError as exc:
                raise ValueError(f"step {i + 1}: {exc}") from exc
        return self


def scenario_value(sc: Scenario, dotted: str) -> Any:
    """The JSON value of a dotted scenario key, e.g. ``scenario_value(sc, "control.law")``."""
    node: Any = sc.model_dump(mode="json")
    for part in dotted.split("."):
        node = node[part]
    return node


def list_lessons() -> list[str]:
    """Names of the lesson files shipped in assets/lessons, in teaching order (file names sort)."""
    return sorted(p.stem for p in LESSON_DIR.glob("*.yaml"))


def load_lesson(name_or_path: str | Path) -> Lesson:
    """Load and validate a lesson by name (assets/lessons/NAME.yaml) or by path."""
    return load_named_yaml(Lesson, LESSON_DIR, name_or_path, "lesson")
