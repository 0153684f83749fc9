"""Risk elements: the interface and the paper's six built-in elements (Sec. III.B, V.B).

A risk element is any object with

* ``name: str``,
* ``category``: ``"locale"`` (reads only s_i), ``"action"`` (reads at most s_{i-2}, s_{i-1},
  s_i) or ``"traverse"`` (reads the whole history s_0..s_i),
* ``__call__(history) -> float``: ``history`` is an (i+1, dim) int array of states
  s_0..s_i; the result is r_k(s_0..s_i) in [0, 1).

The built-in elements are a physical feature (computed by :mod:`risk.features`) passed
through a monotone risk curve (:mod:`risk.curves`). Besides ``__call__`` they offer the
fast forms planners use:

* locale: ``cell_risk()`` -> per-cell array of r_k, shape = grid shape;
* action: ``move_pair_risk(moves)`` -> (C+1, C) array, r_k of a state reached by move
  ``j`` after previous move ``p`` (row ``C`` = no previous move, i.e. state s_1);
* traverse: ``initial(cell)``, ``advance(state, cell)``, ``value(state)`` and
  ``key(state)`` (a hashable summary: two histories with equal key and equal current
  state have equal future risk, which is what the exact planner merges on).

:class:`JointFeatureElement` is the one element of all six features at once (an
interaction, e.g. of the tether's contact with how the UAV moves); it is a traverse
element with the incremental form, plus ``state_risk(rows)`` on feature rows. With a goal
its rows may also hold the stop flag (``risk.features.STOP``: 1 at the goal, where the
UAV stops and hovers), and with ``bend`` the taut tether's bend
(``risk.features.TETHER_BEND``). :class:`StopElement` is the element of that flag alone: a
locale element of the task, since it reads s_i and the goal.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any, Protocol, runtime_checkable

import numpy as np

from .curves import DEFAULT_CURVES, LogisticCurve
from .features import FEATURE_NAMES, STOP, TETHER_BEND, FeatureContext, path_features, state_features, turn_angle
from .tether import TetherState

__all__ = [
    "CATEGORIES",
    "RiskElement",
    "FeatureElement",
    "LocaleFeatureElement",
    "ActionFeatureElement",
    "TraverseFeatureElement",
    "JointFeatureElement",
    "JOINT_COLUMNS",
    "joint_width",
    "StopElement",
    "paper_elements",
    "check_element",
    "check_history",
]

CATEGORIES = ("locale", "action", "traverse")

JOINT_COLUMNS: dict[str, int] = {**{n: i for i, n in enumerate(FEATURE_NAMES)}, STOP: len(FEATURE_NAMES),
                                 TETHER_BEND: len(FEATURE_NAMES) + 1}
"""Column of each feature in a :class:`JointFeatureElement`'s rows: the paper's six, then the
stop flag, then the tether's bend (the one layout every planner and model uses)."""


def joint_width(goal: bool, bend: bool) -> int:
    """Columns of a joint element's rows: 6; 7 with the stop flag (``goal``); all of
    :data:`JOINT_COLUMNS` with the bend (the flag then 0.0 without a goal)."""
    return len(JOINT_COLUMNS) if bend else len(FEATURE_NAMES) + bool(goal)


@runtime_checkable
class RiskElement(Protocol):
    """What a risk element must offer (see the module docstring)."""

    name: str
    category: str

    def __call__(self, history: np.ndarray) -> float: ...


def check_element(element: Any) -> None:
    """Raise ValueError unless ``element`` meets :class:`RiskElement`."""
    name = getattr(element, "name", None)
    if not isinstance(name, str) or not name:
        raise ValueError(f"risk element {element!r} needs a non-empty str attribute 'name'")
    if getattr(element, "category", None) not in CATEGORIES:
        raise ValueError(
            f"risk element {name!r} has category {getattr(element, 'category', None)!r}; "
            f"expected one of {CATEGORIES}"
        )
    if not callable(element):
        raise ValueError(f"risk element {name!r} is not callable")


def check_history(history, ndim: int | None = None) -> np.ndarray:
    """Return ``history`` as an (i+1, dim) int64 array or raise ValueError."""
    h = np.asarray(history)
    if h.ndim != 2 or h.shape[0] < 1 or (ndim is not None and h.shape[1] != ndim):
        want = f"(i+1, {ndim})" if ndim is not None else "(i+1, dim)"
        raise ValueError(f"history must be a non-empty {want} array of states, got shape {h.shape}")
    if not np.issubdtype(h.dtype, np.integer):
        if not np.all(np.isfinite(h)) or not np.all(h == np.round(h)):
            raise ValueError("history must hold integer cell indices")
    return h.astype(np.int64)


