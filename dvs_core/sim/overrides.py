"""What a run's scenario changed from its shipped file: the overrides a figure's title and the
browser view name (so a plot or a page never passes the file's description off as the run's)."""

from __future__ import annotations

from functools import lru_cache
from typing import Any

from ..scenarios import list_scenarios, load_scenario

UNNAMED = ("name", "description")  # scenario keys that are labels, not settings


def _flat(node: Any, prefix: str = "") -> dict[str, Any]:
    if not isinstance(node, dict):
        return {prefix[:-1]: node}
    return {k: v for key, sub in node.items() for k, v in _flat(sub, f"{prefix}{key}.").items()}


def overrides_of(scenario: dict[str, Any]) -> dict[str, Any]:
    """The dotted keys where a run's scenario (``RunResult.scenario``) differs from the shipped
    scenario file of its name ({} for a scenario that is not shipped: there is nothing to differ from).
    A sub-model present on one side only (e.g. a spot light) is one key."""
    name = scenario.get("name")
    if name not in list_scenarios():
        return {}
    shipped = _shipped(name)
    ran = _flat(scenario)
    keys = [k for k in dict.fromkeys([*ran, *shipped]) if k.split(".")[0] not in UNNAMED]
    return {k: ran.get(k) for k in keys if ran.get(k) != shipped.get(k)}


@lru_cache(maxsize=32)
def _shipped(name: str) -> dict[str, Any]:
    """The flattened shipped scenario ``name`` (the files do not change while the process runs)."""
    return _flat(load_scenario(name).model_dump(mode="json"))
