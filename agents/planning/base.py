"""Planner values, the danger level and the strict planner registry.

Sources: the dissertation this project reproduces (VFF path planning for a multi-agent system of
"rasteirinho" robots sharing poses over UDP; §II.C, eqs. 3-9) for the forces and the danger level
(maximal inside the prohibited zone d <= d_min, decaying with exponent α to zero at d_max);
J. Borenstein, Y. Koren, "Real-time obstacle avoidance for fast mobile robots", IEEE Trans. SMC
19(5), 1989, for the certainty grid and its virtual force field.

Every planner is a frozen dataclass holding parameters only, registered by name with
``@register("...")``; per-tick data goes through ``plan(view) -> Plan``. ``make_planner(spec)``
builds one from a plain mapping ``{"name": ..., **params}`` and refuses unknown names, unknown
parameters (with the nearest valid spelling), wrong types and out-of-range values. Every name is
known up front (``PLANNER_MODULES``: name -> the module that registers it), but a planner's module
is imported only on first use, so an agent holds only the planner it runs (mpc's casadi and orca's
pyrvo add about 16 MB to a process). The registry is one module-level dict that each module's
decorators add to once, on that module's import, and that nothing else mutates.

Shared parameters (``PlannerParams``) on every planner: ``k_att``, ``k_rep``, ``alpha``,
``d_min``, ``d_max`` [paper: the dissertation's Tables 1-8 give K_rep 1.5-2, K_att 1, α 0,
d_max 2.7 m, d_min 0; the defaults are Table 1's]. The defaults are the dissertation's
algorithms; every addition of ours is a named option, off by default:

- ``goal_horizon`` (default False): when True, an obstacle (occupied cell, obstacle point or
  agent) farther from the robot than the goal does not repel. Nothing in the sources; kept for
  comparison (with α = 0 and K_rep > K_att a goal closer than d_max to a wall is hard to reach
  without it).
- ``point_d_max`` (default None = d_max): the danger distance of obstacle points and other agents.
  The dissertation: "as for static obstacles, for mobile obstacles you must also define a minimum
  and a maximum distance" and its tables give one d_max, 2.7 m, for every run.
- ``map_fov_deg`` (default 360 = the whole known map, as the dissertation's simulations assume):
  the known map's cells repel only when they lie within ±map_fov_deg/2 of the robot's heading
  (and within d_max), a model of a robot that feels the mapped obstacles only through its front
  Kinect (57°). See ``sight``.

Danger level U(d) [choice of form; the dissertation describes it in words]:

    U = 1                                   d <= d_min   (prohibited zone)
    U = ((d_max - d) / (d_max - d_min))^α   d_min < d < d_max
    U = 0                                   d >= d_max

continuous at d_max for α > 0; for α = 0 it is the constant 1 everywhere inside d_max.
"""

from __future__ import annotations

import importlib
import math
import types
import typing
from collections.abc import Callable, Mapping
from dataclasses import dataclass, fields, is_dataclass
from types import MappingProxyType
from typing import Any, Literal, Protocol, TypeVar, overload

import numpy as np

from agents.planning.grid import KnownMap

Vec = tuple[float, float]  # [m] or force units [-]

COMPONENT_KEYS = ("attraction", "repulsion", "center_of_mass", "auxiliary", "agents", "points")
ZERO: Vec = (0.0, 0.0)


@dataclass(frozen=True, eq=False)
class PlannerView:
    """Everything a planner may look at in one tick (frozen; arrays are not copied)."""

    map: KnownMap  # the known static map as a certainty grid
    position: Vec  # estimated robot position [m]
    heading: float  # estimated heading [rad]
    goal: Vec  # final goal [m]
    points: np.ndarray  # (N, 2) world-frame obstacle points: held camera point, peers' points [m]
    agents: np.ndarray  # (M, 3) other agents (x, y, radius) from pose messages [m]
    memory: Mapping[str, object] | None = None  # the planner's state from its previous Plan
    t: float = 0.0  # simulation time [s]
    # Optional, for the velocity-space planners (orca, mpc): per row of ``agents``, the peer's
    # world-frame velocity from its pose message and the sim time that pose was stamped,
    # (M, 3) vx [m/s], vy [m/s], t_pose [s]; None when not known.
    velocities: np.ndarray | None = None
    # Optional, for the histogram planners (vfh+, vfh+d): every valid depth-camera reading of this
    # frame as a world-frame point, (K, 2) [m]; filled only for planners with ``uses_scan = True``.
    scan: np.ndarray | None = None
    # Optional, for ``camera = "all-points"``: every camera point of this frame that is not the
    # known map or a peer reporting its pose (or the last such frame, held), (J, 2) [m]; None
    # with the default ``camera = "nearest"``, which sees the camera only through ``points``.
    camera_points: np.ndarray | None = None


