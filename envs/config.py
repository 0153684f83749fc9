"""Typed settings of the tethered-UAV staircase simulator, loaded from YAML.

All settings live in one :class:`StairConfig` dataclass tree whose fields carry the
defaults; a YAML file (``configs/staircase.yaml``) only overrides them. Every value is
validated where it enters, and an error names the offending key in dotted form
(``uav.mass``), so a bad file says what to change.

Units: m, kg, s, rad, N; world frame with z up.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import math
import types
import typing
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml

__all__ = [
    "ConfigError",
    "coerce",
    "GridConfig",
    "BoxSpec",
    "FlightSpec",
    "RailingSpec",
    "RailingStyle",
    "RobotSpec",
    "SceneConfig",
    "SimConfig",
    "UAVConfig",
    "ControllerConfig",
    "TetherConfig",
    "DisturbanceConfig",
    "FailureConfig",
    "StairConfig",
    "load_config",
    "read_yaml",
    "yaml_problem",
    "config_hash",
    "DEFAULT_CONFIG_PATH",
]

DEFAULT_CONFIG_PATH = Path(__file__).resolve().parent.parent / "configs" / "staircase.yaml"


class ConfigError(ValueError):
    """A configuration value is missing, unknown or out of range; the message names the key."""


Vec3 = tuple[float, float, float]


@dataclass(frozen=True)
class GridConfig:
    resolution: float = 0.25
    """Cell edge length [m] of the planning tessellation."""
    origin: Vec3 = (0.0, 0.0, 0.0)
    """World position [m] of the outer corner of cell (0, 0, 0)."""
    size: Vec3 = (4.0, 4.0, 6.0)
    """Extent [m] of the gridded box; must be a whole number of cells on every axis."""
    connectivity: int = 26
    """Lattice connectivity (6, 18 or 26): the env's Discrete action set."""


@dataclass(frozen=True)
class BoxSpec:
    name: str = "box"
    """Label used in errors and failure reports."""
    kind: str = "wall"
    """'wall' (walls, floors, stairs, landings) or 'railing'."""
    min: Vec3 = (0.0, 0.0, 0.0)
    """Lower corner [m]."""
    max: Vec3 = (0.1, 0.1, 0.1)
    """Upper corner [m]; every coordinate strictly above ``min``."""


@dataclass(frozen=True)
class FlightSpec:
    name: str = "flight"
    """Label of the stair flight."""
    x: tuple[float, float] = (0.0, 1.0)
    """x [m] at the bottom and at the top step (the flight runs along x either way)."""
    y: tuple[float, float] = (0.0, 1.0)
    """y range [m] (width of the flight)."""
    z: tuple[float, float] = (0.0, 1.0)
    """Floor height [m] at the bottom and at the top."""
    steps: int = 6
    """Number of steps."""
    solid: bool = False
    """True: steps are solid down to z[0] (a flight on the ground); False: a slab."""


@dataclass(frozen=True)
class RailingSpec:
    name: str = "railing"
    """Label of the railing."""
    start: Vec3 = (0.0, 0.0, 0.0)
    """Base point [m] at one end (x, y on the edge, z = floor height there)."""
    end: Vec3 = (1.0, 0.0, 0.0)
    """Base point [m] at the other end; must differ from ``start`` in x or y only."""


@dataclass(frozen=True)
class RailingStyle:
    height: float = 0.9
    """Top rail height [m] above the floor."""
    post_size: float = 0.04
    """Edge of the square posts [m]."""
    rail_size: float = 0.04
    """Edge of the square rails [m]."""
    post_spacing: float = 0.5
    """Largest distance [m] between posts."""
    mid_rail: float = 0.45
    """Height [m] of the middle rail (0 = none)."""


