"""The :class:`Run` record of a closed loop, and its CF-style netCDF file.

Layout of the dataset (:func:`run_to_dataset`, written by ``magopt run --out run.nc``):

* coordinates ``time`` (s since the start, ``T + 1`` samples) and ``step`` (s, the start
  of each of the ``T`` control steps);
* one variable per quantity, each with a UDUNITS ``units`` string and a ``long_name``:
  ``x``, ``y`` (true position, ``"m"``), ``theta`` (true heading, ``"rad"``), the belief
  means ``x_est``, ``y_est``, ``theta_est``, ``cov_trace`` (``"m2"``), ``entropy``
  (``"1"``: nats), ``error`` (``"m"``), ``z`` (``"nT"``, NaN where no reading was fused),
  ``measured`` (0/1 flag), ``omega`` (``"rad s-1"``), ``plan_time`` (``"s"``) and the text
  variables ``status`` and ``filter_event``;
* global attributes: ``Conventions = "CF-1.8"``, ``title``, ``magopt_version``, ``map``
  (the built-in map name or the map file), ``seed``, ``planner`` and the problem settings,
  the goal, the step length, how the run ended, the scalar figures of
  :meth:`Run.summary` under their own names, filter event counts
  (``filter_events_<name>``), and ``magopt_meta`` (the run's ``meta`` as JSON, so
  :func:`run_from_dataset` restores it exactly).

Examples
--------
>>> import magopt as mo
>>> m = mo.maps.builtin("lab")
>>> prob = mo.GuidanceProblem(m, mo.Unicycle(), goal=(2.0, 2.5), horizon=3)
>>> run = mo.simulate(prob, mo.GoalPlanner(prob), mo.ParticleFilter(m, prob.vehicle, n=100),
...                   start=(-2.0, 0.5, 0.0), steps=5, rng=0, map_name="lab")
>>> ds = run_to_dataset(run)
>>> ds["cov_trace"].attrs["units"], ds.attrs["map"], ds.attrs["seed"]
('m2', 'lab', 0)
>>> back = run_from_dataset(ds)
>>> bool((back.truth == run.truth).all()), back.status == run.status
(True, True)
"""

from __future__ import annotations

import json
import os
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

from magopt.errors import InvalidInputError, RunFileError
from magopt.guidance.planners.base import PlanStatus

if TYPE_CHECKING:
    import xarray

__all__ = ["RUN_VARIABLES", "Run", "load_run", "run_from_dataset", "run_to_dataset", "save_run"]

