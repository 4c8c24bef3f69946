"""The demonstrator's settings: REST/GUI sections over the engine's one source of truth, the Scenario.

Each section (gains, calibration, lighting, method) is a pydantic model whose fields carry the
scenario's own constraints (a bad value is a 422 naming the field and its range), a reader that
builds it from a Scenario and a writer that turns a partial update (None = unchanged) into the
dotted-key overrides the engine applies.

Live sections — the gains of (20)-(21) and (28), the assumed K̂, the lighting — change the running
loop.  The method section (control error (12)/(16)/(9)/(4), planned path (24)/(26) on/off and its
length T, estimator options) defines a new run: applying it resets.

Every field's description names its equation (:data:`DOCS`): the REST docs show it and the browser
view uses it as the control's hint.  Each field's example is the shipped default (Swagger UI would
otherwise fill a request body with a bound, e.g. γ = 1000).
"""

from __future__ import annotations

import copy
from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING, Annotated, Any, Literal, get_args, get_origin

from pydantic import BaseModel, ConfigDict, Field, TypeAdapter, WithJsonSchema, create_model
from pydantic.fields import FieldInfo

from dvs_core.control.errors import CONTROL_ERRORS
from dvs_core.scenarios import (
    AssumedCamera,
    ChannelGain,
    ControlSpec,
    EstimatorSpec,
    LightingSpec,
    PhotometricSpec,
    Pixel,
    Position,
    Scenario,
    SpotSpec,
)

Overrides = dict[str, Any]
STRICT = ConfigDict(extra="forbid", allow_inf_nan=False)  # unknown fields and NaN/±inf are a 422


ERROR_LABELS = {  # the control errors as the GUI and the docs name them: with their equations
    key: f"{key} {spec.equations}" + (", oracle" if spec.oracle else "")
    for key, spec in CONTROL_ERRORS.items()
}
_LIVE, _RESETS = "Live: the running loop changes at once.", "Changing it starts a new run (reset)."

DOCS: dict[str, str] = {  # field -> description (REST docs, GUI hints), each naming its equation or paper
    "lambda_v": f"λ_v of the proportional law (20)-(21), v = λ_v ε_v (path planning off). {_LIVE}",
    "lambda_w": f"λ_ω of the proportional law (20)-(21), ω = λ_ω ε_ω (path planning off). {_LIVE}",
    "lam": f"λ of the variable gain (28) of the time-varying law (27) (path planning on). {_LIVE}",
    "gamma": f"γ of the variable gain (28), λ_ω = λ exp(−γ‖ε_v‖): rotate less while far. {_LIVE}",
    "error": "Control error: "
    + "; ".join(ERROR_LABELS.values())
    + ". nonmetric = the paper's ε (12); modified = ε' of Remark 3.2; plane = Benhimane & Malis's ε_Π; "
    f"pose = ε̄ (4) from the TRUE pose, a ground-truth baseline. {_RESETS}",
    "law": "planned: the time-varying law (27) tracks the path (24) of ε_v, ε_ω replanned by (26); "
    f"proportional: the law (20)-(21). {_RESETS}",
    "waypoints": f"T of the planned path (24)/(26), in control steps (the paper: 100). {_RESETS}",
    "parallax": "The parallax ρ* of the warp (29): auto detects a planar object (ρ* ≡ 0), on estimates "
    f"it, off forces the planar model (a homography). {_RESETS}",
    "photometric": "The photometric model (30): none, gain_bias (one gain and one bias per channel) or "
    f"surface (a smooth gain surface S). {_RESETS}",
    "robust": f"Robust (Tukey) weights in the registration (32), against occlusions. {_RESETS}",
    "pyramid_levels": f"Levels of the coarse-to-fine pyramid of the registration (32). {_RESETS}",
    "method": "dvs: the paper's method, the registration (32) of the warp (29) and the control error (12); "
    "photometric: photometric visual servoing (Collewet & Marchand 2011), the image intensities as the "
    f"feature, at an assumed constant depth, the baseline of direct methods. {_RESETS}",
    "photometric_law": "The law of photometric visual servoing (Collewet & Marchand 2011): "
    "levenberg_marquardt (ViSP's example: L at I*, μ 0.01 then 0.0001), gauss_newton (L at the current "
    f"image) or esm (the mean of the two). {_RESETS}",
    "photometric_gain": "λ of the law of photometric visual servoing (Collewet & Marchand 2011), "
    f"ξ = −λ (H + μ diag H)⁻¹ Lᵀ (I − I*). {_LIVE}",
    "au": "αu of the assumed K̂, px: it enters the normalisation (11) of the control error and the "
    f"estimator. The true K renders the images (ground truth). {_LIVE}",
    "av": f"αv of the assumed K̂, px (normalisation (11)). {_LIVE}",
    "u0": f"Principal point u0 of the assumed K̂, px (normalisation (11)). {_LIVE}",
    "v0": f"Principal point v0 of the assumed K̂, px (normalisation (11)). {_LIVE}",
    "gain": "Global gain of the world's lighting: the images change, the photometric model (30) "
    f"compensates. {_LIVE}",
    "bias": f"Global bias of the world's lighting, grey levels: the β of (30) compensates. {_LIVE}",
    "color_gain": f"(r, g, b) gains of the lighting: the per-channel S of (30) compensates. {_LIVE}",
    "spot": f"A local spot light: a local change that only the gain surface S of (30) models. {_LIVE}",
    "spot_position": f"Spot light position, world frame, m (while spot is on; the S of (30)). {_LIVE}",
    "spot_radius": f"Spot light radius, m (while spot is on; the S of (30)). {_LIVE}",
    "spot_strength": f"Spot light strength (while spot is on; the S of (30)). {_LIVE}",
}