@dataclass(frozen=True)
class RobotSpec:
    min: Vec3 = (0.15, 1.6, 3.0)
    """Ground robot body, lower corner [m]."""
    max: Vec3 = (0.6, 2.2, 3.4)
    """Ground robot body, upper corner [m]."""
    anchor: Vec3 = (0.375, 1.875, 3.875)
    """Tether spool exit [m]; must lie in a free cell (the taut-tether model starts there)."""
    camera: Vec3 = (0.375, 1.875, 3.875)
    """Localising camera [m]; must lie in a free cell."""


@dataclass(frozen=True)
class SceneConfig:
    boxes: tuple[BoxSpec, ...] = ()
    """Axis-aligned obstacle boxes."""
    flights: tuple[FlightSpec, ...] = ()
    """Stair flights, expanded to step boxes."""
    railings: tuple[RailingSpec, ...] = ()
    """Railings, expanded to post and rail boxes."""
    railing: RailingStyle = field(default_factory=RailingStyle)
    """Railing dimensions shared by all railings."""
    slab_thickness: float = 0.2
    """Thickness [m] of non-solid flights under their steps."""
    robot: RobotSpec = field(default_factory=RobotSpec)
    """The ground robot (tether anchor and camera)."""
    poi: Vec3 = (1.0, 2.0, 3.2)
    """Point of interest [m] (sensor insertion point)."""
    viewpoints: dict[str, Vec3] = field(default_factory=dict)
    """Named good viewpoints [m]; snapped to the containing cell, which must be free."""
    start: Vec3 = (0.625, 2.125, 4.125)
    """Default UAV start [m] (snapped to its cell)."""
    goal: Any = "green"
    """Default goal: a viewpoint name or a world point [m]."""


@dataclass(frozen=True)
class SimConfig:
    physics_hz: int = 240
    """Physics rate [Hz] (pybullet time step 1/physics_hz)."""
    control_hz: int = 48
    """Controller rate [Hz]; must divide physics_hz."""
    reach_tolerance: float = 0.12
    """The last state is finished when the UAV is within this distance [m] of its centre ..."""
    settle_speed: float = 0.35
    """... and slower than this [m/s] (paper Sec. III.A: 'within an acceptable tolerance')."""
    start_hold: float = 0.5
    """Time [s] hovering at s_0 before the first move (finishing state 0)."""
    move_timeout: float = 4.0
    """A state not reached ``move_time`` + this [s] after its move began is a 'stuck' failure."""
    solver_iterations: int = 30
    """pybullet constraint solver iterations."""
    move_time: float = 0.5
    """Time [s] the reference takes for every lattice move, whatever its
    length (a lattice planner's timing: a face move of 0.25 m at 0.5 m/s, a 3-D diagonal at
    0.87 m/s, indoor speeds of a small quadrotor)."""
    acceptance_radius: float = 0.1
    """A state counts as reached when the estimated position passes
    within this distance [m] of its centre (PX4's mission acceptance radius, scaled to the
    0.25 m cells: 0.4 cell, so a reached state is nearer its own centre than any other)."""
    reference_tau: float = 0.1
    """Time constant [s] with which the reference velocity turns onto a
    new leg (first-order, position pulled back onto the leg at the critically damped rate
    1/(4 tau)). 0.1 s: the setpoint is on the new leg within ~0.3 s, well inside one
    move_time; the position loop's own bandwidth (sqrt(kp) = 2.4 rad/s) is far lower, so
    a sharp turn at speed asks for more than the vehicle can give."""


@dataclass(frozen=True)
class UAVConfig:
    mass: float = 1.0
    """Take-off mass [kg]."""
    inertia: Vec3 = (0.012, 0.012, 0.022)
    """Principal moments of inertia [kg m^2]."""
    radius: float = 0.15
    """Collision radius [m] (a sphere around the rotors); the grid is inflated by it."""
    thrust_to_weight: float = 2.2
    """Largest total thrust / weight."""
    max_torque: Vec3 = (0.6, 0.6, 0.15)
    """Largest body torques [N m]."""
    drag: float = 0.15
    """Linear aerodynamic drag coefficient [N s/m] of the airframe."""