@dataclass(frozen=True)
class Plan:
    """A planner's output: the resultant force, its parts and the point it steers for."""

    force: Vec  # resultant force [-] (attraction normalized to K_att)
    components: Mapping[str, Vec]  # every key of COMPONENT_KEYS, (0, 0) when unused
    subgoal: Vec  # the goal, or the auxiliary attraction point [m]
    memory: Mapping[str, object] | None = None  # state to hand back in the next view (read-only)


def make_plan(parts: Mapping[str, Vec], subgoal: Vec, memory: Mapping[str, object] | None) -> Plan:
    """A Plan from some of the named components; missing ones are zero, the force is their sum."""
    comps = {key: parts.get(key, ZERO) for key in COMPONENT_KEYS}
    for key in parts:
        if key not in comps:
            raise ValueError(f"unknown plan component {key!r} (known: {', '.join(COMPONENT_KEYS)})")
    fx = sum(v[0] for v in comps.values())
    fy = sum(v[1] for v in comps.values())
    return Plan((fx, fy), comps, subgoal, memory)


class Planner(Protocol):
    def plan(self, view: PlannerView) -> Plan: ...


@overload
def danger(d: float, d_min: float, d_max: float, alpha: float) -> float: ...
@overload
def danger(d: np.ndarray, d_min: float, d_max: float, alpha: float) -> np.ndarray: ...
def danger(d: float | np.ndarray, d_min: float, d_max: float, alpha: float) -> float | np.ndarray:
    """Danger level U(d) in [0, 1] of a point at distance d [m] from an obstacle (see module doc).

    Scalar in, float out (plain math, the fast path); an ndarray in, an ndarray out.
    """
    if isinstance(d, np.ndarray):
        span = d_max - d_min
        ratio = np.clip((d_max - d) / span, 0.0, 1.0)
        inside = np.ones_like(ratio) if alpha == 0 else ratio**alpha
        return np.where(d <= d_min, 1.0, np.where(d >= d_max, 0.0, inside))
    if d <= d_min:
        return 1.0
    if d >= d_max:
        return 0.0
    if alpha == 0:
        return 1.0
    return ((d_max - d) / (d_max - d_min)) ** alpha


@dataclass(frozen=True)
class PlannerParams:
    """Parameters shared by every planner [paper: Tables, K_rep K_att α d_max d_min]."""

    k_att: float = 1.0  # attraction gain [-]
    k_rep: float = 2.0  # repulsion gain [-]
    alpha: float = 0.0  # danger decay exponent; 0 = constant inside d_max [-]
    d_min: float = 0.0  # prohibited-zone radius (U = 1 inside) [m]
    d_max: float = 2.7  # danger distance (U = 0 beyond) [m]
    goal_horizon: bool = False  # True: obstacles farther than the goal do not repel (our option) [-]
    point_d_max: float | None = None  # danger distance of points and agents; None = d_max [m]
    map_fov_deg: float = 360.0  # known-map cells repel only within ±fov/2 of the heading [deg]
    agent_tiebreak: Literal["none", "right-hand"] = "none"  # head-on symmetry breaking (forces) [-]
    # what the camera contributes: its nearest point, held (eq. 13, the default), or the mean
    # repulsion of every point it sees (eqs. 11-12, the dissertation's first approach; forces)
    camera: Literal["nearest", "all-points"] = "nearest"

    def __post_init__(self) -> None:
        check_fields(self)
        for name in ("k_att", "k_rep", "alpha", "d_min"):
            if getattr(self, name) < 0:
                raise ValueError(f"planner parameter {name!r} must be >= 0, got {getattr(self, name)!r}")
        if not self.d_max > self.d_min:
            raise ValueError(f"planner parameter 'd_max' ({self.d_max}) must be > 'd_min' ({self.d_min})")
        if self.point_d_max is not None and not self.point_d_max > self.d_min:
            raise ValueError(
                f"planner parameter 'point_d_max' ({self.point_d_max}) must be > 'd_min' ({self.d_min})"
            )
        if not 0.0 < self.map_fov_deg <= 360.0:
            raise ValueError(f"planner parameter 'map_fov_deg' must be in (0, 360], got {self.map_fov_deg!r}")

    @property
    def point_reach(self) -> float:
        """Danger distance of obstacle points and other agents [m]."""
        return self.d_max if self.point_d_max is None else self.point_d_max

    def horizon(self, goal_distance: float) -> float:
        """Distance beyond which obstacles are ignored this tick [m]."""
        return goal_distance if self.goal_horizon else math.inf


# --- type checking of parameters ------------------------------------------------------------------


def _type_ok(value: object, hint: Any) -> bool:
    origin = typing.get_origin(hint)
    if origin is Literal:
        return value in typing.get_args(hint)
    if origin in (typing.Union, types.UnionType):
        return any(_type_ok(value, h) for h in typing.get_args(hint))
    if hint is type(None):
        return value is None
    if hint is bool:
        return isinstance(value, bool)
    if hint is float:
        return not isinstance(value, bool) and isinstance(value, int | float) and math.isfinite(value)
    if hint is int:
        return not isinstance(value, bool) and isinstance(value, int)
    if hint is str:
        return isinstance(value, str)
    raise TypeError(f"unsupported planner parameter type {hint!r}")