def _optional(info: FieldInfo, name: str) -> tuple[Any, Any]:
    """A scenario field's type and constraints, made optional (None = leave unchanged), described
    by DOCS[name] with the field's shipped default as its example: (annotation, FieldInfo), the
    FieldInfo typed Any as pydantic's ``Field()`` is, to stand as a field's default."""
    f = copy.copy(info)
    f.default, f.description = None, DOCS[name]
    if info.default is not None:
        f.examples = [info.default]
    assert info.annotation is not None  # every scenario field is annotated
    return info.annotation | None, f


def _field(name: str, example: Any) -> Any:
    """An optional field of ours (not a scenario field), described by DOCS[name]."""
    return Field(None, description=DOCS[name], examples=[example])


def _triple(item: Any) -> Any:
    """(a, b, c) of ``item``, documented as an array of 3 items (schemathesis 4 mis-reads the
    ``prefixItems`` pydantic writes for a tuple)."""
    one = TypeAdapter(item).json_schema()
    schema = {"type": "array", "items": one, "minItems": 3, "maxItems": 3}
    return Annotated[tuple[item, item, item], WithJsonSchema(schema)]


if TYPE_CHECKING:  # what the checker sees of the documented triples below
    Gains3 = tuple[float, float, float]
    Position3 = tuple[float, float, float]
else:
    Gains3 = _triple(ChannelGain)
    Position3 = _triple(Position)


def _get(sc: Scenario, dotted: str) -> Any:
    node: Any = sc
    for part in dotted.split("."):
        node = getattr(node, part)
    return node


@dataclass(frozen=True)
class Section:
    """One group of settings: its model, how to read it from a Scenario and how to write it back."""

    name: str
    model: type[BaseModel]
    read: Callable[[Scenario], BaseModel]
    overrides: Callable[[Scenario, BaseModel], Overrides]
    live: bool