@dataclass(frozen=True)
class ControllerConfig:
    pos_kp: Vec3 = (6.0, 6.0, 8.0)
    """Position loop proportional gains [1/s^2]."""
    pos_ki: Vec3 = (2.0, 2.0, 2.0)
    """Position loop integral gains [1/s^3]."""
    pos_kd: Vec3 = (4.0, 4.0, 5.0)
    """Position loop derivative gains [1/s]."""
    integral_limit: float = 1.0
    """Anti-windup bound on the position error integral [m s]."""
    max_tilt: float = 0.5
    """Largest commanded tilt [rad]."""
    att_kp: Vec3 = (60.0, 60.0, 8.0)
    """Attitude loop proportional gains [1/s^2] (scaled by inertia)."""
    att_kd: Vec3 = (10.0, 10.0, 3.0)
    """Attitude loop derivative gains [1/s] (scaled by inertia)."""


@dataclass(frozen=True)
class TetherConfig:
    enabled: bool = True
    """False: an untethered UAV (no chain, no tether disturbances)."""
    link_length: float = 0.4
    """Length [m] of one rigid chain link."""
    link_radius: float = 0.012
    """Collision radius [m] of a link (capsule)."""
    linear_density: float = 0.04
    """Tether mass per length [kg/m]."""
    drag: float = 0.6
    """Linear velocity damping of each link (pybullet linearDamping): air drag on the cable."""
    friction: float = 0.8
    """Link-obstacle friction coefficient (rubbing on railings)."""
    slack: float = 1.0
    """The spool keeps paid-out length = slack x straight anchor-UAV distance + slack_extra
    (near taut, as the paper's taut-tether model assumes; more slack drapes the cable on rails)."""
    slack_extra: float = 0.05
    """Extra paid-out length [m] above the straight distance."""
    reel_rate: float = 1.0
    """Largest pay-out / reel-in speed [m/s]."""
    spool_tension: float = 1.0
    """Spool brake force [N]: the anchor holds the cable with at most this force."""
    max_links: int = 24
    """Longest chain; more is clamped (the spool runs out)."""


