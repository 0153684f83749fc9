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

from risk import yamlio
from risk.yamlio import short_repr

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
    "WakeConfig",
    "FailureConfig",
    "SWITCHABLE_DETECTORS",
    "StairConfig",
    "load_config",
    "read_yaml",
    "yaml_problem",
    "config_hash",
    "DEFAULT_CONFIG_PATH",
    "packaged_config",
    "resolve_config",
]

CONFIG_PACKAGE = "risk_aware_configs"
"""The installed package of ``configs/`` (pyproject.toml maps it onto that folder)."""


def packaged_config(name: str) -> Path:
    """Path of the shipped config file ``name`` (e.g. ``"staircase.yaml"``): the checkout's
    ``configs/`` in an editable install, site-packages after ``pip install .``.

    Raises
    ------
    ConfigError
        No shipped config has that name (the message lists those that exist).
    """
    from importlib.resources import files

    try:
        root = files(CONFIG_PACKAGE)
    except ModuleNotFoundError:  # a bare source tree, not installed: the folder beside envs/
        root = Path(__file__).resolve().parent.parent / "configs"
    f = root / name
    if not f.is_file():
        have = sorted(p.name for p in root.iterdir() if p.name.endswith(".yaml"))
        raise ConfigError(f"no shipped config {name!r}; the shipped ones are {have}")
    return Path(str(f))


def resolve_config(path: str | Path) -> Path:
    """A config path as a user gives it: absolute as given; relative, against the current
    directory; and ``configs/NAME`` that is not there is the shipped config ``NAME``
    (:func:`packaged_config`), so the defaults work from any directory."""
    p = Path(path)
    if p.is_absolute() or p.exists():
        return p
    if len(p.parts) == 2 and p.parts[0] == "configs":
        try:
            return packaged_config(p.name)
        except ConfigError:
            pass
    return p


DEFAULT_CONFIG_PATH = packaged_config("staircase.yaml")
"""The default scene: ``configs/staircase.yaml`` as shipped."""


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
    """Physics rate [Hz] (pybullet time step 1/physics_hz = 4.2 ms, pybullet's default step): resolves the
    fastest simulated dynamics (attitude loop 7.7 rad/s, 0.016 kg chain links on point-to-point joints)
    with margin. Status: numerical setting, not a physical parameter."""
    control_hz: int = 48
    """Controller rate [Hz]; must divide physics_hz (240 / 5). One loop for position and attitude, above the
    30 fps tracker; the attitude loop's omega_n dt = 7.7 / 48 = 0.16, well inside discrete stability (real
    autopilots run attitude at hundreds of Hz). Status: design/numerical setting."""
    reach_tolerance: float = 0.12
    """The last state is finished when the UAV (true position) is within this distance [m] of its centre, just
    under half a 0.25 m cell so a settled UAV is inside its own cell (status: a definition, not a physical
    value; 0.1-0.15 m would do as well) ..."""
    settle_speed: float = 0.35
    """... and slower than this [m/s] (paper Sec. III.A: 'within an acceptable tolerance'). Status: a
    definition set with the first simulator, not derived; plausible 0.1-0.5 m/s. It matters: the open-air
    'stuck' failures are last states the cable's gust tug keeps moving at ~0.3 m/s (docs/simulator.md)."""
    start_hold: float = 0.5
    """Time [s] hovering at s_0 before the first move (finishing state 0). The UAV starts at rest on its
    setpoint after 0.25 s of chain settling, so the hold only lets the cable's and the gusts' first pull
    act (short against the position loop's ~2 s settling time, 4 / (zeta omega_n)). Status: procedural, not
    physical."""
    move_timeout: float = 4.0
    """A state not reached ``move_time`` + this [s] after its move began is a 'stuck' failure: 4 s = 8 move
    times, twice the position loop's ~2 s settling time, so a UAV still short of the state is held off it
    (cable, snag, gusts), not slow. Status: detector definition (first simulator); 2-10 s as defensible, it
    shifts the 'stuck' count."""
    solver_iterations: int = 30
    """pybullet constraint solver iterations per step (the chain's joints, the spool brake, snag pins); more
    would make the chain stiffer and its limited-force constraints more exact. Status: numerical setting,
    not physical; no convergence study is recorded."""
    move_time: float = 0.5
    """Time [s] the reference takes for every lattice move, whatever its length (a lattice planner's fixed
    step): a face move of 0.25 m at 0.5 m/s, a 2-D diagonal at 0.71, a 3-D diagonal at 0.87 m/s, careful
    indoor speeds of a small quadrotor (plausible 0.3-1.5 m/s). Status: design value of the continuous
    flight, not tuned on the failure profile; it sets how hard a sharp turn is."""
    acceptance_radius: float = 0.1
    """A state counts as reached when the estimated position passes within this distance [m] of its centre
    (PX4's mission logic, scaled to the 0.25 m cells: 0.4 cell, so a reached state is nearer its own centre
    than any other). Status: design value, not physical; anything below half a cell (0.125 m) keeps that
    property."""
    reference_tau: float = 0.1
    """Time constant [s] with which the setpoint velocity turns onto a new leg (first order; position pulled
    back at the critically damped rate 1/(4 tau)): on the new leg in ~3 tau = 0.3 s, inside one move_time,
    far faster than the position loop (sqrt(kp) = 2.4 rad/s), so a sharp turn asks |dv| / tau = 7-10 m/s^2
    against the 5.4 the tilt limit gives, so the setpoint's acceleration is also bounded (next). Status:
    design value, not tuned on the failure profile."""
    reference_max_accel: float = 3.0
    """Bound [m/s^2] on the setpoint's acceleration (the norm of the 3-vector), as an autopilot's trajectory
    generator bounds it (PX4's MPC_ACC_HOR defaults to 3 m/s^2, ArduPilot's WPNAV_ACCEL to 2.5): the
    reference is feasible for the vehicle (g tan(max_tilt) = 5.4 m/s^2 leaves 2.4 for rejecting
    disturbances), so it rounds a sharp corner instead of asking 7-14 m/s^2 of it. Status: design value
    (plausible 1-5 m/s^2), not tuned on the failure profile."""


