"""Named, validated scenario configurations (pydantic) and their YAML files in ``assets/scenarios``.

A scenario says everything a run needs: the world (shape, textures, lighting and its changes, noise),
the TRUE camera that renders and the ASSUMED one (K̂) given to the estimator and the controller, the
initial displacement, the robot, the estimator options, the control law and the stopping rules.

The initial displacement is the pose of the initial camera in the reference camera frame, T_c*c,
translation in cm and rotation vector θu in degrees (docs/design.md §2).  Units at this edge are cm and
degrees; everything inside is metres and radians.
"""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Annotated, Any, Literal, TypeVar, get_args

import numpy as np
import yaml
from pydantic import BaseModel, ConfigDict, Field, ValidationInfo, field_validator, model_validator

from .association import Method, Metric
from .camera import Camera
from .control.options import ControllerOptions, ErrorName, LawName
from .control.photometric import InteractionName, PhotometricLawName, PhotometricOptions
from .estimation.options import INT_BOUNDS, EstimatorOptions, FeatureEstimatorOptions, Parallax, Photometric
from .geometry import make_pose, so3_exp
from .shipped import asset_dir

M = TypeVar("M", bound=BaseModel)
SCENARIO_DIR = asset_dir("scenarios")

Position = Annotated[float, Field(ge=-100.0, le=100.0, description="m")]
Vec3 = tuple[Position, Position, Position]
Pixel = Annotated[float, Field(ge=-4096.0, le=4096.0, description="px")]
ChannelGain = Annotated[float, Field(ge=0.0, le=5.0)]
Cm = Annotated[float, Field(ge=-1000.0, le=1000.0)]
Deg = Annotated[float, Field(ge=-360.0, le=360.0)]
Steps = Annotated[int, Field(ge=0, le=100_000)]

# The cost bound of a scenario named over the network (see :func:`served`): a run costs about
# pixels × steps (one render and one registration per step; supersampling is a renderer option, not
# a scenario field, so its factor is 1; mesh resolutions are fixed per shape, not scenario fields).
MAX_PIXELS = 1024 * 768
MAX_PIXEL_STEPS = 1_000_000_000


class _Model(BaseModel):
    model_config = ConfigDict(extra="forbid", validate_assignment=True, allow_inf_nan=False)


class TrueCamera(_Model):
    """The camera that renders (true intrinsics). u0/v0 default to the image centre."""

    width: int = Field(640, ge=32, le=2048)
    height: int = Field(480, ge=32, le=2048)
    au: float = Field(500.0, gt=10.0, le=10000.0)
    av: float = Field(500.0, gt=10.0, le=10000.0)
    u0: Pixel | None = None
    v0: Pixel | None = None

    def camera(self) -> Camera:
        u0 = (self.width - 1) / 2.0 if self.u0 is None else self.u0
        v0 = (self.height - 1) / 2.0 if self.v0 is None else self.v0
        return Camera(width=self.width, height=self.height, au=self.au, av=self.av, u0=u0, v0=v0)


class AssumedCamera(_Model):
    """The assumed intrinsics K̂ given to the estimator and the controller (calibration errors)."""

    au: float = Field(500.0, gt=10.0, le=10000.0)
    av: float = Field(500.0, gt=10.0, le=10000.0)
    u0: Pixel | None = None
    v0: Pixel | None = None

    def camera(self, true: TrueCamera) -> Camera:
        u0 = (true.width - 1) / 2.0 if self.u0 is None else self.u0
        v0 = (true.height - 1) / 2.0 if self.v0 is None else self.v0
        return Camera(width=true.width, height=true.height, au=self.au, av=self.av, u0=u0, v0=v0)


class SpotSpec(_Model):
    position: Vec3 = (0.05, -0.05, -0.1)
    radius: float = Field(0.08, gt=0.0, le=5.0)
    strength: float = Field(0.6, ge=0.0, le=5.0)