@dataclass(frozen=True)
class DisturbanceConfig:
    turbulence_level: float = 1.25
    """The one global difficulty knob: a factor on every turbulent force and torque (free
    air, wall, gap, and the gusts' tug on the cable); how gusty the stairwell is
    (ventilation, stack effect, the UAV's own recirculation). Set once so that the good
    viewpoint paths fail in the range the paper saw; every factor's effect is then measured,
    not set. The sweep (100 trials per viewpoint path, seeds 0-99): 1.0 -> green 0.08, red
    0.57 (60 trials); 1.2 -> 0.13, 0.74; 1.3 -> 0.12, 0.81; 1.5 -> 0.35, 0.97 (60). No level
    puts both in the paper's 20-80%: green reaches 0.2 only where red is above 0.9. 1.25
    keeps red in range and green as near it as that allows."""
    turbulence_base: float = 0.015
    """Turbulent force std in free air, as a fraction of the UAV weight."""
    turbulence_wall: float = 0.20
    """Extra turbulent force std (fraction of weight) at zero clearance to a surface."""
    wall_scale: float = 0.2
    """Decay length [m] of wall turbulence with clearance."""
    turbulence_gap: float = 0.25
    """Extra turbulent force std (fraction of weight) in a gap of zero width."""
    gap_scale: float = 0.35
    """Decay length [m] of gap turbulence with the free width beyond the UAV's diameter."""
    turbulence_tau: float = 0.25
    """Correlation time [s] of the turbulence (Ornstein-Uhlenbeck)."""
    torque_ratio: float = 0.05
    """Turbulent torque std [N m] per unit of turbulent force std [N] (rotor asymmetry)."""
    loc_noise_base: float = 0.01
    """Localisation noise std [m] with full visibility."""
    loc_noise_vis: float = 0.12
    """Extra localisation noise std [m] when the UAV is fully occluded from the camera."""
    rail_clutter: float = 0.15
    """Margin [m] by which railings occlude the UAV from the camera's tracker (0 = bare bars)."""
    loc_noise_range: float = 0.01
    """Extra localisation noise std [m] per metre of paid-out tether (tether-angle estimate)."""
    loc_tau: float = 0.3
    """Correlation time [s] of the localisation error."""
    loc_latency: float = 0.1
    """Age [s] of the position fix the controller sees (rounded to control steps): the
    ground robot's camera tracker delivers where the UAV was. The velocity estimate stays
    current (an IMU-aided filter). 0.1 s: a 30 fps frame, ~30-50 ms of detection and
    tracking, ~20 ms of radio link to the UAV."""
    vel_noise: float = 0.05
    """Velocity estimate noise std [m/s]."""
    tether_pull: float = 0.02
    """Spool tension [N] per metre of paid-out tether (grows with length)."""
    tether_sway: float = 0.022
    """Std of the tether's swaying tug, as a fraction of the UAV weight per metre paid out."""
    snag_rate: float = 0.07
    """Snag hazard [1/s] per link touching an obstacle."""
    snag_hold: float = 2.0
    """Mean holding force [N] of a snag. A caught link is pinned by a
    constraint of limited force, drawn per snag from an exponential distribution with this
    mean (the friction of a cable wedged on an edge, mu N, with an unknown normal force).
    2 N: about a fifth of the 1 kg UAV's thrust margin ((2.2 - 1) m g = 11.8 N), so most
    snags can be pulled free and some hold."""
    snag_slip: float = 0.05
    """A snag lets go when its link has been dragged this far [m] from
    where it caught (the cable slid off the edge: about two cable diameters)."""


@dataclass(frozen=True)
class FailureConfig:
    max_tilt: float = 0.7
    """Attitude past this tilt [rad] ..."""
    max_tracking_error: float = 0.35
    """... or tracking error past this distance [m] from the reference ..."""
    oscillation_time: float = 0.4
    """... for this long [s] is an 'oscillation' failure."""
    bend_error: float = 0.15
    """A failure is attributed to ``tether_contact`` when, at that moment,
    a link is snagged or the cable bent over an edge puts the tether-angle estimate more
    than this [m] off the true position (about the UAV radius)."""


@dataclass(frozen=True)
class StairConfig:
    name: str = "staircase"
    """Scene name."""
    grid: GridConfig = field(default_factory=GridConfig)
    """Planning tessellation."""
    scene: SceneConfig = field(default_factory=SceneConfig)
    """Geometry, robot, goals."""
    sim: SimConfig = field(default_factory=SimConfig)
    """Rates and move execution."""
    uav: UAVConfig = field(default_factory=UAVConfig)
    """Quadrotor."""
    controller: ControllerConfig = field(default_factory=ControllerConfig)
    """Cascaded PID gains."""
    tether: TetherConfig = field(default_factory=TetherConfig)
    """Tether chain."""
    disturbances: DisturbanceConfig = field(default_factory=DisturbanceConfig)
    """Disturbance magnitudes."""
    failure: FailureConfig = field(default_factory=FailureConfig)
    """Failure thresholds."""

    def to_dict(self) -> dict[str, Any]:
        return _to_plain(self)

    def replace(self, **overrides: Any) -> StairConfig:
        """Copy with dotted-key overrides, e.g. ``cfg.replace(**{"uav.mass": 1.2})``."""
        d = self.to_dict()
        for key, value in overrides.items():
            if key in REMOVED_KEYS:
                raise ConfigError(f"config key {key!r} was removed with {REMOVED_KEYS[key]}; delete it")
            node = d
            parts = key.split(".")
            for part in parts[:-1]:
                if not isinstance(node, dict) or part not in node:
                    raise ConfigError(f"unknown config key {key!r}")
                node = node[part]
            if parts[-1] not in node:
                raise ConfigError(f"unknown config key {key!r}")
            node[parts[-1]] = value
        return from_dict(d)


