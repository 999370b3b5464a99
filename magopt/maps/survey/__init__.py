r"""Building a :class:`~magopt.maps.grid.MagneticMap` (and its heading model) from scattered survey readings.

A survey is a set of scalar-magnetometer readings ``value`` (nT) taken at
positions ``(x, y)`` (m), each optionally tagged with the vehicle heading
``theta`` (rad, counter-clockwise from east: the vehicle's convention). The
readings are explained by three fields on a regular grid,

.. math::

    v_i = m(x_i, y_i) + a(x_i, y_i) \cos\theta_i + b(x_i, y_i) \sin\theta_i + \varepsilon_i,

where ``m`` is the heading-free anomaly and ``a``, ``b`` the sinusoidal
heading model of the paper (the vehicle's own field seen by the sensor), each
interpolated from its node values (Keys cubic convolution, or bilinear).
Readings without a heading constrain ``m`` only.

The node values are the minimiser of one sparse convex problem (built from
``scipy.sparse`` interpolation and difference matrices, solved by
:func:`~magopt.maps.survey.huber.huber_fit`, or by cvxpy on request)::

    J(m, a, b) = 1/N sum_i rho(r_i / s)
                 + sum_f lambda_f / K ||D f / s||^2 + tiny ridge,

with ``r_i`` the residual of reading ``i``, ``s`` a robust noise scale (nT),
``rho`` the Huber loss (or the square, ``loss="lsq"``), ``K`` the number of grid
nodes, ``D`` the stacked second differences of node values ``[d_xx; d_yy;
sqrt(2) d_xy]`` (thin-plate energy) and ``lambda_f`` the smoothing weight of
field ``f`` (:class:`Smoothing`).

**Why the weights mean the same on every survey.** The second differences
are differences of *node values* (nT), i.e. curvature times cell size
squared, so the penalty does not change with the cell size in metres; both
terms are divided by the noise scale, so it does not change with the field's
units or noise level; the data term is a mean per reading and the penalty a
mean per node, so it does not change with the number of readings. A weight
``lambda`` therefore sets the same spectral trade-off *in cells* on a 25 cm
lab floor and on a 500 m airborne grid. For least squares and data at the
nodes, a plane wave of wavelength ``L`` cells is kept with gain
``1 / (1 + 16 lambda sin(pi / L)^4)``: ``lambda = 1`` halves features of
6 cells, ``lambda = 1e-2`` of 2.6 cells, and below ``1 / 16`` nothing
resolvable is halved. With the Huber loss the data's pull on a node is
capped (at twice the threshold per reading), so where a sharp feature would
need a larger pull than that, the penalty wins and flattens it: keep the
weight of ``m`` small on sharp maps (the default ``1e-4``) or let
``smoothing="cv"`` choose. Nodes without data take the minimum-curvature
continuation of their neighbours (Briggs, Geophysics 39, 1974) and are
masked (below).

Steps of :func:`build_map`:

1. a pilot least-squares fit (sparse direct solve), followed for the Huber
   loss by one iteratively-reweighted step, gives the robust noise scale
   ``s = 1.4826 MAD(r) / sqrt(1 - p/N)`` (``p`` the effective number of
   fitted parameters, a Hutchinson trace estimate);
2. the Huber threshold defaults to ``1.345 s`` (95 % Gaussian efficiency);
3. optionally, ``smoothing="cv"`` picks the weights by k-fold
   cross-validation over readings grouped by position;
4. the final fit on all readings: preconditioned nonlinear conjugate
   gradients on the sparse reweighted normal equations
   (:mod:`~magopt.maps.survey.huber`, ``solver="SCIPY"``, the default; the
   cvxpy solvers OSQP, Clarabel and SCS reach the same minimum, slower on
   large surveys); if the noise scale of its residuals differs from the
   pilot's by more than 25 %, the threshold is updated and the fit repeated
   once;
5. diagnostics: residuals, readings flagged as outliers (in Huber's linear
   zone and beyond ``3 s``), per-node standard errors (sandwich covariance,
   estimated by probing), and a node mask: nodes with no reading within
   ``mask_radius`` are outside the resulting map.

The package is split by step: :mod:`~magopt.maps.survey.readings` (the
:class:`Survey` data, CSV, the synthetic survey generator),
:mod:`~magopt.maps.survey.operators` (node grid, interpolation and difference
matrices), :mod:`~magopt.maps.survey.solve` (noise scale, pilot and cvxpy
solves, standard errors), :mod:`~magopt.maps.survey.huber` (the final fit
without cvxpy), :mod:`~magopt.maps.survey.error` (the cross-validated
smoothing bias), :mod:`~magopt.maps.survey.build` (:func:`build_map`,
cross-validation, masking), :mod:`~magopt.maps.survey.fit` (options and
result) and :mod:`~magopt.maps.survey.compare` (map comparison); see
``docs/architecture.md``.

Examples
--------
>>> import numpy as np
>>> import magopt as mo
>>> from magopt.maps.survey import Survey, build_map, synthetic_survey
>>> x = np.linspace(0.0, 3.0, 13); y = np.linspace(0.0, 2.0, 9)
>>> X, Y = np.meshgrid(x, y)
>>> truth = mo.MagneticMap.from_grid(x, y, 40.0 * np.sin(X) * np.cos(Y))
>>> s = synthetic_survey(truth, sigma=0.5, headings_deg=None, rng=1)
>>> fit = build_map(s, cell=0.25, stderr=False)
>>> fit.map.shape
(9, 13)
>>> bool(np.sqrt(np.mean((fit.map.values - truth.values) ** 2)) < 1.0)
True
"""