def check_fields(obj: object) -> None:
    """Raise ValueError if a dataclass field's value does not match its annotation."""
    hints = typing.get_type_hints(type(obj))
    for f in fields(obj):  # type: ignore[arg-type]
        value = getattr(obj, f.name)
        if not _type_ok(value, hints[f.name]):
            raise ValueError(
                f"planner parameter {f.name!r} of {type(obj).__name__} must be {_describe(hints[f.name])}, "
                f"got {value!r}"
            )
        if isinstance(value, int) and not isinstance(value, bool) and hints[f.name] is float:
            object.__setattr__(obj, f.name, float(value))  # 2 -> 2.0, so equal specs give equal planners


def _describe(hint: Any) -> str:
    origin = typing.get_origin(hint)
    if origin is Literal:
        return "one of " + ", ".join(repr(a) for a in typing.get_args(hint))
    if origin in (typing.Union, types.UnionType):
        return " or ".join(_describe(h) for h in typing.get_args(hint))
    if hint is type(None):
        return "None"
    return f"a finite {hint.__name__}" if hint in (float, int) else f"a {hint.__name__}"


# --- registry -------------------------------------------------------------------------------------

# Every planner name and the module whose ``@register`` defines it, imported on first use
# (tests/test_planners.py checks that importing each module registers exactly its names here).
PLANNER_MODULES: Mapping[str, str] = MappingProxyType(
    {
        "apf": "agents.planning.apf",
        "dwa": "agents.planning.dwa",
        "mpc": "agents.planning.mpc",
        "orca": "agents.planning.orca",
        "vff": "agents.planning.vff",
        "vff-90": "agents.planning.vff_90",
        "vff-com": "agents.planning.vff_com",
        "vff-com-aux": "agents.planning.vff_com_aux",
        "vfh+": "agents.planning.vfh_plus",
        "vfh+d": "agents.planning.vfh_plus_d",
    }
)
_REGISTRY: dict[str, type] = {}
T = TypeVar("T", bound=type)


def register(name: str) -> Callable[[T], T]:
    """Class decorator: register a planner dataclass under ``name``; a duplicate name is an error,
    and so is a name of ``PLANNER_MODULES`` registered from any module but its own."""

    def deco(cls: T) -> T:
        if name in _REGISTRY:
            raise ValueError(f"planner name {name!r} is already registered by {_REGISTRY[name].__name__}")
        owner = PLANNER_MODULES.get(name, cls.__module__)
        if owner != cls.__module__:
            raise ValueError(f"planner name {name!r} is already registered by {owner}")
        if not is_dataclass(cls) or not callable(getattr(cls, "plan", None)):
            raise TypeError(f"planner {name!r}: {cls.__name__} must be a dataclass with a plan(view) method")
        _REGISTRY[name] = cls
        return cls

    return deco


def planner_names() -> tuple[str, ...]:
    """Every planner name, sorted (without importing any planner's module)."""
    return tuple(sorted({*PLANNER_MODULES, *_REGISTRY}))


def planner_class(name: str) -> type:
    """The class registered under ``name``, importing its module on first use (ValueError with a
    suggestion if unknown)."""
    if name not in _REGISTRY and name in PLANNER_MODULES:
        importlib.import_module(PLANNER_MODULES[name])
    if name not in _REGISTRY:
        known = planner_names()
        if name in PLANNER_MODULES:  # a stale table: the module no longer registers this name
            raise ValueError(f"planner {name!r}: {PLANNER_MODULES[name]} does not register it")
        raise ValueError(f"unknown planner {name!r}{_hint(name, known)} (known: {', '.join(known)})")
    return _REGISTRY[name]


def make_planner(spec: Mapping[str, object]) -> Planner:
    """Build a planner from ``{"name": ..., **params}``, refusing anything it does not know."""
    if "name" not in spec:
        raise ValueError(f"planner spec needs a 'name' (known: {', '.join(planner_names())})")
    name = spec["name"]
    if not isinstance(name, str):
        raise ValueError(f"planner name must be a string, got {name!r}")
    cls = planner_class(name)
    known = [f.name for f in fields(cls)]
    params = {k: v for k, v in spec.items() if k != "name"}
    for key in params:
        if key not in known:
            raise ValueError(
                f"unknown parameter {key!r} for planner {name!r}{_hint(str(key), known)} "
                f"(known: {', '.join(known)})"
            )
    return cls(**params)


def _hint(word: str, options: typing.Iterable[str]) -> str:
    import difflib  # here: only an error needs it, not every agent's start-up

    near = difflib.get_close_matches(word, list(options), n=1)
    return f"; did you mean {near[0]!r}?" if near else ""