# -- loading and validation ---------------------------------------------------------------------


def _to_plain(obj: Any) -> Any:
    if dataclasses.is_dataclass(obj):
        return {f.name: _to_plain(getattr(obj, f.name)) for f in dataclasses.fields(obj)}
    if isinstance(obj, dict):
        return {k: _to_plain(v) for k, v in obj.items()}
    if isinstance(obj, (tuple, list)):
        return [_to_plain(v) for v in obj]
    return obj


def coerce(tp: Any, value: Any, key: str, build=None) -> Any:
    """Check ``value`` (parsed YAML) against the type hint ``tp`` and convert it.

    Handles bool, int (integral numbers), float (finite), str, fixed and variadic tuples,
    lists, dicts (typed or bare), unions (the first arm that fits) and nested dataclasses,
    which ``build(cls, value, key)`` makes (default: from the class defaults). Raises
    :class:`ConfigError` naming ``key``. Shared by every typed config loader of the project.
    """
    build = build or _build
    origin = typing.get_origin(tp)
    if tp is Any:
        return value
    if dataclasses.is_dataclass(tp):
        return build(tp, value, key)
    if tp is bool:
        if not isinstance(value, bool):
            raise ConfigError(f"{key} must be true or false, got {value!r}")
        return value
    if tp is int:
        if isinstance(value, bool) or not isinstance(value, (int, float)) or value != int(value):
            raise ConfigError(f"{key} must be an integer, got {value!r}")
        return int(value)
    if tp is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
            raise ConfigError(f"{key} must be a finite number, got {value!r}")
        return float(value)
    if tp is str:
        if not isinstance(value, str):
            raise ConfigError(f"{key} must be a string, got {value!r}")
        return value
    if origin in (tuple, list):
        args = typing.get_args(tp)
        if not isinstance(value, (list, tuple)):
            raise ConfigError(f"{key} must be a list, got {value!r}")
        if origin is list or (len(args) == 2 and args[1] is Ellipsis):
            inner = args[0] if args else Any
            items = [coerce(inner, v, f"{key}[{i}]", build) for i, v in enumerate(value)]
            return items if origin is list else tuple(items)
        if len(value) != len(args):
            raise ConfigError(f"{key} must have {len(args)} elements, got {len(value)}")
        return tuple(coerce(a, v, f"{key}[{i}]", build) for i, (a, v) in enumerate(zip(args, value)))
    if origin is dict or tp is dict:
        if not isinstance(value, dict):
            raise ConfigError(f"{key} must be a mapping, got {value!r}")
        vt = typing.get_args(tp)[1] if typing.get_args(tp) else Any
        return {str(k): coerce(vt, v, f"{key}.{k}", build) for k, v in value.items()}
    if origin in (typing.Union, types.UnionType):
        args = typing.get_args(tp)
        if value is None and type(None) in args:
            return None
        last: ConfigError | None = None
        for arm in (a for a in args if a is not type(None)):
            try:
                return coerce(arm, value, key, build)
            except ConfigError as e:
                last = e
        raise last or ConfigError(f"{key}: bad value {value!r}")
    return value


REMOVED_KEYS: dict[str, str] = {
    **{k: "the stop-and-go simulator" for k in ("sim.flight", "sim.cruise_speed")},
    **{k: "the wake pulse computed from the turn angle and the move length"
       for k in ("disturbances.turn_gain", "disturbances.accel_gain", "disturbances.transient_tau")},
    "disturbances.tether_bias": "the drawn per-contact localisation bias (the bias now comes from the simulated cable)",
    "disturbances.snag_release_rate": "the drawn snag release (a snag now lets go by physics: snag_hold, snag_slip)",
    **{k: "the tether_contact timers (a snag or a contact now fails a flight only through what it does)"
       for k in ("failure.lost_localisation_time", "failure.contact_time")},
}
"""Settings of the simulator before issue 17, refused with what replaced them."""