@dataclass(frozen=True)
class UAVConfig:
    mass: float = 1.0
    """Take-off mass [kg]: the scenario's small indoor quadrotor (frame, battery, camera, tether attachment);
    every disturbance std is scaled by its weight m g = 9.81 N. Status: physical (the vehicle's
    specification)."""
    inertia: Vec3 = (0.012, 0.012, 0.022)
    """Principal moments of inertia [kg m^2]. High for the 0.15 m radius: motors and props (4 x 0.06 kg at
    0.088 m), guards and a 0.7 kg core give Ixx 0.002-0.003, Izz 0.003-0.005 (these values fit ~0.28 m arms).
    Kept because what sets the response to a torque disturbance is the attitude stiffness I omega_n^2
    (attitude gains scale with I): 0.012 x 7.7^2 = 0.72 N m/rad here, against ~0.003 x 20^2 = 1.2 for a real
    0.3 m frame with a ~20 rad/s attitude loop, which the 48 Hz control step cannot resolve. Status: a
    departure, within 2x in the quantity that matters; torques cap spin-up at 50 rad/s^2."""
    radius: float = 0.15
    """Collision radius [m] (a sphere around the rotors); the grid is inflated by it. A 0.3 m vehicle: four
    rotors fit inside an X frame with R = 0.062 m (5-inch props) 0.088 m from the centre (d + R = 0.15,
    R = d / sqrt 2), enough disc area for 1 kg at T/W 2.2. Status: physical (the vehicle's size)."""
    thrust_to_weight: float = 2.2
    """Largest total thrust / weight [-]: 21.6 N, a margin of (2.2 - 1) m g = 11.8 N over hover. About 2 is
    the usual minimum for a controllable multirotor and 2-3 typical of camera/indoor frames (racing frames
    5+). Status: physical, typical value (plausible 1.8-3)."""
    max_torque: Vec3 = (0.6, 0.6, 0.15)
    """Largest body torques [N m]. Roll/pitch: hover thrust (9.8 N) shifted wholly to one side of the X frame,
    moment arm 0.088 / sqrt 2 = 0.062 m: 0.61 N m. Yaw: rotor drag torque Q/T ~0.009 m (small props) x
    ~11 N of differential thrust = 0.1 N m, 0.15 is 1.5x that. Status: roll/pitch physical; yaw an estimate
    (0.05-0.2)."""
    drag: float = 0.15
    """Linear aerodynamic drag coefficient [N s/m] of the airframe: mostly rotor drag (blade flapping, linear
    in airspeed), below the momentum bound rho A v_h = 1.2 x 0.048 m^2 x 9.2 m/s = 0.5 (4 discs of R 0.062
    m); frame drag 1/2 rho Cd A v^2 (A 0.03 m^2, Cd 1) is 0.02 N at 1 m/s. Status: estimate (0.05-0.5);
    0.13 N at 0.87 m/s."""