class LightingSpec(_Model):
    """Lighting of the world (see dvs_core.world.lighting.Lighting for the model)."""

    ambient: float = Field(1.0, ge=0.0, le=5.0)
    diffuse: float = Field(0.0, ge=0.0, le=5.0)
    kind: Literal["point", "directional"] = "point"
    position: Vec3 = (0.3, -0.5, -1.0)
    gain: float = Field(1.0, ge=0.0, le=5.0)
    bias: float = Field(0.0, ge=-255.0, le=255.0)
    spot: SpotSpec | None = None
    color_gain: tuple[ChannelGain, ChannelGain, ChannelGain] = (1.0, 1.0, 1.0)
    specular: float = Field(0.0, ge=0.0, le=5.0)


class LightingChange(_Model):
    """From step ``at_step`` on, blend linearly over ``ramp_steps`` steps to ``to``."""

    at_step: Steps = 0
    ramp_steps: int = Field(1, ge=1, le=100_000)
    to: LightingSpec


class WorldSpec(_Model):
    shape: Literal["saddle", "plane", "sphere_cap", "cylinder", "terrain"] = "saddle"
    size: float = Field(0.5, gt=0.01, le=5.0)
    curvature: float = Field(1.0, ge=-20.0, le=20.0)
    texture: str = Field("bark", max_length=4096, description="a shipped texture name (or, locally, a path)")
    background_texture: str = Field("granite", max_length=4096)
    background: bool = True
    distance: float = Field(1.0, gt=0.1, le=10.0, description="reference camera to object centre, m")
    seed: int = Field(0, ge=0, le=2**32 - 1)
    noise_sigma: float = Field(0.5, ge=0.0, le=50.0, description="camera noise, grey levels")
    color: bool = False
    lighting: LightingSpec = LightingSpec()
    lighting_changes: list[LightingChange] = Field([], max_length=32)

    @field_validator("texture", "background_texture")
    @classmethod
    def _known_texture(cls, name: str, info: ValidationInfo) -> str:
        """A name of the shipped set; an image file path only where the context allows it.

        Served (see :func:`served`), only the paths its trusted base already holds are allowed and the
        file system is never consulted, so the answer does not depend on what exists on disk."""
        from .world.textures import TEXTURES

        files = (info.context or {}).get("texture_files")
        if name in TEXTURES or (name in files if files is not None else _is_file(name)):
            return name
        shown = name if len(name) <= 64 else name[:61] + "..."
        raise ValueError(f"unknown texture {shown!r}; choose from {', '.join(sorted(TEXTURES))}")


def _is_file(name: str) -> bool:
    try:
        return Path(name).is_file()
    except (OSError, ValueError):  # too long, embedded NUL, ...
        return False


class InitialPose(_Model):
    """T_c*c: initial camera in the reference camera frame (cm, degrees)."""

    translation_cm: tuple[Cm, Cm, Cm] = (0.0, 0.0, 0.0)
    rotation_deg: tuple[Deg, Deg, Deg] = (0.0, 0.0, 0.0)

    def pose(self) -> np.ndarray:
        return make_pose(so3_exp(np.radians(self.rotation_deg)), np.asarray(self.translation_cm) / 100.0)


FIG2_INITIAL = InitialPose(translation_cm=(-20.95, 21.77, -58.94), rotation_deg=(12.00, -9.60, 30.00))
"""The paper's Fig. 2 initial pose T_c*c (66.2 cm, 33.7°; docs/design.md §2), the one copy in code: the
scenarios paper-fig2-*.yaml hold the same numbers (tests/sim/test_scenarios.py checks it)."""


def _options_int(name: str, description: str = "") -> Any:
    """An integer field of :class:`EstimatorOptions` with its default and its one range (INT_BOUNDS)."""
    lo, hi = INT_BOUNDS[name]
    return Field(getattr(_ESTIMATOR_DEFAULTS, name), ge=lo, le=hi, description=description or None)


_ESTIMATOR_DEFAULTS, _FEATURE_DEFAULTS = EstimatorOptions(), FeatureEstimatorOptions()