def _build(cls: type, data: Any, prefix: str) -> Any:
    if data is None:
        data = {}
    if not isinstance(data, dict):
        raise ConfigError(f"{prefix or 'config'} must be a mapping, got {data!r}")
    hints = typing.get_type_hints(cls)
    names = {f.name for f in dataclasses.fields(cls)}
    for k in data:
        if k not in names:
            where = f"{prefix}.{k}" if prefix else k
            if where in REMOVED_KEYS:
                raise ConfigError(f"config key {where!r} was removed with {REMOVED_KEYS[where]}; delete it")
            raise ConfigError(f"unknown config key {where!r}; known keys: {sorted(names)}")
    kwargs = {}
    for f in dataclasses.fields(cls):
        if f.name in data:
            kwargs[f.name] = coerce(hints[f.name], data[f.name], f"{prefix}.{f.name}" if prefix else f.name)
    return cls(**kwargs)


def _check(cond: bool, key: str, msg: str, value: Any) -> None:
    if not cond:
        raise ConfigError(f"{key} {msg}, got {value!r}")


def validate(cfg: StairConfig) -> StairConfig:
    """Range checks; raise :class:`ConfigError` naming the key."""
    g = cfg.grid
    _check(g.resolution > 0, "grid.resolution", "must be > 0", g.resolution)
    for i, s in enumerate(g.size):
        n = s / g.resolution
        _check(s > 0 and abs(n - round(n)) < 1e-6, f"grid.size[{i}]", "must be a positive multiple of grid.resolution", s)
    _check(g.connectivity in (6, 18, 26), "grid.connectivity", "must be 6, 18 or 26", g.connectivity)
    s = cfg.sim
    _check(s.physics_hz > 0, "sim.physics_hz", "must be > 0", s.physics_hz)
    _check(s.control_hz > 0 and s.physics_hz % s.control_hz == 0, "sim.control_hz", f"must divide sim.physics_hz={s.physics_hz}", s.control_hz)
    for k in ("reach_tolerance", "settle_speed", "move_timeout"):
        _check(getattr(s, k) > 0, f"sim.{k}", "must be > 0", getattr(s, k))
    _check(s.start_hold >= 0, "sim.start_hold", "must be >= 0", s.start_hold)
    _check(s.solver_iterations >= 1, "sim.solver_iterations", "must be >= 1", s.solver_iterations)
    _check(s.move_time > 0, "sim.move_time", "must be > 0", s.move_time)
    _check(s.reference_tau > 0, "sim.reference_tau", "must be > 0", s.reference_tau)
    _check(0 < s.acceptance_radius <= g.resolution, "sim.acceptance_radius",
           f"must be > 0 and at most one cell (grid.resolution={g.resolution})", s.acceptance_radius)
    u = cfg.uav
    _check(u.mass > 0, "uav.mass", "must be > 0", u.mass)
    _check(all(v > 0 for v in u.inertia), "uav.inertia", "must be positive", u.inertia)
    _check(0 < u.radius < g.resolution * 4, "uav.radius", "must be > 0 and below 4 cells", u.radius)
    _check(u.thrust_to_weight > 1, "uav.thrust_to_weight", "must be > 1 (or it cannot hover)", u.thrust_to_weight)
    _check(all(v > 0 for v in u.max_torque), "uav.max_torque", "must be positive", u.max_torque)
    _check(u.drag >= 0, "uav.drag", "must be >= 0", u.drag)
    c = cfg.controller
    _check(0 < c.max_tilt < 1.5, "controller.max_tilt", "must be in (0, 1.5) rad", c.max_tilt)
    _check(c.integral_limit >= 0, "controller.integral_limit", "must be >= 0", c.integral_limit)
    for k in ("pos_kp", "pos_kd", "att_kp", "att_kd"):
        _check(all(v > 0 for v in getattr(c, k)), f"controller.{k}", "must be positive", getattr(c, k))
    _check(all(v >= 0 for v in c.pos_ki), "controller.pos_ki", "must be >= 0", c.pos_ki)
    t = cfg.tether
    _check(0.05 <= t.link_length <= 2.0, "tether.link_length", "must be in [0.05, 2] m", t.link_length)
    _check(0 < t.link_radius < t.link_length / 2, "tether.link_radius", "must be in (0, link_length/2)", t.link_radius)
    _check(t.linear_density > 0, "tether.linear_density", "must be > 0", t.linear_density)
    _check(0 <= t.drag <= 1, "tether.drag", "must be in [0, 1] (pybullet damping)", t.drag)
    _check(t.friction >= 0, "tether.friction", "must be >= 0", t.friction)
    _check(t.slack >= 1, "tether.slack", "must be >= 1", t.slack)
    _check(t.slack_extra >= 0, "tether.slack_extra", "must be >= 0", t.slack_extra)
    _check(t.reel_rate > 0, "tether.reel_rate", "must be > 0", t.reel_rate)
    _check(t.spool_tension > 0, "tether.spool_tension", "must be > 0", t.spool_tension)
    _check(t.max_links >= 1, "tether.max_links", "must be >= 1", t.max_links)
    d = cfg.disturbances
    for f in dataclasses.fields(d):
        v = getattr(d, f.name)
        _check(v >= 0, f"disturbances.{f.name}", "must be >= 0", v)
    for k in ("wall_scale", "gap_scale", "turbulence_tau", "loc_tau", "snag_hold", "snag_slip"):
        _check(getattr(d, k) > 0, f"disturbances.{k}", "must be > 0", getattr(d, k))
    fl = cfg.failure
    for f in dataclasses.fields(fl):
        v = getattr(fl, f.name)
        _check(v > 0, f"failure.{f.name}", "must be > 0", v)
    sc = cfg.scene
    for i, b in enumerate(sc.boxes):
        _check(b.kind in ("wall", "railing"), f"scene.boxes[{i}].kind", "must be 'wall' or 'railing'", b.kind)
        _check(all(hi > lo for lo, hi in zip(b.min, b.max)), f"scene.boxes[{i}].max", "must exceed min on every axis", b.max)
    for i, fs in enumerate(sc.flights):
        _check(fs.steps >= 1, f"scene.flights[{i}].steps", "must be >= 1", fs.steps)
        _check(fs.x[0] != fs.x[1], f"scene.flights[{i}].x", "must span a non-zero length", fs.x)
        _check(fs.y[1] > fs.y[0], f"scene.flights[{i}].y", "must be increasing", fs.y)
        _check(fs.z[1] > fs.z[0], f"scene.flights[{i}].z", "must rise", fs.z)
    for i, r in enumerate(sc.railings):
        dx, dy = abs(r.end[0] - r.start[0]), abs(r.end[1] - r.start[1])
        _check((dx > 0) != (dy > 0), f"scene.railings[{i}].end", "must differ from start in exactly one of x, y", r.end)
    rs = sc.railing
    for f in dataclasses.fields(rs):
        v = getattr(rs, f.name)
        _check(v >= 0 if f.name == "mid_rail" else v > 0, f"scene.railing.{f.name}", "must be positive", v)
    _check(sc.slab_thickness > 0, "scene.slab_thickness", "must be > 0", sc.slab_thickness)
    _check(isinstance(sc.goal, str) and sc.goal in sc.viewpoints or _is_point(sc.goal), "scene.goal",
           f"must be a viewpoint name {sorted(sc.viewpoints)} or a point [x, y, z]", sc.goal)
    return cfg