class FeatureElement:
    """A built-in element: ``r_k = curve(feature_k(history))``.

    Parameters
    ----------
    feature : str
        One of :data:`risk.features.FEATURE_NAMES` (a traverse element: also
        ``"tether_bend"``, :data:`risk.features.TETHER_BEND`).
    ctx : FeatureContext
        Grid, camera and tether anchor of the scene.
    curve : callable, optional
        Feature -> risk map (vectorised over numpy arrays); default from
        :data:`risk.curves.DEFAULT_CURVES` (the paper's six only: a ``tether_bend``
        element needs its curve).
    name : str, optional
        Defaults to the feature name.
    """

    category: str = ""
    _extra: tuple[str, ...] = ()  # features beyond the paper's six this kind accepts

    def __init__(self, feature: str, ctx: FeatureContext, curve=None, name: str | None = None):
        known = FEATURE_NAMES + self._extra
        if feature not in known:
            raise ValueError(f"unknown feature {feature!r} for {type(self).__name__}; known: {known}")
        if curve is None and feature not in DEFAULT_CURVES:
            raise ValueError(f"{type(self).__name__} {feature!r} has no default curve; pass curve=")
        self.feature = feature
        self.column = FEATURE_NAMES.index(feature) if feature in FEATURE_NAMES else None
        self.ctx = ctx
        self.curve = curve if curve is not None else DEFAULT_CURVES[feature]
        self.name = name or feature

    def __repr__(self) -> str:
        return f"{type(self).__name__}({self.name!r})"

    def from_features(self, values) -> np.ndarray:
        """Risk from this element's feature values (array)."""
        return np.asarray(self.curve(np.asarray(values, dtype=float)), dtype=float)

    def __call__(self, history) -> float:
        h = check_history(history, self.ctx.grid.ndim)
        return float(self.from_features(self._history_features(h)))

    def _history_features(self, h: np.ndarray) -> float:
        return float(path_features(self.ctx, h)[-1, self.column])


class LocaleFeatureElement(FeatureElement):
    """Locale-dependent: distance to the closest obstacle [m] or visibility [0, 1]."""

    category = "locale"
    _cache: np.ndarray | None = None

    def cell_risk(self) -> np.ndarray:
        """r_k of every cell (occupied cells hold the value of their feature, unused)."""
        if self._cache is None:
            field = self.ctx.distance if self.feature == "distance" else self.ctx.visibility
            self._cache = self.from_features(field)
        return self._cache

    def _history_features(self, h: np.ndarray) -> float:
        s = self.ctx.grid.check_cell(h[-1], f"state {len(h) - 1}")
        field = self.ctx.distance if self.feature == "distance" else self.ctx.visibility
        return float(field[s])


_TURNS: dict[bytes, np.ndarray] = {}


def move_turns(moves: np.ndarray) -> np.ndarray:
    """(C, C) turn angle [rad] of move j after move p (:func:`risk.features.turn_angle`),
    for (C, ndim) float ``moves``; computed once per move set (a planner asks for it on
    every plan). A read-only array."""
    m = np.ascontiguousarray(moves, dtype=float)
    key = m.tobytes() + bytes(str(m.shape), "ascii")
    out = _TURNS.get(key)
    if out is None:
        c = len(m)
        zero = np.zeros(m.shape[1])
        out = np.array([[turn_angle(zero, m[p], m[p] + m[j]) for j in range(c)] for p in range(c)]).reshape(c, c)
        out.setflags(write=False)
        _TURNS[key] = out
    return out


class ActionFeatureElement(FeatureElement):
    """Action-dependent: action length [m] or turn angle [rad]."""

    category = "action"

    def move_pair_risk(self, moves) -> np.ndarray:
        """(C+1, C) r_k for previous move p (row; C = none) and current move j (column)."""
        m = np.asarray(moves, dtype=float)
        c = len(m)
        feat = np.zeros((c + 1, c))
        if self.feature == "action_length":
            feat[:] = np.linalg.norm(m, axis=1)[None, :] * self.ctx.grid.resolution
        else:
            feat[:c] = move_turns(m)
        return self.from_features(feat)

    def _history_features(self, h: np.ndarray) -> float:
        # Only the last three states matter; avoid walking a long history.
        return float(path_features(self.ctx, h[-3:])[-1, self.column])