@dataclass(frozen=True)
class Run:
    """The record of one closed-loop run.

    ``T`` is the number of steps taken; arrays indexed by time have ``T + 1``
    entries (the start included), per-step control arrays have ``T``.

    Parameters
    ----------
    truth : ndarray, shape (T + 1, 3)
        True poses, m and rad.
    estimate : ndarray, shape (T + 1, 3)
        Belief means.
    cov_trace : ndarray, shape (T + 1,)
        Trace of the position covariance of the belief, m^2.
    entropy : ndarray, shape (T + 1,)
        Belief position entropy, nats.
    error : ndarray, shape (T + 1,)
        Position error ``|estimate - truth|``, m.
    omega : ndarray, shape (T,)
        Applied yaw rates, rad/s.
    plan_time : ndarray, shape (T,)
        Wall time of each planning call, s.
    status : tuple of str, length T
        :class:`~magopt.guidance.planners.base.PlanStatus` value of each plan.
    filter_event : tuple of str, length T
        The filter's most significant event in each step: the lower-case name of a
        :class:`~magopt.estimation.filtering.FilterEvent` (``"none"``,
        ``"resampled"``, ``"truncated"``, ``"recovered"``).
    measured : ndarray of bool, shape (T + 1,)
        Whether a magnetometer reading was fused at that time.
    z : ndarray, shape (T + 1,)
        The readings, nT (NaN where none).
    goal : ndarray, shape (2,)
        Goal, m.
    goal_radius : float
        Arrival radius, m.
    reached : bool
        Whether the belief mean came within the goal radius.
    termination : str
        ``"goal"``, ``"steps"`` or ``"left_map"`` (the true vehicle left the map).
    filter_events : mapping of str to int
        Counts of filter events (e.g. resamplings, recoveries from degenerate weights).
    dt : float
        Step length, s.
    meta : mapping
        Planner name and problem settings.
    """

    truth: NDArray[np.float64]
    estimate: NDArray[np.float64]
    cov_trace: NDArray[np.float64]
    entropy: NDArray[np.float64]
    error: NDArray[np.float64]
    omega: NDArray[np.float64]
    plan_time: NDArray[np.float64]
    status: tuple[str, ...]
    filter_event: tuple[str, ...]
    measured: NDArray[np.bool_]
    z: NDArray[np.float64]
    goal: NDArray[np.float64]
    goal_radius: float
    reached: bool
    termination: str
    filter_events: Mapping[str, int] = field(default_factory=dict)
    dt: float = 1.0
    meta: Mapping[str, Any] = field(default_factory=dict)

    @property
    def steps(self) -> int:
        """Number of steps taken ``T``."""
        return int(self.omega.size)

    @property
    def planner_failures(self) -> int:
        """Plans whose status is not a success (fallbacks, infeasible, failed)."""
        return sum(1 for s in self.status if not PlanStatus(s).success)

    def summary(self, window: int | None = None) -> dict[str, Any]:
        """Scalar figures of the run.

        Parameters
        ----------
        window : int, optional
            Average time series over the first ``window + 1`` samples only
            (clipped to the run), so runs of different lengths compare fairly.

        Returns
        -------
        dict
            ``mean_cov_trace`` (m^2), ``rmse`` (m), ``final_goal_distance``
            (true, m), ``reached``, ``steps``, ``mean_plan_time_s``,
            ``entropy_reduction`` (``H[0] - H[end]``, nats: positive means the
            belief gained information), ``filter_events`` (number of
            degenerate-weight events the filter recovered from),
            ``planner_failures``, ``path_length`` (m), ``control_effort``
            (``sum |omega| dt``, rad), ``termination``, ``readings``
            (magnetometer readings fused over the whole run, start included)
            and ``duration_s`` (mission time ``steps * dt``, s; both whatever
            ``window`` says).
        """
        n = self.cov_trace.size if window is None else min(int(window) + 1, self.cov_trace.size)
        if n < 1:
            raise InvalidInputError(f"window must be >= 0, got {window!r}")
        err = self.error[:n]
        ent = self.entropy[:n]
        return {
            "mean_cov_trace": float(np.mean(self.cov_trace[:n])),
            "rmse": float(np.sqrt(np.mean(err * err))),
            "final_goal_distance": float(np.hypot(*(self.truth[-1, :2] - self.goal))),
            "reached": bool(self.reached),
            "steps": self.steps,
            "mean_plan_time_s": float(np.mean(self.plan_time)) if self.plan_time.size else 0.0,
            "entropy_reduction": float(ent[0] - ent[-1]),
            "filter_events": int(self.filter_events.get("degenerate", 0)),
            "planner_failures": self.planner_failures,
            "path_length": float(np.sum(np.hypot(*np.diff(self.truth[:, :2], axis=0).T))),
            "control_effort": float(np.sum(np.abs(self.omega)) * self.dt),
            "termination": self.termination,
            "readings": int(np.count_nonzero(self.measured)),
            "duration_s": float(self.steps * self.dt),
        }

    def to_xarray(self) -> xarray.Dataset:
        """Return the run as a CF-style ``xarray.Dataset``, netCDF-ready (layout: :mod:`magopt.sim.run`).

        Returns
        -------
        xarray.Dataset
            Dims ``time`` (T + 1) and ``step`` (T); one variable per quantity with UDUNITS
            ``units`` and a ``long_name``; map, seed, package version, settings and the
            scalar figures of :meth:`summary` in ``attrs``.
        """
        return run_to_dataset(self)

    @classmethod
    def from_xarray(cls, ds: xarray.Dataset) -> Run:
        """Rebuild a run from :meth:`to_xarray`'s dataset (or a run file opened with xarray).

        Parameters
        ----------
        ds : xarray.Dataset
            A run dataset.

        Returns
        -------
        Run
            The record.
        """
        return run_from_dataset(ds)

    def save(self, path: str | os.PathLike[str]) -> Path:
        """Write the run as a netCDF run file (atomically), readable by :func:`magopt.load_run`.

        Parameters
        ----------
        path : str or PathLike
            Output file, ``.nc``.

        Returns
        -------
        Path
            ``path``.
        """
        return save_run(self, path)