class EstimatorSpec(_Model):
    """The estimator of the run; choices, defaults and ranges are those of the estimators' options
    (:mod:`dvs_core.estimation.options`)."""

    kind: Literal["direct", "features"] = "direct"
    parallax: Parallax = _ESTIMATOR_DEFAULTS.parallax
    photometric: Photometric = _ESTIMATOR_DEFAULTS.photometric
    surface_degree: int = _options_int("surface_degree", "degree of the gain surface S of (30)")
    robust: bool = _ESTIMATOR_DEFAULTS.robust
    pyramid_levels: int = _options_int("pyramid_levels")
    template_fraction: float = Field(
        0.8, gt=0.05, le=1.0, description="template = this fraction of the object's bounding box"
    )
    association: Method = _FEATURE_DEFAULTS.method
    association_metric: Metric = _FEATURE_DEFAULTS.metric


class ControlSpec(_Model):
    """Control error, law and gains.  Each law works with its defaults: the planned law (27) with
    λ = γ = 10 of (28), the proportional law (20) with λ_v = λ_ω = 10 (the same rate near the goal,
    where (28) tends to λ I; with λ = 1 Fig. 2 was still 40–140 mm away after 600 steps)."""

    error: ErrorName = "nonmetric"
    law: LawName = "planned"
    lambda_v: float = Field(
        10.0, gt=0.0, le=100.0, description="λ_v of the proportional law (20)-(21); default = the λ of (28)"
    )
    lambda_w: float = Field(
        10.0, gt=0.0, le=100.0, description="λ_ω of the proportional law (20)-(21); default = the λ of (28)"
    )
    lam: float = Field(10.0, gt=0.0, le=100.0, description="λ of the variable gain (28)")
    gamma: float = Field(10.0, ge=0.0, le=1000.0, description="γ of the variable gain (28)")
    waypoints: int = Field(100, ge=1, le=100000, description="T of the planned path (24)/(26)")
    geodesic: bool = True
    max_linear: float = Field(1.0, gt=0.0, le=10.0, description="m/s")
    max_angular: float = Field(2.0, gt=0.0, le=20.0, description="rad/s")

    def options(self, dt: float) -> ControllerOptions:
        """The controller's options (the same fields) with the run's control period."""
        return ControllerOptions(**self.model_dump(), dt=dt)


_PHOTOMETRIC_DEFAULTS = PhotometricOptions()


class PhotometricSpec(_Model):
    """Photometric visual servoing (Collewet & Marchand 2011), the run's method when ``method`` is
    "photometric"; defaults and meanings are those of
    :class:`~dvs_core.control.photometric.PhotometricOptions` (ViSP's example), except
    ``sse_threshold``: off by default, because the shipped worlds are noisy (σ = 0.5 grey on I and on
    I*) and their Σe² never falls to ViSP's 10⁴ at the goal; the run stops on its settled step
    instead (``stop.tol_v``, ``stop.tol_w``)."""

    law: PhotometricLawName = _PHOTOMETRIC_DEFAULTS.law
    interaction: InteractionName | None = _PHOTOMETRIC_DEFAULTS.interaction
    gain: float = Field(
        _PHOTOMETRIC_DEFAULTS.gain, gt=0.0, le=1000.0, description="λ of the photometric law, 1/s"
    )
    mu: float = Field(_PHOTOMETRIC_DEFAULTS.mu, ge=0.0, le=100.0, description="Levenberg–Marquardt μ")
    mu_final: float = Field(_PHOTOMETRIC_DEFAULTS.mu_final, ge=0.0, le=100.0, description="μ after mu_steps")
    mu_steps: int = Field(_PHOTOMETRIC_DEFAULTS.mu_steps, ge=0, le=100_000)
    depth: float = Field(
        _PHOTOMETRIC_DEFAULTS.depth, gt=0.01, le=100.0, description="the ASSUMED depth Z of every pixel, m"
    )
    border: int = Field(
        _PHOTOMETRIC_DEFAULTS.border, ge=3, le=256, description="pixels left out at each edge"
    )
    sse_threshold: float | None = Field(
        None, gt=0.0, le=1e12, description="stop when Σ(I − I*)² ≤ this, grey² (ViSP: 1e4); off if null"
    )

    def options(self, max_steps: int) -> PhotometricOptions:
        """The law's options (the same fields) with the run's step budget."""
        return PhotometricOptions(**self.model_dump(), max_steps=max_steps)