@dataclass(frozen=True)
class ControllerConfig:
    pos_kp: Vec3 = (6.0, 6.0, 8.0)
    """Position loop proportional gains [1/s^2]: omega_n = sqrt(kp) = 2.45 (xy), 2.83 rad/s (z), 3x below the
    attitude loop's 7.7 rad/s. Counting the attitude loop's lag the xy phase margin is only ~25 deg (the
    0.1 s position latency barely changes it): a lightly damped cascade. Status: design values of the first
    simulator."""
    pos_ki: Vec3 = (2.0, 2.0, 2.0)
    """Position loop integral gains [1/s^3]: zero at ki / kp = 0.33 rad/s, a decade below the ~3.6 rad/s
    crossover, to take out steady pulls (cable weight 0.39 N/m, spool brake <= 1 N) at little phase cost;
    Routh-stable (kd kp = 24 > ki). Status: design values of the first simulator."""
    pos_kd: Vec3 = (4.0, 4.0, 5.0)
    """Position loop derivative gains [1/s] on the (current, IMU-aided) velocity error: damping ratio
    kd / (2 sqrt(kp)) = 0.82 (xy), 0.88 (z) for the position loop alone. Status: design values of the first
    simulator."""
    integral_limit: float = 1.0
    """Anti-windup bound on the position error integral [m s]: ki x 1.0 = 2 m/s^2, 2 N on 1 kg, enough to hold
    the steady pull of ~3 m of cable (0.39 N/m, ~1.2 N if it all hangs from the UAV) plus the spool brake
    (<= 1 N). Status: kept from the failure-profile tuning (0.5 -> 1.0 in cfcb5f7); within the 0.5-1.25 m s
    that 1-2.5 N of steady pull calls for."""
    max_tilt: float = 0.5
    """Largest commanded tilt [rad] (29 deg): horizontal acceleration up to g tan 0.5 = 5.4 m/s^2; at T/W 2.2
    the vehicle could hold altitude to acos(1/2.2) = 63 deg, so 0.5 is a conservative indoor limit, not a
    thrust limit. Status: design value (plausible 0.35-0.8); with reference_tau it sets how hard sharp
    turns are."""
    att_kp: Vec3 = (60.0, 60.0, 8.0)
    """Attitude loop proportional gains [1/s^2] (scaled by inertia, so inertia-free until the torque limit):
    omega_n = sqrt(60) = 7.7 rad/s roll/pitch, 2.8 yaw; of the order of small autopilots' angle loops
    (~5-10 rad/s). Motor lag (tens of ms) is not modelled. Status: design values of the first simulator."""
    att_kd: Vec3 = (10.0, 10.0, 3.0)
    """Attitude loop derivative gains [1/s] (scaled by inertia): damping ratio 10 / (2 x 7.7) = 0.65
    roll/pitch, 3 / (2 x 2.8) = 0.53 yaw. Status: design values of the first simulator."""


@dataclass(frozen=True)
class TetherConfig:
    enabled: bool = True
    """False: an untethered UAV (no chain, no tether disturbances)."""
    link_length: float = 0.4
    """Length [m] of one rigid chain link: the cable's discretisation, not a cable property. A 2.5-3 m span is
    6-8 links (fast), but the chain cannot bend tighter than one link over an edge, so wraps and sag are
    coarse (0.1-0.2 m would be more faithful). Status: numerical setting of the first simulator."""
    link_radius: float = 0.012
    """Collision radius [m] of a link (capsule). Not the cable's radius: 0.04 kg/m is a ~4-6 mm cable (radius
    2-3 mm); 12 mm makes the cable touch edges ~1 cm sooner and sets the scale of snag_slip. Status:
    numerical choice of the first simulator (reason not recorded), 4-6x the physical radius."""
    linear_density: float = 0.04
    """Tether mass per length [kg/m] (0.39 N/m; 3 m weigh 1.2 N, 12% of the UAV's weight): a powered tether,
    two 1.5-2 mm^2 copper conductors (2 x 1.5e-6 to 2 x 2e-6 m^2, x 8960 kg/m^3: 0.027-0.036 kg/m) plus
    Kevlar and jacket, ~4-6 mm across. Status: estimate; 0.01 (thin high-voltage or data tether) to 0.05
    kg/m."""
    drag: float = 0.6
    """Linear velocity damping k of each link (pybullet linearDamping; a multibody feels F = m v k (1 + |v|)):
    0.024 v (1 + |v|) N per metre. Still-air drag of a 5 mm cable, 1/2 rho Cd d v^2 (Cd 1.2) = 0.0036 v^2
    N/m, is 13x less at 1 m/s. Status: LOOKS HIGH as air drag (doubles as numerical damping of the chain);
    small in absolute terms (~0.05 N on 3 m of cable at 0.5 m/s)."""
    friction: float = 0.8
    """Link-obstacle friction coefficient [-] (cable jacket on railings and concrete edges: ~0.3-0.8 for
    polymer jackets). Bullet multiplies it by the scene's 0.8, so the contact mu is 0.64; over a 90 deg
    bend the capstan ratio is e^(0.64 pi/2) = 2.7. Status: estimate, at the high end of 0.3-1.0."""
    slack: float = 1.0
    """The spool keeps paid-out length = slack x straight anchor-UAV distance + slack_extra [-] (near taut, as
    the paper's taut-tether model assumes; more slack drapes the cable on rails). Status: kept from the
    failure-profile tuning (1.08 -> 1.0 in cfcb5f7); at the taut end of a plausible 1.0-1.1."""
    slack_extra: float = 0.05
    """Extra paid-out length [m] above slack x the straight distance. Status: kept from the failure-profile
    tuning (0.15 -> 0.05 in cfcb5f7); plausible 0-0.3 m. 0.05 m lets a 3 m span sag only ~0.24 m (extra
    length 8 s^2 / 3 L), which takes ~1.3-1.8 N of tension, more than the 1 N brake holds, so on long spans
    the brake slips."""
    reel_rate: float = 1.0
    """Largest pay-out / reel-in speed [m/s]: above the fastest lattice move (a 3-D diagonal at 0.87 m/s), so
    the spool keeps up with any radial motion. Status: design value (plausible 0.5-3 m/s)."""
    spool_tension: float = 1.0
    """Spool brake force [N]: the anchor holds the cable with at most this force, beyond it the spool slips.
    1 N is 10% of the UAV's weight, 8% of its thrust margin, the weight of ~2.5 m of cable. Status: kept
    from the failure-profile tuning (first simulator's value, listed as tuned in cfcb5f7); plausible
    0.5-5 N (a soft, low-tension tether manager at 1 N)."""
    max_links: int = 24
    """Longest chain; more is clamped (the spool runs out): 24 x 0.4 = 9.6 m, beyond the 6.1 m (staircase) and
    6.5 m (stairwell_wide) from the anchor to the farthest grid corner. Status: spool capacity; does not
    bind here."""


