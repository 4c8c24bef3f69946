"""Lighting over a run: the scenario's base lighting and its scheduled changes, blended per step."""

from __future__ import annotations

import numpy as np

from ..scenarios import LightingSpec, SpotSpec, WorldSpec
from ..world.lighting import Lighting, Spot


def _blend(a: LightingSpec, b: LightingSpec, w: float) -> LightingSpec:
    """Linear blend of two lighting specs (a spot fades in/out through its strength)."""
    if w <= 0.0:
        return a
    if w >= 1.0:
        return b
    mix = {}
    for name in ("ambient", "diffuse", "gain", "bias", "specular"):
        mix[name] = (1 - w) * getattr(a, name) + w * getattr(b, name)
    for name in ("position", "color_gain"):
        mix[name] = tuple((1 - w) * np.asarray(getattr(a, name)) + w * np.asarray(getattr(b, name)))
    sa = a.spot or (b.spot and SpotSpec(**{**b.spot.model_dump(), "strength": 0.0}))
    sb = b.spot or (a.spot and SpotSpec(**{**a.spot.model_dump(), "strength": 0.0}))
    spot = None
    if sa is not None and sb is not None:
        spot = SpotSpec(
            position=tuple((1 - w) * np.asarray(sa.position) + w * np.asarray(sb.position)),
            radius=(1 - w) * sa.radius + w * sb.radius,
            strength=(1 - w) * sa.strength + w * sb.strength,
        )
    return LightingSpec(kind=b.kind if w >= 0.5 else a.kind, spot=spot, **mix)


def spec_at(world: WorldSpec, k: int) -> LightingSpec:
    """The lighting spec in force at step k (changes applied in order)."""
    spec = world.lighting
    for change in world.lighting_changes:
        w = (k - change.at_step) / change.ramp_steps
        spec = _blend(spec, change.to, float(np.clip(w, 0.0, 1.0)))
    return spec


def to_lighting(spec: LightingSpec) -> Lighting:
    """The world's Lighting for a spec."""
    spot = None
    if spec.spot is not None and spec.spot.strength > 0:
        spot = Spot(
            position=spec.spot.position, radius=spec.spot.radius, strength=spec.spot.strength
        )
    return Lighting(
        ambient=spec.ambient,
        diffuse=spec.diffuse,
        kind=spec.kind,
        position=spec.position,
        gain=spec.gain,
        bias=spec.bias,
        spot=spot,
        color_gain=spec.color_gain,
        specular=spec.specular,
    )


def lighting_at(world: WorldSpec, k: int) -> Lighting:
    return to_lighting(spec_at(world, k))