#: Variable name -> (dimension, UDUNITS units or None, long_name) of a run file.
RUN_VARIABLES: dict[str, tuple[str, str | None, str]] = {
    "x": ("time", "m", "true east position"),
    "y": ("time", "m", "true north position"),
    "theta": ("time", "rad", "true heading, counter-clockwise from east"),
    "x_est": ("time", "m", "east position of the belief mean"),
    "y_est": ("time", "m", "north position of the belief mean"),
    "theta_est": ("time", "rad", "heading of the belief mean"),
    "cov_trace": ("time", "m2", "trace of the belief's position covariance"),
    "entropy": ("time", "1", "differential entropy of the belief's position (nats)"),
    "error": ("time", "m", "distance between the belief mean and the true position"),
    "z": ("time", "nT", "magnetometer reading fused by the filter"),
    "measured": ("time", None, "whether a magnetometer reading was fused"),
    "omega": ("step", "rad s-1", "applied yaw rate"),
    "plan_time": ("step", "s", "wall time of the planning call"),
    "status": ("step", None, "status of the plan (magopt PlanStatus)"),
    "filter_event": ("step", None, "most significant filter event of the step (magopt FilterEvent)"),
}
_SUMMARY_SKIP = ("termination", "reached")


def _attr(value: Any) -> Any:
    """Return a netCDF-storable attribute value (bools as 0/1 ints, numpy scalars as Python)."""
    if isinstance(value, (bool, np.bool_)):
        return int(value)
    if isinstance(value, np.generic):
        return value.item()
    return value


def _package_version() -> str:
    """Return the installed magopt version (``"unknown"`` when run from an uninstalled tree)."""
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version("magopt")
    except PackageNotFoundError:  # pragma: no cover - an uninstalled source tree
        return "unknown"


def run_to_dataset(run: Run) -> xarray.Dataset:
    """Return a run as a CF-style ``xarray.Dataset`` (the layout of the module notes).

    Parameters
    ----------
    run : Run
        The record of :func:`magopt.sim.closed_loop.simulate`.

    Returns
    -------
    xarray.Dataset
        Dims ``time`` (T + 1) and ``step`` (T); units and long names per variable;
        map, seed, package version and summary figures in the global attributes.
    """
    import xarray as xr

    __version__ = _package_version()
    data: dict[str, Any] = {
        "x": run.truth[:, 0], "y": run.truth[:, 1], "theta": run.truth[:, 2],
        "x_est": run.estimate[:, 0], "y_est": run.estimate[:, 1], "theta_est": run.estimate[:, 2],
        "cov_trace": run.cov_trace, "entropy": run.entropy, "error": run.error, "z": run.z,
        "measured": run.measured.astype(np.int8), "omega": run.omega, "plan_time": run.plan_time,
        "status": np.asarray(run.status, dtype=str), "filter_event": np.asarray(run.filter_event, dtype=str),
    }
    variables: dict[str, Any] = {}
    for name, (dim, units, long_name) in RUN_VARIABLES.items():
        attrs: dict[str, Any] = {"long_name": long_name}
        if units is not None:
            attrs["units"] = units
        if name == "measured":
            attrs.update(flag_values=np.array([0, 1], dtype=np.int8), flag_meanings="no_reading reading")
        variables[name] = ((dim,), np.asarray(data[name]), attrs)
    meta = {str(k): _attr(v) for k, v in run.meta.items()}
    attrs = {
        "Conventions": "CF-1.8",
        "title": f"magopt closed-loop run ({meta['planner'] if 'planner' in meta else 'planner unknown'})",
        "source": f"magopt {__version__}",
        "magopt_version": __version__,
        "map": str(meta["map"]) if "map" in meta else "unknown",
        "seed": meta["seed"] if "seed" in meta else "unknown",
    }
    attrs.update({k: v for k, v in meta.items() if isinstance(v, (str, int, float)) and k not in attrs})
    attrs.update({k: _attr(v) for k, v in run.summary().items() if k not in _SUMMARY_SKIP})
    attrs.update({f"filter_events_{k}": int(v) for k, v in run.filter_events.items()})
    attrs.update({
        "goal_x": float(run.goal[0]), "goal_y": float(run.goal[1]), "goal_radius": float(run.goal_radius),
        "dt": float(run.dt), "reached": int(bool(run.reached)), "termination": str(run.termination),
        "magopt_meta": json.dumps(meta, default=str),
    })
    t = np.arange(run.truth.shape[0]) * run.dt
    ts = np.arange(run.steps) * run.dt
    return xr.Dataset(
        variables,
        coords={
            "time": ("time", t, {"units": "s", "long_name": "time since the start of the run", "axis": "T"}),
            "step": ("step", ts, {"units": "s", "long_name": "start time of the control step"}),
        },
        attrs=attrs,
    )