@dataclass(frozen=True)
class DisturbanceConfig:
    turbulence_level: float = 2.0
    """The one global difficulty knob [-]: a factor on every ambient turbulent force and torque (free air,
    wall, gap, and the gusts' tug on the cable; not on the vehicle's own wake, envs/wake.py); how gusty
    the stairwell is (ventilation, stack effect). Set once, from ``python benchmarks/knob_sweep.py --levels
    1 1.25 1.5 1.75 2 2.5 --trials 60`` (the reference viewpoint paths, seeds 0-59), as the lowest level
    at which both good paths fail in the range the paper saw for good paths (20-80%). On the simulator
    with working ray tests and the viewpoints of 2026-12-24: 1 -> green 0.05, red 0.48; 1.25 -> 0.05,
    0.48; 1.5 -> 0.13, 0.48; 1.75 -> 0.17, 0.48; 2 -> 0.30, 0.70; 2.5 -> 0.43, 0.70 (docs/simulator.md).
    Every factor's effect is then measured, not set. At 2 the free-air std is 0.03 m g (0.29 N), the top
    of the 0.005-0.03 estimated for a stairwell (until the ray fix the knob was 1.25, before issue 27
    3.25)."""
    turbulence_base: float = 0.015
    """Turbulent force std in free air [fraction of m g]: 0.15 N (0.29 N at level 2), ~1.5% thrust
    unsteadiness plus draughts (a 0.3 m/s gust on 0.15-0.5 N s/m of rotor drag: 0.05-0.15 N). Status: kept
    from the failure-profile tuning (first simulator's value, confirmed in cfcb5f7); within a plausible
    0.005-0.03."""
    turbulence_wall: float = 0.05
    """Extra turbulent force std [fraction of m g] at zero clearance to a surface: 0.49 N (times the level).
    The mean wall/ceiling effect on a rotor (Cheeseman-Bennett, T/T_inf = 1/(1 - (R/4z)^2), R 0.062 m) is
    +1% of thrust at the nearest rotor height the sphere allows (z 0.15 m), +7% at z = R; the unsteady part
    of the recirculating wash is taken of the same order, ~5%. Status: estimate, plausible 0.02-0.1 (no model
    pins the unsteady part). Until issue 17 this was 0.20, kept from the old simulator's tuning: 4x this."""
    wall_scale: float = 0.2
    """Decay length [m] of wall turbulence with clearance: between a rotor diameter (0.12 m) and the vehicle's
    size (0.3 m), the scale of the recirculating wake (the Cheeseman-Bennett mean halves from z = 0.15 to
    0.21 m). Status: estimate (first simulator), plausible 0.1-0.4 m."""
    turbulence_gap: float = 0.05
    """Extra turbulent force std [fraction of m g] in a gap of zero free width beyond the UAV's diameter (the
    wake has nowhere to go), on top of the wall term: 0.49 N (times the level). Of the order of the wall
    term, for the same reason (recirculation of the wash, now from two sides). Status: estimate, plausible
    0.02-0.1. Until issue 17 this was 0.25, kept from the old simulator's tuning: 5x this."""
    gap_scale: float = 0.35
    """Decay length [m] of gap turbulence with the free width beyond the UAV's diameter: about the vehicle's
    diameter (0.3 m), the width over which a confined wake spreads and escapes. Status: estimate (first
    simulator), plausible 0.15-0.6 m."""
    turbulence_tau: float = 0.25
    """Correlation time [s] of the turbulence (Ornstein-Uhlenbeck), also of the cable's sway: eddy turnover
    L / u of rotor recirculation near a surface, L 0.15-0.3 m over u 1-3 m/s (part of the 9 m/s induced
    velocity): 0.05-0.3 s; stairwell draughts (L ~1 m, u 0.2-0.5 m/s) would be 2-5 s. Status: estimate; it
    lies within the position loop's band (1 / 2.45 rad/s = 0.4 s), so gusts are only partly rejected."""
    torque_ratio: float = 0.05
    """Turbulent torque std [N m] per unit of turbulent force std [N]: a force fluctuating at one rotor acts
    at its moment arm, 0.062 m about roll/pitch (rotors 0.088 m out on the X frame), so ~0.03-0.09 m for
    partly correlated rotors. Applied on all three axes. Status: estimate (first simulator)."""
    loc_noise_base: float = 0.01
    """Localisation noise std [m] with full visibility: a 30 fps camera at 2.5-3 m resolves ~3-7 mm per pixel
    (VGA-720p, ~70 deg FOV), ~5 mm laterally with sub-pixel centroids; range from apparent size or stereo
    is worse (2-6 cm). Status: estimate (first simulator), on the optimistic side of 0.005-0.05 m."""
    loc_noise_vis: float = 0.12
    """Extra localisation noise std [m] when the UAV is fully occluded (the estimate falls back on the tether
    angle and the IMU): ~2.5 deg of cable-angle jitter at 2.7 m (a 0.5 deg exit-angle encoder plus ~2 deg of
    a light cable's own sway in the rotor wash and draughts); the tether-angle bias of the simulated cable
    is separate. Status: estimate. The value was set in cfcb5f7 by failure-profile tuning while the ray
    defect kept the channel dead (it never acted before 2026-12-24); the reasoning above stands on its own
    and the value is kept, not re-tuned, within a plausible 0.05-0.2 m."""
    loc_tether_bias: float = 1.0
    """Share [-] of the tether-angle estimate's error (the simulated cable's exit direction times the straight
    distance, minus the true position) that the fused position estimate settles on, times the occlusion 1 - v
    (it follows it with the estimator's lag ``loc_tau``). 1: once the camera loses the UAV the cable angle
    is the only absolute position the system has (the paper's platform localises from the ground robot's
    camera and the tether; no onboard odometry or contact model of the cable). An IMU measures acceleration
    and cannot remove a constant offset, so a filter settles on a lasting bias; the lag smooths one that
    comes and goes faster than ``loc_tau``. 0 switches the channel off (the ablation's ``localisation``
    channel). Status: modelling assumption, settled in the second pass (docs/simulator.md), not set from
    any failure rate; plausible 0.3-1 (optical-flow aiding or a contact-aware cable model would lean on the
    angle less). Must be in [0, 1]."""
    rail_clutter: float = 0.15
    """Margin [m] by which railings occlude the UAV from the camera's tracker (0 = bare bars): one UAV radius,
    so a bar that crosses the UAV's silhouette (its line of sight passes within a radius of the bar)
    counts as hiding it; a silhouette tracker loses a target cut by a bar. Status: geometric estimate; set
    in cfcb5f7 while the ray defect kept it dead, kept on that reasoning, not re-tuned; plausible 0 (a
    tracker robust to thin bars) to 0.15 m. On the old red route's last two states it made 0.86 / 0.00 of
    0.86 / 0.29 (docs/simulator.md); the reference routes of 2026-12-24 are in full view."""
    loc_noise_range: float = 0.01
    """Extra localisation noise std [m] per metre of paid-out tether (position = exit angles x length, so 0.01
    rad = 0.6 deg of angle error is 1 cm per metre), added at any visibility. Status: kept from the
    failure-profile tuning (new in cfcb5f7); within 0.005-0.03 m/m (exit-angle sensing of 0.3-2 deg)."""
    loc_tau: float = 0.3
    """Correlation time [s] of the localisation error: the smoothing of a tracker and filter fed at 30 fps
    (~10 frames), so an error persists over many control steps; also the lag with which the estimate follows
    the tether-angle bias (``loc_tether_bias``). Status: estimate (first simulator),
    plausible 0.1-1 s."""
    loc_latency: float = 0.1
    """Age [s] of the position fix the controller sees (rounded to control steps): the ground robot's camera
    tracker delivers where the UAV was; the velocity estimate stays current (IMU-aided). 0.1 s: a 30 fps
    frame, ~30-50 ms of detection and tracking, ~20 ms of radio link. Status: estimate, plausible
    0.05-0.2 s."""
    vel_noise: float = 0.05
    """Velocity estimate noise std [m/s], white per control step (48 Hz): an IMU-aided filter's velocity;
    through kd = 4 it is 0.2 N of force noise on 1 kg. Status: estimate (first simulator), plausible
    0.02-0.1 m/s."""
    tether_pull: float = 0.02
    """Spool tension [N] per metre of paid-out tether, towards the anchor: 0.06 N at 3 m. Cable weight and
    drag are simulated; the length-dependent spool mechanism is a constant-torque drum whose radius shrinks
    as it pays out (1 N -> 1.7 N from 5 to 3 cm over 10 m: 0.07 N/m); a tension-controlled spool gives 0.
    Status: estimate (first simulator), 0-0.07 N/m; negligible either way."""
    tether_sway: float = 0.005
    """Std of the cable's swaying tug [fraction of m g per m paid out]: 0.13 N at 2.7 m (times the level).
    Drag on a 3-6 mm cable (0.5 rho Cd d u^2 = 0.002-0.004 u^2 N/m) is ~0.01 N for a 1 m/s draught over 3 m,
    0.02-0.15 N on the 0.4 m nearest the UAV in its 5-10 m/s rotor wash; a swinging cable's tension varies by
    ~10% of its 1.1 N weight, 0.1 N: about 0.1-0.2 N at 3 m, 0.004-0.007 per m. Status: estimate (upper
    half). Until issue 17 this was 0.022, kept from the old simulator's tuning: 4.4x this."""
    snag_rate: float = 0.07
    """Snag hazard [1/s] per link touching an obstacle. No model gives it; as a catch chance per fixture, a
    cable sliding at 0.5 m/s past posts 0.5 m apart meets one a second: 0.07/s = 7% per post. Status: kept
    from the failure-profile tuning (0.25 -> 0.09 -> 0.07, cfcb5f7, 22e061e); unmeasured, 0.01-0.3/s."""
    snag_hold: float = 2.0
    """Mean holding force [N] of a snag (a pin of limited force, exponential per snag): friction of a cable
    wedged on an edge; the capstan bound for the 1 N spool tension over a 90 deg bend at mu 0.64 is 1 N x
    (e^1.0 - 1) = 1.7 N. 2 N: a fifth of the 11.8 N thrust margin, so most snags pull free and some hold.
    Status: estimate, plausible 0.5-5 N."""
    snag_slip: float = 0.05
    """A snag lets go when its link has been dragged this far [m] from where it caught (the cable slid off the
    edge): about two diameters of the 24 mm collision capsule; a real 4-6 mm cable clears a 40 mm rail edge
    after ~0.02-0.03 m. Status: estimate tied to the capsule size, plausible 0.02-0.1 m."""