def _mapped(name: str, doc: str, fields: dict[str, tuple[type[BaseModel], str]], *, live: bool) -> Section:
    """A section whose fields are scenario fields one-to-one; ``fields``: name -> (model, dotted key)."""
    spec: dict[str, Any] = {
        f: _optional(model.model_fields[key.rsplit(".", 1)[-1]], f) for f, (model, key) in fields.items()
    }
    model = create_model(name, __doc__=doc, __config__=STRICT, **spec)
    keys = {f: key for f, (_, key) in fields.items()}

    def read(sc: Scenario) -> BaseModel:
        return model(**{f: _get(sc, key) for f, key in keys.items()})

    def overrides(_: Scenario, update: BaseModel) -> Overrides:
        return {keys[f]: v for f, v in update.model_dump(exclude_none=True).items()}

    return Section(name.lower(), model, read, overrides, live)


GAINS = _mapped(
    "Gains",
    "Gains of the laws: λ_v, λ_ω of (20)-(21); λ, γ of the variable gain (28); λ of the photometric "
    "law. Live.",
    {
        "lambda_v": (ControlSpec, "control.lambda_v"),
        "lambda_w": (ControlSpec, "control.lambda_w"),
        "lam": (ControlSpec, "control.lam"),
        "gamma": (ControlSpec, "control.gamma"),
        "photometric_gain": (PhotometricSpec, "photometric.gain"),
    },
    live=True,
)

METHOD = _mapped(
    "Method",
    "The method: direct visual servoing (its control error, law ('planned' = path (24)/(26) on, of "
    "T = waypoints steps) and estimator options) or photometric visual servoing (its law). Changing any "
    "of these starts a new run (reset).",
    {
        "method": (Scenario, "method"),
        "photometric_law": (PhotometricSpec, "photometric.law"),
        "error": (ControlSpec, "control.error"),
        "law": (ControlSpec, "control.law"),
        "waypoints": (ControlSpec, "control.waypoints"),
        "parallax": (EstimatorSpec, "estimator.parallax"),
        "photometric": (EstimatorSpec, "estimator.photometric"),
        "robust": (EstimatorSpec, "estimator.robust"),
        "pyramid_levels": (EstimatorSpec, "estimator.pyramid_levels"),
    },
    live=False,
)

_K = AssumedCamera.model_fields


class Calibration(BaseModel):
    """The assumed intrinsics K̂ (αu, αv, u0, v0) of the estimator and the controller. Live.

    Reads report the principal point resolved (the image centre when the scenario leaves it unset).
    """

    model_config = STRICT
    au: float | None = _optional(_K["au"], "au")[1]
    av: float | None = _optional(_K["av"], "av")[1]
    u0: Pixel | None = _field("u0", 319.5)
    v0: Pixel | None = _field("v0", 239.5)


def _read_calibration(sc: Scenario) -> Calibration:
    K = sc.assumed.camera(sc.camera)
    return Calibration(au=K.au, av=K.av, u0=K.u0, v0=K.v0)


CALIBRATION = Section(
    "calibration",
    Calibration,
    _read_calibration,
    lambda _, u: {f"assumed.{k}": v for k, v in u.model_dump(exclude_none=True).items()},
    live=True,
)

_SPOT = SpotSpec.model_fields
_LIGHT = LightingSpec.model_fields
_SPOT_KEYS = {"spot_position": "position", "spot_radius": "radius", "spot_strength": "strength"}


class Lighting(BaseModel):
    """Lighting of the world: gain and bias, per-channel colour gain, the spot light. Live.

    ``spot_*`` shape the spot light and take effect while ``spot`` is on (with the spot off the
    scenario holds no spot, so they read back as the defaults)."""

    model_config = STRICT
    gain: float | None = _optional(_LIGHT["gain"], "gain")[1]
    bias: float | None = _optional(_LIGHT["bias"], "bias")[1]
    color_gain: Gains3 | None = _field("color_gain", [1.0, 1.0, 1.0])
    spot: bool | None = _field("spot", False)
    spot_position: Position3 | None = _field("spot_position", list(SpotSpec().position))
    spot_radius: float | None = _optional(_SPOT["radius"], "spot_radius")[1]
    spot_strength: float | None = _optional(_SPOT["strength"], "spot_strength")[1]