class TraverseFeatureElement(FeatureElement):
    """Traverse-dependent: taut tether length [m], number of tether contacts, or (beyond the
    paper) the tether's bend at its contacts [rad] (:meth:`risk.tether.TautTether.bend`)."""

    category = "traverse"
    _extra = (TETHER_BEND,)

    def _history_features(self, h: np.ndarray) -> float:
        if self.feature != TETHER_BEND:
            return super()._history_features(h)
        return self.ctx.tether.bend(self.ctx.tether.run(self.ctx.grid.check_path(h, r_c=np.inf))[-1])

    def initial(self, cell) -> TetherState:
        return self.ctx.tether.start(cell)

    def advance(self, state: TetherState, cell) -> TetherState:
        return self.ctx.tether.step(state, cell)

    def value(self, state: TetherState) -> float:
        if self.feature == "tether_length":
            x = self.ctx.tether.length_m(state)
        elif self.feature == TETHER_BEND:
            x = self.ctx.tether.bend(state)
        else:
            x = float(state.n_contacts)
        return float(self.from_features(x))

    @staticmethod
    def key(state: TetherState):
        return state.contacts


class StopElement:
    """``r = curve(stop(s_i))``, stop = 1 at the goal and 0 elsewhere: the risk of the state
    where the UAV stops.

    The UAV flies through every state of a path but the last, where it brakes to rest and
    hovers until settled (``envs``' continuous flight); that state is riskier than a pass
    through the same cell (:mod:`risk.features`, ``stop``). On a path a planner returns the
    last state is the goal (a path never repeats a cell), so the element reads only s_i and
    the task's goal: category locale, with ``cell_risk()`` = ``curve(0)`` everywhere and
    ``curve(1)`` at the goal.

    Parameters
    ----------
    ctx : FeatureContext
    goal : sequence of int
        The goal cell (checked to be a free cell of ``ctx.grid``).
    curve : callable
        Stop flag (0.0 or 1.0, vectorised over numpy arrays) -> risk in [0, 1).
    name : str, default "stop"
    """

    category = "locale"

    def __init__(self, ctx: FeatureContext, goal, curve, name: str = STOP):
        if not callable(curve):
            raise ValueError(f"StopElement {name!r}: curve must be callable, got {type(curve).__name__}")
        g = ctx.grid.check_path(np.asarray([goal]), r_c=np.inf)[0]  # ValueError naming a bad goal
        self.ctx, self.goal, self.curve, self.name = ctx, tuple(int(v) for v in g), curve, name

    def __repr__(self) -> str:
        return f"StopElement({self.name!r}, goal={self.goal})"

    def cell_risk(self) -> np.ndarray:
        """Per-cell r: ``curve(0)`` everywhere, ``curve(1)`` at the goal (grid shape)."""
        out = np.full(self.ctx.grid.shape, float(np.asarray(self.curve(np.array([0.0])))[0]))
        out[self.goal] = float(np.asarray(self.curve(np.array([1.0])))[0])
        return out

    def __call__(self, history) -> float:
        h = check_history(history, self.ctx.grid.ndim)
        flag = 1.0 if tuple(int(v) for v in h[-1]) == self.goal else 0.0
        return float(np.asarray(self.curve(np.array([flag])))[0])


@dataclass(frozen=True)
class JointState:
    """Summary state of :class:`JointFeatureElement`: the last (up to three) cells and the
    taut tether there."""

    recent: tuple[tuple[int, ...], ...]
    tether: TetherState