@dataclass(frozen=True)
class WakeConfig:
    """The vehicle's own wake (:mod:`envs.wake`): wash shed along the flown trajectory, held by nearby
    surfaces and met again. ``fraction: 0`` switches the channel off."""

    fraction: float = 0.25
    """Share [-] of the rotors' induced velocity left in the turbulent wash that lingers where the vehicle
    passed (the slipstream's own 2 v_i convects away): recirculating outwash next to a surface peaks at
    ~0.5-0.7 v_i with turbulent fluctuations of a fifth to a half of that (ground-effect flow studies);
    0.25 v_i = 2.3 m/s in hover. Status: estimate, plausible 0.1-0.5."""
    air_density: float = 1.2
    """Air density rho [kg/m^3] at room temperature, sea level. Status: physical."""
    disc_area: float = 0.048
    """Rotor disc area A [m^2] of all rotors: four discs of radius 0.062 m (uav.radius's 5-inch props),
    4 pi 0.062^2. With rho it gives v_h = sqrt(m g / (2 rho A)) = 9.2 m/s in hover. Status: physical (the
    vehicle's geometry)."""
    free_decay: float = 0.1
    """Lifetime [s] of a parcel in free air: the slipstream leaves the rotor's place at v_i ~ 9 m/s (0.03 s
    for 0.3 m), the slower entrained air around it in ~0.1-0.3 s. Status: estimate, plausible 0.05-0.3 s."""
    held_decay: float = 1.5
    """Extra lifetime [s] of a parcel shed against a surface (zero clearance): a recirculation cell the size of
    the stairwell (1-2 m) turning over at ~1 m/s. Status: estimate, plausible 0.5-3 s."""
    hold_scale: float = 0.3
    """Clearance [m] over which a surface holds the wash (lifetime free_decay + held_decay exp(-c / scale)):
    about the vehicle's size and the width of its wake (0.3 m). Status: estimate, plausible 0.15-0.6 m."""
    core: float = 0.15
    """Initial half-width [m] of a parcel (Gaussian std): the rotors' span about the centre, the UAV radius.
    Status: geometric, plausible 0.1-0.2 m."""
    spread: float = 0.2
    """Growth [m/s] of a parcel's width with age (turbulent diffusion at the wash's fluctuation speed, a
    tenth to a quarter of the 2.3 m/s lingering wash). Status: estimate, plausible 0.1-0.5 m/s."""
    min_age: float = 0.25
    """Youngest wash [s] that counts as met again: younger wash is the current slipstream, which the thrust
    model and the near-surface turbulence terms already carry; one eddy time (turbulence_tau). Status:
    modelling boundary, plausible 0.1-0.5 s."""
    shed_interval: float = 0.0417
    """Time [s] between two parcels, rounded to whole control steps (2 at 48 Hz): 1 cm of flight at 0.25 m/s
    ... 4 cm at 0.87 m/s, well under a parcel's 0.15 m width. Status: numerical setting."""
    ring: int = 128
    """Parcels kept (a fixed ring buffer): 128 x 1/24 s = 5.3 s of wake, 3.3 lifetimes of the longest-lived
    parcel (1.6 s, weight e^-3.3 = 0.04 when overwritten). Status: numerical setting."""


