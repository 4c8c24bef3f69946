"""Named, validated scenario configurations (pydantic) and their YAML files in ``assets/scenarios``.

A scenario says everything a run needs: the world (shape, textures, lighting and its changes, noise),
the TRUE camera that renders and the ASSUMED one (K̂) given to the estimator and the controller, the
initial displacement, the robot, the estimator options, the control law and the stopping rules.

The initial displacement is the pose of the initial camera in the reference camera frame, T_c*c,
translation in cm and rotation vector θu in degrees (DESIGN.md §2).  Units at this edge are cm and
degrees; everything inside is metres and radians.
"""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any, Literal, get_args

import numpy as np
import yaml
from pydantic import BaseModel, ConfigDict, Field, field_validator, model_validator

from .camera import Camera
from .geometry import make_pose, so3_exp

SCENARIO_DIR = Path(__file__).resolve().parent.parent / "assets" / "scenarios"

Vec3 = tuple[float, float, float]


class _Model(BaseModel):
    model_config = ConfigDict(extra="forbid", validate_assignment=True)


class TrueCamera(_Model):
    """The camera that renders (true intrinsics). u0/v0 default to the image centre."""

    width: int = Field(640, ge=32, le=2048)
    height: int = Field(480, ge=32, le=2048)
    au: float = Field(500.0, gt=10.0, le=10000.0)
    av: float = Field(500.0, gt=10.0, le=10000.0)
    u0: float | None = None
    v0: float | None = None

    def camera(self) -> Camera:
        u0 = (self.width - 1) / 2.0 if self.u0 is None else self.u0
        v0 = (self.height - 1) / 2.0 if self.v0 is None else self.v0
        return Camera(width=self.width, height=self.height, au=self.au, av=self.av, u0=u0, v0=v0)


class AssumedCamera(_Model):
    """The assumed intrinsics K̂ given to the estimator and the controller (calibration errors)."""

    au: float = Field(500.0, gt=10.0, le=10000.0)
    av: float = Field(500.0, gt=10.0, le=10000.0)
    u0: float | None = None
    v0: float | None = None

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
    color_gain: Vec3 = (1.0, 1.0, 1.0)
    specular: float = Field(0.0, ge=0.0, le=5.0)


class LightingChange(_Model):
    """From step ``at_step`` on, blend linearly over ``ramp_steps`` steps to ``to``."""

    at_step: int = Field(0, ge=0)
    ramp_steps: int = Field(1, ge=1)
    to: LightingSpec


class WorldSpec(_Model):
    shape: Literal["saddle", "plane", "sphere_cap", "cylinder", "terrain"] = "saddle"
    size: float = Field(0.5, gt=0.01, le=5.0)
    curvature: float = Field(1.0, ge=-20.0, le=20.0)
    texture: str = "bark"
    background_texture: str = "granite"
    background: bool = True
    distance: float = Field(1.0, gt=0.1, le=10.0, description="reference camera to object centre, m")
    seed: int = 0
    noise_sigma: float = Field(0.5, ge=0.0, le=50.0, description="camera noise, grey levels")
    color: bool = False
    lighting: LightingSpec = LightingSpec()
    lighting_changes: list[LightingChange] = []

    @field_validator("texture", "background_texture")
    @classmethod
    def _known_texture(cls, name: str) -> str:
        from .world.textures import TEXTURES

        if name not in TEXTURES and not Path(name).is_file():
            raise ValueError(f"unknown texture {name!r}; choose from {', '.join(sorted(TEXTURES))}")
        return name


class InitialPose(_Model):
    """T_c*c: initial camera in the reference camera frame (cm, degrees)."""

    translation_cm: Vec3 = (0.0, 0.0, 0.0)
    rotation_deg: Vec3 = (0.0, 0.0, 0.0)

    def pose(self) -> np.ndarray:
        return make_pose(so3_exp(np.radians(self.rotation_deg)), np.asarray(self.translation_cm) / 100.0)


