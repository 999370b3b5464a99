"""The planners by name: :data:`PLANNERS` and :func:`make_planner` (used by the CLI, sweeps and the demo).

Each planner takes its own, typed yaw-rate option: a discrete action set
``actions_deg`` (deg/s) for ``dp`` and ``eer``, a bound ``max_rate_deg``
(deg/s) for ``goal`` and ``nlp``. :func:`rate_options` turns one action set
into the right option for any planner, so a sweep with one action list can
build every planner; :func:`build_planner` is that combination.

Examples
--------
>>> import magopt as mo
>>> prob = mo.GuidanceProblem(mo.maps.builtin("lab"), goal=(2.0, 2.5))
>>> make_planner("dp", prob, actions_deg=[-30.0, 0.0, 30.0]).actions_deg
(-30.0, 0.0, 30.0)
>>> rate_options("nlp", [-30.0, 0.0, 20.0])
{'max_rate_deg': 30.0}
"""

from __future__ import annotations

import inspect
from collections.abc import Mapping, Sequence
from types import MappingProxyType
from typing import Any

from magopt.errors import InvalidInputError
from magopt.guidance.planners.base import Planner
from magopt.guidance.planners.dp import DPPlanner
from magopt.guidance.planners.eer import EERPlanner
from magopt.guidance.planners.goal import GoalPlanner
from magopt.guidance.planners.nlp import NLPPlanner
from magopt.guidance.problem import GuidanceProblem

__all__ = ["PLANNERS", "PLANNER_NAMES", "build_planner", "make_planner", "rate_options"]

#: Planner classes by the name the ``magopt`` command and the sweeps use.
PLANNERS: Mapping[str, type[Planner]] = MappingProxyType(
    {"goal": GoalPlanner, "dp": DPPlanner, "nlp": NLPPlanner, "eer": EERPlanner}
)
#: The names of :data:`PLANNERS`, in order.
PLANNER_NAMES: tuple[str, ...] = tuple(PLANNERS)
#: Planners whose yaw rates are a discrete set (``actions_deg``); the others take ``max_rate_deg``.
_DISCRETE: frozenset[str] = frozenset({"dp", "eer"})


def _planner_class(name: str) -> type[Planner]:
    if name not in PLANNERS:
        raise InvalidInputError(f"unknown planner {name!r}; available: {', '.join(PLANNER_NAMES)}")
    return PLANNERS[name]


def make_planner(name: str, problem: GuidanceProblem, **options: Any) -> Planner:
    """Build a planner by name with its constructor's own keyword options.

    Parameters
    ----------
    name : str
        One of :data:`PLANNER_NAMES`.
    problem : GuidanceProblem
        The problem to transcribe.
    **options
        Keyword arguments of that planner's constructor (e.g. ``actions_deg``
        for ``dp``/``eer``, ``max_rate_deg`` for ``goal``/``nlp``).

    Returns
    -------
    Planner
        The planner.

    Raises
    ------
    InvalidInputError
        For an unknown name or an option the planner does not take (the
        message lists the accepted ones).
    """
    cls = _planner_class(name)
    accepted = [p for p in inspect.signature(cls).parameters if p != "problem"]
    unknown = sorted(set(options) - set(accepted))
    if unknown:
        raise InvalidInputError(
            f"planner {name!r} does not take {', '.join(unknown)}; its options are {', '.join(accepted)}"
        )
    return cls(problem, **options)  # type: ignore[call-arg]


def rate_options(name: str, actions_deg: Sequence[float] | None) -> dict[str, Any]:
    """Return the yaw-rate option of a planner from a discrete action set.

    Parameters
    ----------
    name : str
        One of :data:`PLANNER_NAMES`.
    actions_deg : sequence of float or None
        Yaw rates, deg/s.

    Returns
    -------
    dict
        ``{"actions_deg": [...]}`` for ``dp`` and ``eer``, ``{"max_rate_deg":
        max |a|}`` for ``goal`` and ``nlp``, ``{}`` when ``actions_deg`` is None.
    """
    _planner_class(name)
    if actions_deg is None:
        return {}
    if name in _DISCRETE:
        return {"actions_deg": list(actions_deg)}
    return {"max_rate_deg": max(abs(float(a)) for a in actions_deg)}


def build_planner(
    name: str, problem: GuidanceProblem, actions_deg: Sequence[float] | None = None, **options: Any
) -> Planner:
    """Build a planner from one discrete action set (a thin wrapper of :func:`make_planner`).

    Parameters
    ----------
    name : str
        One of :data:`PLANNER_NAMES`.
    problem : GuidanceProblem
        The problem to transcribe.
    actions_deg : sequence of float, optional
        Discrete yaw rates in deg/s, turned into the planner's option by
        :func:`rate_options` (for ``dp``/``eer`` it replaces an
        ``actions_deg`` in ``options``; for ``goal``/``nlp`` an explicit
        ``max_rate_deg`` in ``options`` wins).
    **options
        Further keyword arguments of the planner's constructor.

    Returns
    -------
    Planner
        The planner.
    """
    rate = rate_options(name, actions_deg)
    merged = {**options, **rate} if name in _DISCRETE else {**rate, **options}
    return make_planner(name, problem, **merged)