@dataclass(frozen=True)
class FailureConfig:
    """Failure detectors. Every failure is an event of the vehicle or the world: a contact, loss of control
    (tilt past a limit, or a sustained oscillation of the vehicle's own attitude), a near-collision abort,
    or a state not reached in time (sim.move_timeout). A lag behind the setpoint is never a failure."""

    max_tilt: float = 0.7
    """Attitude past this tilt [rad] is ``loss_of_control`` (40 deg, 0.2 rad beyond the controller's 0.5 rad
    limit: the attitude loop has lost track; thrust could hold altitude to 63 deg). Status: detector
    definition, plausible 0.6-1.0."""
    oscillation_amplitude: float = 0.6
    """Optional ``oscillation`` detector (off by default, see ``detectors``): a *swing* is a reversal of one
    component of the attitude error (the body z axis against the one the controller commanded, world x and
    y: roll and pitch) between two extremes at least this far apart [rad, peak to peak] ... Status:
    detector definition, plausible 0.5-0.8 rad."""
    oscillation_swings: int = 4
    """... and this many swings (two full cycles) ..."""
    oscillation_window: float = 2.0
    """... within this time [s] are an ``oscillation`` failure (two cycles at 1 Hz or faster). Status:
    detector definition, plausible 1.5-3 s."""
    near_collision_margin: float = 0.03
    """True clearance [m] from the vehicle's surface below which the flight is aborted as a
    ``near_collision`` (a safety pilot's or an onboard monitor's call): three times the tracker's 0.01 m
    error in full view, the closest approach the monitor can tell from a contact. Planned states keep at
    least half a cell (0.125 m; envs.scene: a free cell holds the sphere anywhere in it), so the abort never
    fires on a plan flown on its centres. 0 switches the detector off. Status: detector definition,
    plausible 0.02-0.1 m (below one cell)."""
    bend_error: float = 0.15
    """A failure is attributed to ``tether_contact`` when, at that moment, a link is snagged or the cable bent
    over an edge puts the tether-angle estimate more than this [m] off the true position (the UAV radius).
    Status: attribution threshold (changes the label, not the outcome)."""
    detectors: tuple[str, ...] = ("loss_of_control", "near_collision")
    """The detectors switched on, beyond collisions and ``stuck`` (always on: a contact is a contact, and a
    state never reached is never finished). ``oscillation`` is off by default: this vehicle's attitude loop
    (7.7 rad/s at 48 Hz control) trails its own commands by 0.4-0.6 rad in still air whenever a plan asks for
    a turn or a stop, with up to 7 swings of 0.5 rad or more within 2 s on the turn, near-obstacle and check
    families (docs/simulator.md), so no threshold tells a wobble from flying the plan. A wobble that matters ends in
    a contact, a near-collision, a tilt past ``max_tilt`` or a state not reached, which is the paper's own
    account of its oscillation failures ("Oscillation leads to collision or not being able to reach a certain
    state", Sec. V.C). benchmarks/ablation.py switches each detector on and off."""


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
    wake: WakeConfig = field(default_factory=WakeConfig)
    """The vehicle's own wake."""
    failure: FailureConfig = field(default_factory=FailureConfig)
    """Failure detectors."""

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
            raise ConfigError(f"{key} must be true or false, got {short_repr(value)}")
        return value
    if tp is int:
        if isinstance(value, bool) or not isinstance(value, (int, float)) or value != int(value):
            raise ConfigError(f"{key} must be an integer, got {short_repr(value)}")
        return int(value)
    if tp is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
            raise ConfigError(f"{key} must be a finite number, got {short_repr(value)}")
        return float(value)
    if tp is str:
        if not isinstance(value, str):
            raise ConfigError(f"{key} must be a string, got {short_repr(value)}")
        return value
    if origin in (tuple, list):
        args = typing.get_args(tp)
        if not isinstance(value, (list, tuple)):
            raise ConfigError(f"{key} must be a list, got {short_repr(value)}")
        if origin is list or (len(args) == 2 and args[1] is Ellipsis):
            inner = args[0] if args else Any
            items = [coerce(inner, v, f"{key}[{i}]", build) for i, v in enumerate(value)]
            return items if origin is list else tuple(items)
        if len(value) != len(args):
            raise ConfigError(f"{key} must have {len(args)} elements, got {len(value)}")
        return tuple(coerce(a, v, f"{key}[{i}]", build) for i, (a, v) in enumerate(zip(args, value)))
    if origin is dict or tp is dict:
        if not isinstance(value, dict):
            raise ConfigError(f"{key} must be a mapping, got {short_repr(value)}")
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
        raise last or ConfigError(f"{key}: bad value {short_repr(value)}")
    return value