class StopSpec(_Model):
    tol_v: float = Field(
        1e-4,
        gt=0.0,
        le=1.0,
        description="stop when ‖ε_v‖ < tol_v ... (ε and the mean ε of the last 10 steps)",
    )
    tol_w: float = Field(1e-4, gt=0.0, le=1.0, description="... and ‖ε_ω‖ < tol_w")
    max_steps: int = Field(600, ge=1, le=100000)
    min_visible: float = Field(0.5, gt=0.0, le=1.0, description="fail when less of the template is seen")


class RobotSpec(_Model):
    kind: Literal["free", "arm", "unicycle"] = "free"
    mounting_offset: float = Field(0.08, ge=0.005, le=1.0, description="unicycle: assumed off-axle m")
    true_mounting_offset: float | None = Field(None, ge=0.005, le=1.0)
    axle_length: float = Field(0.40, gt=0.0, le=2.0)


class Scenario(_Model):
    name: str = Field("custom", max_length=64)
    description: str = Field("", max_length=2000)
    world: WorldSpec = WorldSpec()
    camera: TrueCamera = TrueCamera()
    assumed: AssumedCamera = AssumedCamera()
    initial: InitialPose = InitialPose()
    robot: RobotSpec = RobotSpec()
    method: Literal["dvs", "photometric"] = Field(
        "dvs",
        description="dvs: the paper's estimation (Section IV) and control (Section III); photometric: "
        "photometric visual servoing (Collewet & Marchand 2011), the baseline",
    )
    estimator: EstimatorSpec = EstimatorSpec()
    control: ControlSpec = ControlSpec()
    photometric: PhotometricSpec = PhotometricSpec()
    stop: StopSpec = StopSpec()
    dt: float = Field(0.01, gt=0.0, le=1.0, description="control period, s")

    @model_validator(mode="after")
    def _check(self, info: ValidationInfo) -> Scenario:
        if self.control.law == "planned" and self.control.waypoints * self.dt <= 0:
            raise ValueError("control.waypoints: must be positive for the planned law")
        limits = (info.context or {}).get("cost")
        if limits is not None:
            self._check_cost(*limits)
        return self

    @property
    def pixels(self) -> int:
        return self.camera.width * self.camera.height

    def _check_cost(self, max_pixels: int, max_pixel_steps: int) -> None:
        if self.pixels > max_pixels:
            raise ValueError(
                f"camera: {self.camera.width}×{self.camera.height} = {self.pixels} pixels is over the bound "
                f"of {max_pixels} pixels"
            )
        cost = self.pixels * self.stop.max_steps
        if cost > max_pixel_steps:
            raise ValueError(
                f"stop.max_steps: pixels × steps = {self.pixels} × {self.stop.max_steps} = {cost:.3g} is "
                f"over the bound of {max_pixel_steps:.3g} (at most {max_pixel_steps // self.pixels} steps "
                "at this image size)"
            )

    def with_overrides(
        self, overrides: dict[str, Any] | list[str], *, context: dict[str, Any] | None = None
    ) -> Scenario:
        """A validated copy with dotted-key overrides, e.g. {"control.lam": 5} or ["assumed.au=900"].

        ``context`` is the pydantic validation context, e.g. :func:`served` for a request from the
        network."""
        data = self.model_dump()
        items = parse_assignments(overrides) if isinstance(overrides, list) else overrides
        for key, value in items.items():
            node = data
            model: type[BaseModel] | None = Scenario
            parts = key.split(".")
            for p in parts[:-1]:
                if not isinstance(node, dict) or p not in node or model is None:
                    raise ValueError(f"unknown scenario field {key!r}")
                model = _submodel(model, p)
                if node[p] is None and model is not None:  # e.g. world.lighting.spot.radius, no spot yet
                    node[p] = model().model_dump()
                node = node[p]
            if not isinstance(node, dict) or parts[-1] not in node:
                raise ValueError(f"unknown scenario field {key!r}")
            node[parts[-1]] = value
        return Scenario.model_validate(data, context=context)