class EstimatorSpec(_Model):
    kind: Literal["direct", "features"] = "direct"
    parallax: Literal["auto", "on", "off"] = "auto"
    photometric: Literal["none", "gain_bias", "surface"] = "gain_bias"
    surface_degree: int = Field(3, ge=1, le=4, description="degree of the gain surface S of (30)")
    robust: bool = False
    pyramid_levels: int = Field(3, ge=1, le=6)
    template_fraction: float = Field(
        0.8, gt=0.05, le=1.0, description="template = this fraction of the object's bounding box"
    )
    association: Literal["nn", "jcbb"] = "jcbb"
    association_metric: Literal["smd", "ml"] = "ml"


class ControlSpec(_Model):
    """Control error, law and gains.  Each law works with its defaults: the planned law (27) with
    λ = γ = 10 of (28), the proportional law (20) with λ_v = λ_ω = 10 (the same rate near the goal,
    where (28) tends to λ I; with λ = 1 Fig. 2 was still 40–140 mm away after 600 steps)."""

    error: Literal["nonmetric", "modified", "plane", "pose"] = "nonmetric"
    law: Literal["proportional", "planned"] = "planned"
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


class StopSpec(_Model):
    tol_v: float = Field(1e-4, gt=0.0, le=1.0, description="stop when ‖ε_v‖ < tol_v ...")
    tol_w: float = Field(1e-4, gt=0.0, le=1.0, description="... and ‖ε_ω‖ < tol_w")
    max_steps: int = Field(600, ge=1, le=100000)
    min_visible: float = Field(0.5, gt=0.0, le=1.0, description="fail when less of the template is seen")


class RobotSpec(_Model):
    kind: Literal["free", "arm", "unicycle"] = "free"
    mounting_offset: float = Field(0.08, ge=0.005, le=1.0, description="unicycle: assumed off-axle m")
    true_mounting_offset: float | None = Field(None, ge=0.005, le=1.0)
    axle_length: float = Field(0.40, gt=0.0, le=2.0)


class Scenario(_Model):
    name: str = "custom"
    description: str = ""
    world: WorldSpec = WorldSpec()
    camera: TrueCamera = TrueCamera()
    assumed: AssumedCamera = AssumedCamera()
    initial: InitialPose = InitialPose()
    robot: RobotSpec = RobotSpec()
    estimator: EstimatorSpec = EstimatorSpec()
    control: ControlSpec = ControlSpec()
    stop: StopSpec = StopSpec()
    dt: float = Field(0.01, gt=0.0, le=1.0, description="control period, s")

    @model_validator(mode="after")
    def _check(self) -> Scenario:
        if self.control.law == "planned" and self.control.waypoints * self.dt <= 0:
            raise ValueError("control.waypoints: must be positive for the planned law")
        return self

    def with_overrides(self, overrides: dict[str, Any] | list[str]) -> Scenario:
        """A validated copy with dotted-key overrides, e.g. {"control.lam": 5} or ["assumed.au=900"]."""
        data = self.model_dump()
        items = parse_assignments(overrides) if isinstance(overrides, list) else overrides
        for key, value in items.items():
            node, model = data, Scenario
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
        return Scenario.model_validate(data)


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


def load_scenario(name_or_path: str | Path) -> Scenario:
    """Load and validate a scenario by name (assets/scenarios/NAME.yaml) or by path."""
    path = Path(name_or_path)
    if not path.suffix:
        path = SCENARIO_DIR / f"{name_or_path}.yaml"
    if not path.exists():
        raise ValueError(f"unknown scenario {name_or_path!r}; choose from {', '.join(list_scenarios())}")
    try:
        data = yaml.safe_load(path.read_text()) or {}
    except yaml.YAMLError as exc:
        raise ValueError(f"scenario file {path} is not valid YAML: {exc}") from exc
    data.setdefault("name", path.stem)
    return Scenario.model_validate(data)