SWITCHABLE_DETECTORS: tuple[str, ...] = ("loss_of_control", "oscillation", "near_collision")
"""Detectors ``failure.detectors`` may switch off (collisions and ``stuck`` are always on)."""

REMOVED_KEYS: dict[str, str] = {
    **{k: "the stop-and-go simulator" for k in ("sim.flight", "sim.cruise_speed")},
    **{k: "the wake pulse computed from the turn angle and the move length"
       for k in ("disturbances.turn_gain", "disturbances.accel_gain", "disturbances.transient_tau")},
    "disturbances.tether_bias": "the drawn per-contact localisation bias (the bias now comes from the simulated cable)",
    **{k: "the tracking-error detector (a lag behind the setpoint is not a failure; issue 27)"
       for k in ("failure.max_tracking_error", "failure.oscillation_time")},
    "disturbances.snag_release_rate": "the drawn snag release (a snag now lets go by physics: snag_hold, snag_slip)",
    **{k: "the tether_contact timers (a snag or a contact now fails a flight only through what it does)"
       for k in ("failure.lost_localisation_time", "failure.contact_time")},
}
"""Settings of earlier simulators, refused with what replaced them."""


def _build(cls: type, data: Any, prefix: str) -> Any:
    if data is None:
        data = {}
    if not isinstance(data, dict):
        raise ConfigError(f"{prefix or 'config'} must be a mapping, got {short_repr(data)}")
    hints = typing.get_type_hints(cls)
    names = {f.name for f in dataclasses.fields(cls)}
    for k in data:
        if k not in names:
            where = f"{prefix}.{k}" if prefix else k
            if where in REMOVED_KEYS:
                raise ConfigError(f"config key {where!r} was removed with {REMOVED_KEYS[where]}; delete it")
            raise ConfigError(f"unknown config key {short_repr(where)}; known keys: {sorted(names)}")
    kwargs = {}
    for f in dataclasses.fields(cls):
        if f.name in data:
            kwargs[f.name] = coerce(hints[f.name], data[f.name], f"{prefix}.{f.name}" if prefix else f.name)
    return cls(**kwargs)