class JointFeatureElement:
    """``r = fn(f(s_i))``: one element of the whole feature row of state s_i.

    ``f(s_i)`` is the (6,) row of :func:`risk.features.state_features` (columns
    :data:`~risk.features.FEATURE_NAMES`: distance [m], visibility, action length [m],
    turn [rad], tether length [m], tether contacts), and with ``goal`` one more column, the
    stop flag (1.0 when s_i is the goal; see :class:`StopElement`). With ``bend`` the rows
    have 8 columns: the six, the stop flag (0.0 everywhere without a goal) and the taut
    tether's bend [rad] (:meth:`risk.tether.TautTether.bend`). A product of one-feature
    elements cannot say that a contact is safe in a gentle straight move and not in a turn;
    this element can. It reads the tether, so its category is traverse; its summary state is
    the last three cells and the tether (:class:`JointState`), and its merge key the
    tether's contacts (the planner's label holds the cell and the last move already).

    Parameters
    ----------
    ctx : FeatureContext
    fn : callable
        (n, K) float array of feature rows -> (n,) risks in [0, 1); K = 6, or 7 with
        ``goal``, or 8 with ``bend``.
    name : str, default "interaction"
    goal : sequence of int, optional
        The task's goal: the rows then end with the stop flag.
    columns : sequence of int, optional
        The columns of the rows ``fn`` reads (default: all). A planner may then tabulate the
        element over fewer arguments (a pair of locale features does not change with the
        tether or the move); ``fn`` must not depend on the other columns.
    bend : bool, default False
        Rows end with the stop flag and the tether's bend (K = 8).
    """

    category = "traverse"

    def __init__(self, ctx: FeatureContext, fn, name: str = "interaction", goal=None, columns=None,
                 bend: bool = False):
        if not callable(fn):
            raise ValueError(f"JointFeatureElement {name!r}: fn must be callable, got {type(fn).__name__}")
        self.ctx, self.fn, self.name = ctx, fn, name
        self.goal = None if goal is None else tuple(int(v) for v in ctx.grid.check_path(np.asarray([goal]),
                                                                                         r_c=np.inf)[0])
        self.bend = bool(bend)
        self.width = joint_width(self.goal is not None, self.bend)
        cols = tuple(range(self.width)) if columns is None else tuple(sorted({int(c) for c in columns}))
        if not cols or cols[0] < 0 or cols[-1] >= self.width:
            raise ValueError(f"JointFeatureElement {name!r}: columns must lie in 0..{self.width - 1}, got {columns!r}")
        self.columns = cols

    def __repr__(self) -> str:
        goal = "" if self.goal is None else f", goal={self.goal}"
        return f"JointFeatureElement({self.name!r}{goal}{', bend=True' if self.bend else ''})"

    def state_risk(self, rows) -> np.ndarray:
        """Risks of (n, K) feature rows (K = 6; 7 with the stop flag last; 8 with ``bend``:
        the stop flag, then the bend), shape (n,)."""
        x = np.asarray(rows, dtype=float)
        if x.ndim != 2 or x.shape[1] != self.width:
            raise ValueError(f"{self.name!r}: feature rows must have shape (n, {self.width}), got {x.shape}")
        r = np.asarray(self.fn(x), dtype=float)
        if r.shape != (len(x),):
            raise ValueError(f"{self.name!r}: fn returned shape {r.shape} for {len(x)} rows")
        return r

    def _row(self, six: np.ndarray, cell, tether: TetherState | None = None) -> np.ndarray:
        if self.goal is None and not self.bend:
            return six
        stop = 1.0 if self.goal is not None and tuple(int(v) for v in cell) == self.goal else 0.0
        if not self.bend:
            return np.append(six, stop)
        return np.append(six, [stop, self.ctx.tether.bend(tether)])

    def __call__(self, history) -> float:
        h = check_history(history, self.ctx.grid.ndim)
        tether = self.ctx.tether.run(self.ctx.grid.check_path(h, r_c=np.inf))[-1] if self.bend else None
        return float(self.state_risk(self._row(path_features(self.ctx, h)[-1], h[-1], tether)[None])[0])

    def initial(self, cell) -> JointState:
        c = tuple(int(v) for v in cell)
        return JointState((c,), self.ctx.tether.start(c))

    def advance(self, state: JointState, cell) -> JointState:
        c = tuple(int(v) for v in cell)
        return JointState((*state.recent[-2:], c), self.ctx.tether.step(state.tether, c))

    def value(self, state: JointState) -> float:
        six = state_features(self.ctx, state.recent, state.tether)
        return float(self.state_risk(self._row(six, state.recent[-1], state.tether)[None])[0])

    @staticmethod
    def key(state: JointState):
        return state.tether.contacts


def paper_elements(
    ctx: FeatureContext,
    curves: Mapping[str, LogisticCurve] | None = None,
    names: Sequence[str] = FEATURE_NAMES,
) -> list[FeatureElement]:
    """The paper's six elements (or the subset ``names``), in the paper's column order."""
    curves = dict(DEFAULT_CURVES) if curves is None else {**DEFAULT_CURVES, **curves}
    kinds = {
        "distance": LocaleFeatureElement,
        "visibility": LocaleFeatureElement,
        "action_length": ActionFeatureElement,
        "turn": ActionFeatureElement,
        "tether_length": TraverseFeatureElement,
        "tether_contacts": TraverseFeatureElement,
    }
    out = []
    for n in names:
        if n not in kinds:
            raise ValueError(f"unknown paper element {n!r}; known: {FEATURE_NAMES}")
        out.append(kinds[n](n, ctx, curves[n]))
    return out