from __future__ import annotations

from magopt.maps.survey.build import build_map
from magopt.maps.survey.compare import MapComparison, compare
from magopt.maps.survey.fit import CVScore, HoldoutError, Smoothing, SurveyFit
from magopt.maps.survey.readings import Survey, SyntheticSurvey, synthetic_survey
from magopt.maps.survey.synthetic import corridor_log, indoor_field

# tuning constants and type aliases of the steps, reachable as before (``survey.MIN_READINGS``, ...)
from magopt.maps.survey.build import DEFAULT_CV_GRID as DEFAULT_CV_GRID  # isort: skip
from magopt.maps.survey.build import OUTLIER_K as OUTLIER_K  # isort: skip
from magopt.maps.survey.build import REFIT_TOL as REFIT_TOL  # isort: skip
from magopt.maps.survey.build import Loss as Loss  # isort: skip
from magopt.maps.survey.operators import MAX_NODES as MAX_NODES  # isort: skip
from magopt.maps.survey.operators import MIN_READINGS as MIN_READINGS  # isort: skip
from magopt.maps.survey.operators import RIDGE as RIDGE  # isort: skip
from magopt.maps.survey.operators import Interpolation as Interpolation  # isort: skip
from magopt.maps.survey.solve import HUBER_K as HUBER_K  # isort: skip
from magopt.maps.survey.solve import MAD_TO_SIGMA as MAD_TO_SIGMA  # isort: skip
from magopt.maps.survey.solve import PILOT_READINGS as PILOT_READINGS  # isort: skip
from magopt.maps.survey.solve import PROBE_STRIDE as PROBE_STRIDE  # isort: skip
from magopt.maps.survey.solve import SIGMA_FLOOR as SIGMA_FLOOR  # isort: skip
from magopt.maps.survey.solve import TRACE_PROBES as TRACE_PROBES  # isort: skip

__all__ = [
    "CVScore",
    "HoldoutError",
    "MapComparison",
    "Smoothing",
    "Survey",
    "SurveyFit",
    "SyntheticSurvey",
    "build_map",
    "compare",
    "corridor_log",
    "indoor_field",
    "synthetic_survey",
]