def _check(cond: bool, key: str, msg: str, value: Any) -> None:
    if not cond:
        raise ConfigError(f"{key} {msg}, got {short_repr(value)}")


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
    _check(d.loc_tether_bias <= 1, "disturbances.loc_tether_bias", "must be in [0, 1]", d.loc_tether_bias)
    _check(s.reference_max_accel > 0, "sim.reference_max_accel", "must be > 0", s.reference_max_accel)
    w = cfg.wake
    _check(w.fraction >= 0, "wake.fraction", "must be >= 0 (0 switches the wake off)", w.fraction)
    for k in ("air_density", "disc_area", "free_decay", "hold_scale", "core", "shed_interval"):
        _check(getattr(w, k) > 0, f"wake.{k}", "must be > 0", getattr(w, k))
    for k in ("held_decay", "spread", "min_age"):
        _check(getattr(w, k) >= 0, f"wake.{k}", "must be >= 0", getattr(w, k))
    _check(w.shed_interval <= 1.0, "wake.shed_interval", "must be at most 1 s", w.shed_interval)
    _check(1 <= w.ring <= 4096, "wake.ring", "must be in 1..4096 parcels", w.ring)
    fl = cfg.failure
    for k in ("max_tilt", "oscillation_amplitude", "oscillation_window", "bend_error"):
        _check(getattr(fl, k) > 0, f"failure.{k}", "must be > 0", getattr(fl, k))
    _check(fl.oscillation_swings >= 2, "failure.oscillation_swings", "must be >= 2 (one swing is any correction)",
           fl.oscillation_swings)
    _check(0 <= fl.near_collision_margin < g.resolution, "failure.near_collision_margin",
           f"must be >= 0 and below one cell (grid.resolution={g.resolution})", fl.near_collision_margin)
    unknown = sorted(set(fl.detectors) - set(SWITCHABLE_DETECTORS))
    _check(not unknown, "failure.detectors", f"must name detectors among {list(SWITCHABLE_DETECTORS)}", list(fl.detectors))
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
    return yamlio.problem(e)


def read_yaml(path: str | Path, what: str = "config file") -> dict[str, Any]:
    """The top-level mapping of the YAML file ``path`` (``{}`` for an empty file), read with
    the project's strict loader (:mod:`risk.yamlio`: no anchors or aliases, no duplicate keys).

    Raises
    ------
    ConfigError
        The file is missing, unreadable, not UTF-8 text, not valid YAML (the message gives
        the line and column), uses an anchor or alias, repeats a key (naming it and both
        lines) or is not a mapping at the top level; one line naming the file.
    """
    data = yamlio.read(path, what, error=ConfigError)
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
    path = resolve_config(path) if path is not None else DEFAULT_CONFIG_PATH
    data = read_yaml(path)
    if overlay is not None:
        data = _deep_merge(data, read_yaml(resolve_config(overlay), "overlay file"))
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