def _read_lighting(sc: Scenario) -> Lighting:
    li = sc.world.lighting
    spot = li.spot or SpotSpec()
    return Lighting(
        gain=li.gain,
        bias=li.bias,
        color_gain=li.color_gain,
        spot=li.spot is not None,
        spot_position=spot.position,
        spot_radius=spot.radius,
        spot_strength=spot.strength,
    )


def _lighting_overrides(sc: Scenario, update: BaseModel) -> Overrides:
    """The spot is written as a whole: the scenario may have none."""
    u = update.model_dump(exclude_none=True)
    out: Overrides = {f"world.lighting.{k}": u[k] for k in ("gain", "bias", "color_gain") if k in u}
    if "spot" in u or any(k in u for k in _SPOT_KEYS):
        on = u.get("spot", sc.world.lighting.spot is not None)
        spot = (sc.world.lighting.spot or SpotSpec()).model_dump()
        spot.update({attr: u[k] for k, attr in _SPOT_KEYS.items() if k in u})
        out["world.lighting.spot"] = spot if on else None
    return out


LIGHTING = Section("lighting", Lighting, _read_lighting, _lighting_overrides, live=True)

SECTIONS: dict[str, Section] = {s.name: s for s in (GAINS, CALIBRATION, LIGHTING, METHOD)}


def _allowed(prop: dict[str, Any]) -> str | None:
    """'0 < value ≤ 100', 'one of …' or None, from a JSON-schema property (tuples: their items)."""
    for alt in prop.get("anyOf", [prop]):
        alt = alt.get("prefixItems", [alt.get("items", alt)])[0]
        if "enum" in alt:
            return "one of " + ", ".join(map(str, alt["enum"]))
        lo = f"{alt['minimum']:g} ≤ " if "minimum" in alt else ""
        lo = f"{alt['exclusiveMinimum']:g} < " if "exclusiveMinimum" in alt else lo
        hi = f" ≤ {alt['maximum']:g}" if "maximum" in alt else ""
        hi = f" < {alt['exclusiveMaximum']:g}" if "exclusiveMaximum" in alt else hi
        if lo or hi:
            return f"{lo}value{hi}"
    return None


def allowed_ranges() -> dict[str, str]:
    """Field name -> allowed range of every settings field (added to the 422 messages)."""
    out: dict[str, str] = {}
    for s in SECTIONS.values():
        for name, prop in s.model.model_json_schema()["properties"].items():
            if rng := _allowed(prop):
                out[name] = rng
    return out


def describe(exc: BaseException) -> str:
    """One line per problem, 'field: message', for a ValidationError or a ValueError."""
    errors = getattr(exc, "errors", None)
    if callable(errors):
        return "; ".join(f"{'.'.join(map(str, e['loc']))}: {e['msg']}" for e in errors())
    return str(exc)


def choices(section: str, field: str) -> tuple[Any, ...]:
    """The allowed values of a Literal settings field (for dropdowns)."""
    ann = SECTIONS[section].model.model_fields[field].annotation
    literal = next(a for a in get_args(ann) if get_origin(a) is Literal)
    return get_args(literal)


def interval(section: str, field: str) -> str:
    """The allowed values of a numeric settings field as an interval, e.g. ``(10, 10000]`` (``-∞`` or
    ``∞`` for a side without a bound): what the GUI's hint and its refusals state."""
    prop = SECTIONS[section].model.model_json_schema()["properties"][field]
    alt = next(a for a in prop.get("anyOf", [prop]) if a.get("type") in ("number", "integer"))

    def side(inclusive: str, exclusive: str, unbounded: str) -> tuple[bool, str]:
        if inclusive in alt:
            return True, f"{alt[inclusive]:g}"
        return False, f"{alt[exclusive]:g}" if exclusive in alt else unbounded

    closed_lo, lo = side("minimum", "exclusiveMinimum", "-∞")
    closed_hi, hi = side("maximum", "exclusiveMaximum", "∞")
    return f"{'[' if closed_lo else '('}{lo}, {hi}{']' if closed_hi else ')'}"