def _is_point(v: Any) -> bool:
    return isinstance(v, (list, tuple)) and len(v) == 3 and all(
        isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x) for x in v
    )


def from_dict(data: dict[str, Any]) -> StairConfig:
    """Build and validate a :class:`StairConfig` from a plain mapping (YAML content)."""
    return validate(_build(StairConfig, data, ""))


def yaml_problem(e: yaml.YAMLError) -> str:
    """One line on what is wrong in a YAML text, with line and column when yaml knows them."""
    if isinstance(e, yaml.reader.ReaderError):  # a character YAML does not allow (binary data)
        return f"{e.reason} at character {e.position}"
    mark = getattr(e, "problem_mark", None) or getattr(e, "context_mark", None)
    what = getattr(e, "problem", None) or getattr(e, "context", None)
    if what is None:
        what = str(e).splitlines()[0] if str(e) else type(e).__name__
    return f"line {mark.line + 1}, column {mark.column + 1}: {what}" if mark is not None else what


def read_yaml(path: str | Path, what: str = "config file") -> dict[str, Any]:
    """The top-level mapping of the YAML file ``path`` (``{}`` for an empty file).

    Raises
    ------
    ConfigError
        The file is missing, unreadable, not UTF-8 text, not valid YAML (the message gives
        the line and column) or not a mapping at the top level; the message names the file.
    """
    path = Path(path)
    if not path.is_file():
        raise ConfigError(f"{what} {path} does not exist" if not path.exists() else f"{what} {path} is not a file")
    try:
        text = path.read_text(encoding="utf-8")
    except UnicodeDecodeError as exc:
        raise ConfigError(f"{what} {path} is not UTF-8 text (byte {exc.start})") from None
    except OSError as exc:
        raise ConfigError(f"cannot read {what} {path}: {exc.strerror or exc}") from None
    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        raise ConfigError(f"{what} {path} is not valid YAML: {yaml_problem(exc)}") from None
    if data is None:
        return {}
    if not isinstance(data, dict):
        raise ConfigError(f"{what} {path}: expected a mapping at the top level, got {type(data).__name__}")
    return data