def served(base: Scenario | None = None) -> dict[str, Any]:
    """The validation context for a scenario asked for over the network (REST, the browser view).

    Textures are names of the shipped set only (an image path stays a CLI and library feature: those
    the trusted ``base`` — e.g. the scenario ``dvs serve`` was started with — already holds stay
    allowed) and the run is bounded: at most MAX_PIXELS pixels and MAX_PIXEL_STEPS pixels × steps
    (or ``base``'s own, if larger).
    """
    from .world.textures import TEXTURES

    files = set()
    pixels, pixel_steps = MAX_PIXELS, MAX_PIXEL_STEPS
    if base is not None:
        files = {t for t in (base.world.texture, base.world.background_texture) if t not in TEXTURES}
        pixels = max(pixels, base.pixels)
        pixel_steps = max(pixel_steps, base.pixels * base.stop.max_steps)
    return {"texture_files": frozenset(files), "cost": (pixels, pixel_steps)}


def _submodel(model: type[BaseModel], name: str) -> type[BaseModel] | None:
    """The pydantic model class of field ``name`` (unwrapping ``X | None``), or None."""
    ann = model.model_fields[name].annotation
    for cand in (ann, *get_args(ann)):
        if isinstance(cand, type) and issubclass(cand, BaseModel):
            return cand
    return None


def parse_assignments(items: list[str]) -> dict[str, Any]:
    """Parse ["a.b=1", "c=[1,2,3]"] into {"a.b": 1, "c": [1, 2, 3]} (values read as YAML)."""
    out: dict[str, Any] = {}
    for item in items:
        if "=" not in item:
            raise ValueError(f"override {item!r} is not of the form key=value")
        key, value = item.split("=", 1)
        out[key.strip()] = yaml.safe_load(value)
    return out


def add_overrides_argument(parser: argparse.ArgumentParser, help: str | None = None) -> None:
    """The ``--set KEY=VALUE`` option (repeatable) shared by the command-line tools."""
    parser.add_argument(
        "--set",
        dest="overrides",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help=help or "override a scenario field, e.g. --set assumed.au=900 --set control.law=proportional",
    )


def list_scenarios() -> list[str]:
    """Names of the scenario files shipped in assets/scenarios."""
    return sorted(p.stem for p in SCENARIO_DIR.glob("*.yaml"))


def load_named_yaml(model: type[M], directory: Path, name_or_path: str | Path, kind: str) -> M:
    """A ``model`` validated from ``directory/NAME.yaml`` (a name: no suffix) or from a path; ``kind``
    names it in the errors ("scenario", "lesson")."""
    path = Path(name_or_path)
    if not path.suffix:
        path = directory / f"{name_or_path}.yaml"
    if not path.exists():
        shipped = ", ".join(sorted(p.stem for p in directory.glob("*.yaml")))
        raise ValueError(f"unknown {kind} {name_or_path!r}; choose from {shipped}")
    try:
        data = yaml.safe_load(path.read_text()) or {}
    except yaml.YAMLError as exc:
        raise ValueError(f"{kind} file {path} is not valid YAML: {exc}") from exc
    except (OSError, UnicodeDecodeError) as exc:
        raise ValueError(f"cannot read {kind} file {path}: {getattr(exc, 'strerror', None) or exc}") from exc
    if not isinstance(data, dict):
        raise ValueError(f"{kind} file {path} must hold a mapping of fields, not a {type(data).__name__}")
    data.setdefault("name", path.stem)
    return model.model_validate(data)


def small_images(assumed_au: float, assumed_av: float) -> dict[str, float]:
    """Overrides for quick runs (the tests, ``--quick`` examples): 320×240 images with the true focal
    lengths halved, the view of the 640×480 scenarios at a quarter of the pixels, and the assumed K̂
    (α̂u, α̂v) — e.g. a scenario's own halved: plane 275/260, Fig. 2 450/400."""
    camera = {"camera.width": 320, "camera.height": 240, "camera.au": 250.0, "camera.av": 250.0}
    return {**camera, "assumed.au": float(assumed_au), "assumed.av": float(assumed_av)}


def load_scenario(name_or_path: str | Path) -> Scenario:
    """Load and validate a scenario by name (assets/scenarios/NAME.yaml) or by path."""
    return load_named_yaml(Scenario, SCENARIO_DIR, name_or_path, "scenario")