def run_from_dataset(ds: xarray.Dataset) -> Run:
    """Rebuild a :class:`Run` from the dataset of :func:`run_to_dataset` (or a file read back).

    Parameters
    ----------
    ds : xarray.Dataset
        A run dataset.

    Returns
    -------
    Run
        The record, equal to the one written (arrays, statuses, goal, events, meta).

    Raises
    ------
    RunFileError
        When a variable or attribute of the layout is missing.
    """
    missing = [n for n in RUN_VARIABLES if n not in ds.variables]
    missing += [a for a in ("goal_x", "goal_y", "goal_radius", "dt", "reached", "termination") if a not in ds.attrs]
    if missing:
        raise RunFileError(f"not a magopt run file: missing {', '.join(missing)} (see magopt.sim.run)")

    def arr(name: str) -> np.ndarray:
        return np.asarray(ds[name].values, dtype=float)

    a = ds.attrs
    meta: dict[str, Any] = json.loads(a["magopt_meta"]) if "magopt_meta" in a else {}
    events = {k[len("filter_events_"):]: int(v) for k, v in a.items() if k.startswith("filter_events_")}
    return Run(
        truth=np.column_stack([arr("x"), arr("y"), arr("theta")]),
        estimate=np.column_stack([arr("x_est"), arr("y_est"), arr("theta_est")]),
        cov_trace=arr("cov_trace"), entropy=arr("entropy"), error=arr("error"),
        omega=arr("omega"), plan_time=arr("plan_time"),
        status=tuple(str(s) for s in ds["status"].values),
        filter_event=tuple(str(s) for s in ds["filter_event"].values),
        measured=np.asarray(ds["measured"].values).astype(bool), z=arr("z"),
        goal=np.array([float(a["goal_x"]), float(a["goal_y"])]), goal_radius=float(a["goal_radius"]),
        reached=bool(int(a["reached"])), termination=str(a["termination"]), filter_events=events,
        dt=float(a["dt"]), meta=meta,
    )


def save_run(run: Run, path: str | os.PathLike[str]) -> Path:
    """Write a run as netCDF (atomically: a failed write leaves no partial file).

    Parameters
    ----------
    run : Run
        The record.
    path : str or PathLike
        Output file, ``.nc``.

    Returns
    -------
    Path
        ``path``.
    """
    from magopt._atomic import atomic_path

    p = Path(path)
    if p.suffix.lower() != ".nc":
        raise InvalidInputError(f"a run file must end in .nc, got {str(p)!r}")
    ds = run_to_dataset(run)
    with atomic_path(p) as tmp:
        ds.to_netcdf(tmp)
    return p


def load_run(path: str | os.PathLike[str]) -> Run:
    """Read a run file written by :func:`save_run` or ``magopt run --out run.nc``.

    Parameters
    ----------
    path : str or PathLike
        The netCDF file.

    Returns
    -------
    Run
        The record.

    Raises
    ------
    RunFileError
        When the file does not exist, cannot be read or is not a run file.
    """
    import xarray as xr

    p = Path(path)
    if not p.is_file():
        raise RunFileError(f"run file {str(p)!r} does not exist")
    try:
        with xr.open_dataset(p) as ds:
            return run_from_dataset(ds.load())
    except RunFileError:
        raise
    except (ValueError, OSError) as exc:
        raise RunFileError(f"cannot read run file {str(p)!r}: {exc}") from exc