def _deep_merge(base: dict[str, Any], over: dict[str, Any]) -> dict[str, Any]:
    out = dict(base)
    for k, v in over.items():
        out[k] = _deep_merge(out[k], v) if isinstance(v, dict) and isinstance(out.get(k), dict) else v
    return out


def load_config(path: str | Path | None = None, overlay: str | Path | None = None, **overrides: Any) -> StairConfig:
    """Load ``path`` (default ``configs/staircase.yaml``), merge the YAML file ``overlay``
    over it (e.g. a file that switches a disturbance off for a study, on the same scene), and
    apply dotted-key overrides.

    Raises
    ------
    ConfigError
        Naming the key of an unknown or out-of-range value.
    """
    if path is not None and not isinstance(path, (str, Path)):
        raise ConfigError(f"config must be a StairConfig or a YAML path, got {type(path).__name__} {path!r}")
    path = Path(path) if path is not None else DEFAULT_CONFIG_PATH
    data = read_yaml(path)
    if overlay is not None:
        data = _deep_merge(data, read_yaml(overlay, "overlay file"))
    try:
        cfg = from_dict(data)
    except ConfigError as exc:
        where = f"{path} + {overlay}" if overlay is not None else f"{path}"
        raise ConfigError(f"{where}: {exc}") from None
    return cfg.replace(**overrides) if overrides else cfg


def config_hash(cfg: StairConfig) -> str:
    """Short SHA-256 of the resolved config (what a trial record was produced with)."""
    blob = json.dumps(cfg.to_dict(), sort_keys=True, separators=(",", ":"))
    return hashlib.sha256(blob.encode()).hexdigest()[:16]
