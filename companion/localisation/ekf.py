r"""Map-based EKF: the autopilot's drifting odometry corrected by six rangers against the known map.

State and frames
----------------
The filter estimates :math:`\mathbf{x} = (x, y, \psi)` in the world frame (ENU, metres; yaw
counter-clockwise from +x, radians) with covariance :math:`P` (3, 3). The altitude z is not part of
the state: it comes from the down ranger directly (the paper takes the downward laser as exact),
see :meth:`RangerEkf.update_rangers`. The inputs are what PX4 streams over MAVLink:
LOCAL_POSITION_NED (odometry position in the autopilot's local NED frame, drifting) and ATTITUDE
(roll, pitch and the odometry's drifting yaw, NED: clockwise from north), and one DISTANCE_SENSOR
per ranger.

Predict (odometry increments)
-----------------------------
Between two odometry samples k-1, k the increment is taken in the odometry frame and expressed in
the odometry's own body-yaw frame (forward f, right r), with the mid-interval odometry yaw
:math:`\bar\psi_o = \psi_{o,k-1} + \Delta\psi_o / 2` (NED)::

    [dn, de]   = [n_k - n_{k-1}, e_k - e_{k-1}]
    f          =  cos(psi_o) dn + sin(psi_o) de
    r          = -sin(psi_o) dn + cos(psi_o) de
    dpsi_o     = wrap(psi_{o,k} - psi_{o,k-1})          (NED, clockwise)

Because a rigid rotation of the odometry frame changes the increment and the odometry yaw alike,
(f, r) is the true body increment: the drift of the odometry's yaw does not enter. The increment is
applied in the world with the *estimated* yaw (mid-interval, :math:`\bar\psi = \psi - d\psi_o / 2`)::

    x' = x + f cos(psi_bar) + r sin(psi_bar)
    y' = y + f sin(psi_bar) - r cos(psi_bar)
    psi' = psi - dpsi_o                                  (ENU yaw is counter-clockwise)

    F = d x' / d x = [[1, 0, -(y' - y)],
                      [0, 1,  (x' - x)],
                      [0, 0,  1       ]]

    P' = F P F^T + Q,   Q = diag(s_p^2, s_p^2, s_psi^2) * dt   (in the air; Q = 0 on the ground)

with :math:`s_p` = 0.2 m/sqrt(s) and :math:`s_\psi` = 5 deg/sqrt(s) by default (the paper's in-flight
noise, read as the odometry's random walk per second of flight).

Drift-rate states (``drift_tau_s`` > 0, default 0.5 s)
------------------------------------------------------
The state carries three more entries, the odometry's drift rates :math:`b = (b_x, b_y, b_\psi)`
(world frame, m/s and rad/s: the odometry increment is the true one plus b dt), modelled as
Gauss-Markov processes with correlation time tau and stationary variance
:math:`\sigma_b^2 = s^2 / (2\tau)` (so that the long-run diffusion stays :math:`s^2`; tau = 0.5 s
and sigma_b = 0.2 m/s for a rate redrawn every second)::

    x' = x + dx - g b_x,   y' = y + dy - g b_y,   psi' = psi - dpsi_o - g b_psi,   b' = phi b
    phi = exp(-dt / tau),  g = tau (1 - phi)

with the exact integrated-OU process noise of :func:`_markov_blocks` (correlated position / rate
noise: over 0.1 s the position variance grows by about sigma_b^2 dt^2, not s^2 dt). The rangers see
the rates through the cross-covariance. On the ground b = 0 with its N(0, sigma_b^2) prior. A
relocalisation (below) replaces the pose and its covariance but keeps the rates and their variance (their
correlation with the replaced pose is dropped): the odometry's drift rate does not change because the
pose estimate jumped. A white floor ``drift_white_frac`` = 0.3 of the diffusion is added on x, y, yaw
(the exponential correlation is only an approximation of the autopilot's drift).

Measured (benchmarks.bench_ekf, 20 seeds x 300 s, scenario one / two; position RMSE, yaw RMSE, in
2-sigma, runs above 1 m, max error): random walk (tau = 0) 0.135 / 0.186 m, 3.12 / 4.42 deg, 98.5 / 96.9 %,
4 / 10 runs, 1.59 / 2.20 m; tau = 0.5 s without the white floor 0.134 / 0.276 m, 2.99 / 4.00 deg,
95.8 / 92.7 %, 6 / 5 runs, 2.22 / 7.11 m (over-confident between rate changes: a door's edge fed
the rates, 10 deg/s of yaw rate, and scenario two ran away by 7 m); tau = 0.5 s with the floor 0.3 (default)
0.139 / 0.169 m, 3.05 / 3.37 deg, 97.7 / 96.2 %, 4 / 7 runs, 2.05 / 1.48 m. tau = 0.5 s (no floor) with
the soft max-range update widened to ``max_range_sigma_m`` = 1 m: 0.208 / 0.171 m, 3.74 / 3.37 deg,
94.7 / 92.7 %, 3 / 10 runs, 5.15 / 1.55 m (worse). A reset of the rates whenever one leaves +-3 sigma_b
changed nothing measurable (the 7 m run had 2 sigma_b). With the default model, each measured worse: floor
0.5 0.247 / 0.523 m, 3.03 / 10.66 deg, 1 / 7 runs, 4.88 / 9.39 m (one run lost its yaw by 74 deg);
``range_sigma_m`` = 0.02 m 0.216 / 0.171 m, 4.12 / 3.34 deg, 6 / 6 runs, 5.63 / 2.26 m; the relocaliser's
window chained with the estimated rates (set k at age tau_k moved by b tau_k) 0.290 / 0.318 m, 3.41 / 8.12
deg, 6 / 6 runs, 6.67 / 10.22 m (a wrong rate now corrupts the window as well); ``reloc_span_yaw_deg`` up
to 40 deg 0.156 / 0.167 m, 3.46 / 3.18 deg, 6 / 6 runs, 3.06 / 1.43 m. An earlier session (40 seeds x 300 s, an
older filter and benchmark, the rates reset at every relocalisation): random walk 0.32 / 0.77 m,
95.6 / 91.4 %; tau = 0.5 s 0.38 / 0.69 m, 92.3 / 88.3 %; tau = 0.25 s 0.53 / 0.67 m. ``_OdometryEKF``
holds x, P and runs ``predict`` and ``update`` with the equations and the arithmetic of filterpy's
``ExtendedKalmanFilter``, which this filter used until its ``kalman`` package was found to load ``scipy.stats``:
45 MB of resident memory in every companion for two methods (the replacement gave bit-identical results, and a
test checks it against the information form of the update).

Update (rangers against the map)
--------------------------------
For each horizontal ranger i the expected range is ray cast in the known map from the estimated
pose, the beam direction being the body direction rotated by roll, pitch (ATTITUDE) and the
*estimated* yaw: :math:`h_i(\mathbf{x}) = \mathrm{raycast}(p(\mathbf{x}), R(\phi, \theta, \psi)\,
d_i)`. The Jacobian is a numerical central difference over (x, y, yaw), taken along the columns
L_c of the Cholesky factor of P (floored at ``jac_step_m`` / ``jac_step_yaw_deg``) with the step
gamma = sqrt(3) standard deviations -- the divided-difference (central-difference Kalman filter)
linearisation, so that a corner or an edge *inside the uncertainty* shows up in the slope and in the
second-order term instead of only the tangent at the mean. The 7 rays per ranger (nominal and 6
perturbed) of all rangers go into one ``KnownMap.raycast_batch`` call::

    s_c = (h(x0 + gamma L_c) - h(x0 - gamma L_c)) / (2 gamma),   H_i = s L^-1
    q_c = sqrt(gamma^2 - 1) / (2 gamma^2) (h(+) + h(-) - 2 h(x0)),   nonlinearity variance = sum_c q_c^2

All rangers are linearised once at the prior :math:`\mathbf{x}_0` and fused one after the other
(sequential scalar updates, equal to the joint update for independent noise), each with the
linearised prediction :math:`h_i(\mathbf{x}_0) + H_i(\mathbf{x} - \mathbf{x}_0)`::

    y_i = z_i - h_i                       innovation
    R_i = sigma_r^2 + sum_c q_c^2         noise + second-order (nonlinearity) term
    S_i = H_i P H_i^T + R_i               innovation variance
    d2  = y_i^2 / S_i                     squared Mahalanobis distance
    K   = P H_i^T / S_i                   gain
    x   = x + K y_i
    P   = (I - K H_i) P (I - K H_i)^T + K R_i K^T   (Joseph form)

Rules for each reading (the ``status`` of its :class:`RangerInnovation`):

* ``gated``: d2 > ``gate_sigma``^2 (default 3 sigma). A beam shortened by what the map does not
  hold (a peer UAV, clutter, a person) or one that hits a different surface than predicted is
  rejected.
* ``edge``: the nonlinearity standard deviation over the stencil exceeds ``edge_tol_m`` (the beam
  sweeps across edges / corners within the uncertainty): the linearisation would be meaningless,
  so the reading is skipped. Smaller nonlinearity is added to R (second-order term).
* ``grazing``: the beam meets the surface more obliquely than ``max_incidence_deg`` (for a plane
  |dh/d(x, y)| = 1 / cos(incidence)); there the range is so nonlinear in yaw that a few degrees of
  yaw error break the linearisation, so the reading is skipped.
* max range (the ranger reads >= ``max_range_m``: "nothing within range"): when the prediction is
  also >= max range there is no information (``max_no_info``); when the map predicts a shorter
  range the reading is a one-sided constraint "range >= max", fused as a soft update towards
  ``max_range_m`` with the wide ``max_range_sigma_m`` (``max_soft``) and the same gate, which lets
  near misses at the end of the range pull the estimate gently and rejects the rest.
* ``unmodelled``: a return although the map predicts nothing within range (a peer, clutter, or a
  large estimate error): the linearised model has no slope there, so the reading is skipped.
* ``altitude``: the down ranger sets z (below); ``not_used``: the up ranger (logged only).

Relocaliser and lock-out recovery
---------------------------------
Root cause of the divergences measured before it: after a stretch of open space (no structure within
the 4 m range) the estimate is tenths of a metre and several degrees off; the stencil straddles edges
(``edge``), the gate rejects the true readings or a pillar reading is associated with the wrong face,
and the filter locks onto a wrong pose. Two remedies (:meth:`RangerEkf.relocalise`):

* while the position sigma exceeds ``reloc_sigma_m`` (or yaw ``reloc_yaw_sigma_deg``), or after a set
  with ``reloc_bad_readings`` rejected readings, a bounded coarse-to-fine grid search of (x, y, yaw)
  scores the last ``reloc_window`` ranger sets (chained by odometry) against the map with a robust
  truncated-quadratic score plus the prior, the odometry yaw's drift rate over the window profiled out
  in the fine stage; a unique, clearly better hypothesis replaces the estimate;
* lock-out: ``lockout_sets`` consecutive sets with rejected readings multiply P by ``lockout_inflate``.

The relocaliser replaces the estimate often (about 0.7 times per second of flight in the benchmark);
most jumps help, a few percent are wrong. Guards against the wrong ones: a large jump (beyond
``reloc_confirm_mahal`` under P) must be found again by the next search (a look-alike rarely persists),
and the scan score's residual scale ``reloc_robust_m`` is 0.1 m, not the rangers' 1 cm, so that the
prior keeps a say (the chained window is itself uncertain by 0.1-0.3 m: 0.2 m/sqrt(s) and 5 deg/sqrt(s)
of odometry drift over its 1 s).

Altitude
--------
z = z_prior + (r_down - h_down(x)) cos(roll) cos(pitch), where h_down is the range ray cast down
from the prior estimate: over the floor this is z = r_down cos(roll) cos(pitch), over furniture
the map's surface height is added. A jump larger than ``alt_jump_m`` (a surface the estimate does
not place under the UAV, e.g. at a table's edge) is held off until it persists for
``alt_jump_persist`` readings. When the prior point (x, y, z_prior) is not free in the map (a wrong x, y
puts it inside furniture, or z_prior is above the ceiling), h_down means nothing and z restarts from the
column's highest surface s (floor or furniture top, cast down from just under the ceiling; the floor inside a
pillar): z = s + r_down cos(roll) cos(pitch). Without that, h_down = 0 made z climb by r_down every reading.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Literal, Protocol, runtime_checkable

import numpy as np

from companion.localisation.rangers import RANGER_DIRS_FRD, RANGER_GEOMETRY

__all__ = [
    "EkfConfig",
    "Localiser",
    "RangerEkf",
    "RangerInnovation",
    "RangerStatus",
    "RangerUpdate",
    "beam_dirs_enu",
    "wrap_pi",
]

RangerStatus = Literal[
    "used", "gated", "edge", "grazing", "max_no_info", "max_soft", "unmodelled", "altitude", "not_used"
]

_HORIZONTAL = np.array([g.horizontal for g in RANGER_GEOMETRY])
_H_IDX = np.flatnonzero(_HORIZONTAL)
_UP = next(i for i, g in enumerate(RANGER_GEOMETRY) if g.name == "up")
_DOWN = next(i for i, g in enumerate(RANGER_GEOMETRY) if g.name == "down")
_N_STENCIL = 7  # nominal, +-x, +-y, +-yaw
_GAMMA = math.sqrt(3.0)  # central-difference step in standard deviations (optimal for Gaussians)
_Q_SCALE = math.sqrt(_GAMMA**2 - 1.0) / (2.0 * _GAMMA**2)


def wrap_pi(angle_rad: float) -> float:
    """Wrap an angle to [-pi, pi), radians."""
    return (angle_rad + math.pi) % (2.0 * math.pi) - math.pi


@dataclass(frozen=True)
class EkfConfig:
    r"""Tuning of :class:`RangerEkf` (paper defaults where the paper gives one).

    Attributes
    ----------
    drift_sigma_m_per_sqrt_s : float
        Odometry x, y drift in flight, m/sqrt(s) (paper: 0.2 m per 1 s manoeuvre): the long-run
        diffusion of the position error, :math:`\mathrm{Var}\,e(T) \to s_p^2 T`.
    drift_yaw_sigma_deg_per_sqrt_s : float
        Odometry yaw drift in flight, deg/sqrt(s) (paper: 5 deg per manoeuvre), likewise.
    drift_tau_s : float
        Correlation time of the drift *rate* (Gauss-Markov state of the filter), s. The rate's
        stationary standard deviation is :math:`s_p / \sqrt{2\tau}` (m/s), so that the diffusion
        stays :math:`s_p^2`; 0.5 s (default) matches a rate redrawn every second (0.2 m/s). 0 is
        the white random walk :math:`Q = s_p^2\,dt` with the rate states unused (measured worse in
        closed loop, see the module docstring).
    drift_white_frac : float
        White-noise floor on x, y, yaw as a fraction of the diffusion (model mismatch of the
        Gauss-Markov approximation), :math:`Q_{white} = f\,s_p^2\,dt`.
    ground_sigma_m_per_sqrt_s, ground_yaw_sigma_deg_per_sqrt_s : float
        The same on the ground (default 0: odometry does not drift standing still).
    initial_sigma_m : float
        Initial x, y standard deviation, m (paper: 0.5).
    initial_yaw_sigma_deg : float
        Initial yaw standard deviation, deg.
    range_sigma_m : float
        Ranger noise standard deviation used in R, m (sensor noise plus model error).
    max_range_m : float
        Ranger maximum range, m: a reading at or beyond it means "nothing within range".
    max_range_sigma_m : float
        Standard deviation of the soft "range >= max" update, m.
    gate_sigma : float
        Mahalanobis gate, in standard deviations (1-dof).
    jac_step_m, jac_step_yaw_deg : float
        Floor of the central-difference steps (added to P before its Cholesky factor is taken).
    edge_tol_m : float
        Largest nonlinearity standard deviation of the range over the stencil for a usable reading, m.
    max_incidence_deg : float
        Beams meeting a surface more obliquely than this are skipped: |dh/d(x, y)| = 1 / cos(incidence)
        for a plane, and near grazing the range is too nonlinear in the pose for a linearisation.
    second_order : bool
        Add the second-order (Hessian) term of the range to the innovation variance.
    alt_jump_m : float
        Largest accepted altitude change from one down reading to the next, m.
    alt_jump_persist : int
        A larger change is accepted once it persists for this many consecutive readings.
    reloc : bool
        Enable the scan-window relocaliser (see :meth:`RangerEkf.relocalise`).
    reloc_window : int
        Ranger sets in the relocaliser's window (the latest one included), chained by odometry.
    reloc_sigma_m, reloc_yaw_sigma_deg : float
        The relocaliser runs while the largest x, y standard deviation or the yaw standard deviation
        exceeds these, or after a set with ``reloc_bad_readings`` gated / unexplained readings.
    reloc_every : int
        Run it at most every this many ranger sets.
    reloc_bad_readings : int
        Gated, edge or unmodelled horizontal readings in one set that also trigger a search.
    reloc_span_sigma : float
        Half-width of the search box in standard deviations of P (clipped to ``reloc_span_m`` /
        ``reloc_span_yaw_deg``).
    reloc_span_m, reloc_span_yaw_deg : tuple of float, length 2
        Smallest and largest half-width of the search box, m / deg.
    reloc_robust_m, reloc_cap_m : float
        Residual scale and truncation of the robust (truncated quadratic) scan score, m. The scale is
        0.1 m, not the rangers' noise: the window's residuals are dominated by the odometry chaining and
        are correlated between beams, so a 5 cm scale made the window overrule the prior -- runaway
        chains of 15-20 deg relocalisations (measured, 40 seeds x 300 s: max error 5.7 m in scenario
        one, 10.7 m in two with 0.05 m; 2.8 / 3.7 m with 0.1 m).
    reloc_margin : float
        The best hypothesis replaces the estimate only if its score is lower than the estimate's by
        this much (units of chi-square).
    reloc_cov_scale : float
        Factor on the relocalised covariance (the window's odometry chaining drifts too).
    reloc_chain_frac : float
        Residual variance of set k of the window grows by this fraction of the odometry's drift over its
        age tau_k, :math:`s^2 + f\,\tau_k (s_p^2 + r^2 s_\psi^2)` (r the reading). Default 0: measured
        (10 seeds x 150 s) far worse at 1 -- the down-weighted window no longer re-localises decisively.
    reloc_rate_steps, reloc_rate_sigmas : int, float
        The fine search profiles out the odometry yaw's drift rate over the window: ``reloc_rate_steps``
        rates evenly over +-``reloc_rate_sigmas`` :math:`s_\psi` (per second), each with its prior
        (b / s_psi)^2; 1 (default) = no rate (the window chained by the raw odometry yaw). Measured with
        3 steps (20 seeds x 300 s): no clear gain within the seed-to-seed spread and 1.5-2x the search cost.
    reloc_confirm_mahal, reloc_confirm_s, reloc_confirm_tol : float, float, tuple of float
        Two-search confirmation of large jumps (see :meth:`RangerEkf._confirmed`): a jump longer than
        ``reloc_confirm_mahal`` (Mahalanobis, under P) is only taken when the next search within
        ``reloc_confirm_s`` seconds finds it again, to within two fine steps or ``reloc_confirm_tol``
        (m, deg). Measured (10 seeds x 150 s, both scenarios): jumps longer than 0.3 m that made the error
        worse by more than 0.2 m fell from 71 to 28 (those making it better: from 188 to 150).
    lockout_sets, lockout_inflate, lockout_max_sigma_m : int, float, float
        Lock-out recovery: after ``lockout_sets`` consecutive sets with ``reloc_bad_readings`` rejected
        readings, P (x, y, yaw) is multiplied by ``lockout_inflate`` (while the position standard
        deviation is below ``lockout_max_sigma_m``), which widens the gate and the relocaliser's box.
    """

    drift_sigma_m_per_sqrt_s: float = 0.2
    drift_yaw_sigma_deg_per_sqrt_s: float = 5.0
    drift_tau_s: float = 0.5
    drift_white_frac: float = 0.3
    ground_sigma_m_per_sqrt_s: float = 0.0
    ground_yaw_sigma_deg_per_sqrt_s: float = 0.0
    initial_sigma_m: float = 0.5
    initial_yaw_sigma_deg: float = 3.0
    range_sigma_m: float = 0.03
    max_range_m: float = 4.0
    max_range_sigma_m: float = 0.3
    gate_sigma: float = 3.0
    jac_step_m: float = 0.01
    jac_step_yaw_deg: float = 0.2
    edge_tol_m: float = 0.5
    max_incidence_deg: float = 60.0
    second_order: bool = True
    alt_jump_m: float = 0.3
    alt_jump_persist: int = 5
    reloc: bool = True
    reloc_window: int = 10
    reloc_sigma_m: float = 0.2
    reloc_yaw_sigma_deg: float = 6.0
    reloc_every: int = 2
    reloc_bad_readings: int = 2
    reloc_span_sigma: float = 3.0
    reloc_span_m: tuple[float, float] = (0.1, 1.2)
    reloc_span_yaw_deg: tuple[float, float] = (3.0, 25.0)
    reloc_robust_m: float = 0.1
    reloc_cap_m: float = 0.25
    reloc_margin: float = 9.0
    reloc_cov_scale: float = 1.0
    reloc_chain_frac: float = 0.0
    reloc_rate_steps: int = 1
    reloc_confirm_mahal: float = 2.0
    reloc_confirm_s: float = 0.5
    reloc_confirm_tol: tuple[float, float] = (0.1, 2.0)
    reloc_rate_sigmas: float = 1.0
    lockout_sets: int = 3
    lockout_inflate: float = 4.0
    lockout_max_sigma_m: float = 1.0


@dataclass(frozen=True, slots=True)
class RangerInnovation:
    """One ranger reading in one update, for the flight log.

    Attributes
    ----------
    name : str
        Ranger name (see :data:`~companion.localisation.rangers.RANGER_GEOMETRY`).
    measured_m, predicted_m : float
        Reading and map prediction at the prior estimate, m.
    innovation_m : float
        measured - predicted (for ``max_soft``: max_range - predicted), m.
    s_m2 : float
        Innovation variance H P H^T + R, m^2 (nan where no Jacobian was formed).
    mahalanobis2 : float
        innovation^2 / S (nan where not formed).
    status : RangerStatus
        What the filter did with the reading (see the module docstring).
    """

    name: str
    measured_m: float
    predicted_m: float
    innovation_m: float
    s_m2: float
    mahalanobis2: float
    status: RangerStatus

    @property
    def gated(self) -> bool:
        """True when the Mahalanobis gate rejected the reading."""
        return self.status == "gated"

    @property
    def used(self) -> bool:
        """True when the reading changed the x, y, yaw estimate."""
        return self.status in ("used", "max_soft")


@dataclass(frozen=True, slots=True)
class RangerUpdate:
    """The outcome of one :meth:`RangerEkf.update_rangers` call, for the flight log.

    Attributes
    ----------
    t_s : float
        Time of the readings, s.
    innovations : tuple of RangerInnovation, length 6
        In the order of the ranger table.
    state : ndarray, shape (3,)
        Posterior (x_m, y_m, yaw_rad), ENU.
    z_m : float
        Altitude after the update, m.
    covariance : ndarray, shape (3, 3)
        Posterior covariance of (x, y, yaw), m^2 / m rad / rad^2.
    relocalised : bool
        True when the scan-window relocaliser replaced the estimate in this update.
    """

    t_s: float
    innovations: tuple[RangerInnovation, ...]
    state: np.ndarray
    z_m: float
    covariance: np.ndarray
    relocalised: bool = False

    @property
    def pose(self) -> tuple[float, float, float, float]:
        """Posterior (x_m, y_m, z_m, yaw_rad), world ENU."""
        return float(self.state[0]), float(self.state[1]), self.z_m, float(self.state[2])


@runtime_checkable
class Localiser(Protocol):
    """What the mission loop needs from a localiser (world frame ENU, metres, radians)."""

    def predict_odometry(self, t_s: float, odom_n_m: float, odom_e_m: float, odom_yaw_rad: float,
                         in_air: bool, odom_d_m: float | None = None) -> None:
        """Feed one odometry sample (LOCAL_POSITION_NED x, y[, z] and ATTITUDE yaw, local NED)."""
        ...

    def update_rangers(self, t_s: float, ranges_m: np.ndarray, roll_rad: float, pitch_rad: float) -> RangerUpdate:
        """Fuse the six ranger readings (shape (6,), order of the ranger table) taken at ``t_s``."""
        ...

    @property
    def pose(self) -> tuple[float, float, float, float]:
        """(x_m, y_m, z_m, yaw_rad) in the world frame."""
        ...

    @property
    def covariance(self) -> np.ndarray:
        """Covariance of (x, y, yaw), shape (3, 3)."""
        ...


def beam_dirs_enu(roll_rad: float, pitch_rad: float, yaw_enu_rad: np.ndarray | float) -> np.ndarray:
    r"""World (ENU) beam directions of the six rangers for one attitude and one or more yaws.

    The body FRD direction d is rotated by :math:`R_y(\theta) R_x(\phi)` (ZYX Euler, as PX4) into
    a yaw-free NED frame, then by the NED yaw :math:`\psi_{ned} = \pi/2 - \psi` and converted to
    ENU, which with :math:`c = \cos\psi, s = \sin\psi` (ENU yaw) reads::

        x_enu = c d1_x + s d1_y,   y_enu = s d1_x - c d1_y,   z_enu = -d1_z

    Parameters
    ----------
    roll_rad, pitch_rad : float
        Body attitude (ATTITUDE.roll, ATTITUDE.pitch), radians.
    yaw_enu_rad : float or array_like, shape (K,)
        World yaw(s), ENU, radians.

    Returns
    -------
    ndarray, shape (K, 6, 3)
        Unit directions, ENU, in the order of the ranger table.
    """
    cr, sr = math.cos(roll_rad), math.sin(roll_rad)
    cp, sp = math.cos(pitch_rad), math.sin(pitch_rad)
    m = np.array([[cp, sp * sr, sp * cr], [0.0, cr, -sr], [-sp, cp * sr, cp * cr]])
    d1 = RANGER_DIRS_FRD @ m.T  # (6, 3), yaw-free NED
    yaw = np.atleast_1d(np.asarray(yaw_enu_rad, dtype=float))
    c, s = np.cos(yaw)[:, None], np.sin(yaw)[:, None]
    out = np.empty((yaw.size, 6, 3))
    out[:, :, 0] = c * d1[None, :, 0] + s * d1[None, :, 1]
    out[:, :, 1] = s * d1[None, :, 0] - c * d1[None, :, 1]
    out[:, :, 2] = -d1[None, :, 2]
    return out


class _OdometryEKF:
    """The extended Kalman filter's state, with the nonlinear odometry motion model.

    State ``x`` (6, 1) = (x, y, yaw, b_x, b_y, b_yaw), covariance ``P`` (6, 6); ``F`` and ``Q`` (6, 6) are
    set before each :meth:`predict`. ``u`` = (f_m, r_m, dpsi_ned_rad, g_xy_s, g_yaw_s, phi_xy, phi_yaw):
    body-frame increment, odometry yaw increment, and the Gauss-Markov transition of the drift rates (see
    :func:`_markov_blocks`).
    """

    def __init__(self) -> None:
        self.x = np.zeros((6, 1))
        self.P = np.eye(6)
        self.F = np.eye(6)
        self.Q = np.eye(6)

    def predict(self, u: np.ndarray) -> None:
        """x = f(x, u);  P = F P F^T + Q."""
        self.predict_x(u)
        self.P = (self.F @ self.P) @ self.F.T + self.Q

    def update(self, z: np.ndarray, h: np.ndarray, hx: np.ndarray, r: np.ndarray) -> None:
        """One update: measurement ``z`` (m, 1), Jacobian ``h`` (m, 6), prediction ``hx`` (m, 1), noise ``r`` (m, m).

        ::

            S = H P H^T + R;   K = P H^T S^-1;   x = x + K (z - h(x))
            P = (I - K H) P (I - K H)^T + K R K^T        (Joseph form: symmetric, positive for any K)
        """
        pht = self.P @ h.T
        k = pht @ np.linalg.inv(h @ pht + r)
        self.x = self.x + k @ (z - hx)
        i_kh = np.eye(6) - k @ h
        self.P = (i_kh @ self.P) @ i_kh.T + (k @ r) @ k.T

    def predict_x(self, u: np.ndarray) -> None:
        """x = f(x, u), in place (module docstring, Prediction)."""
        f, r, dpsi_ned = float(u[0]), float(u[1]), float(u[2])
        g_xy, g_yaw, phi_xy, phi_yaw = float(u[3]), float(u[4]), float(u[5]), float(u[6])
        x = self.x
        yaw = float(x[2, 0])
        yaw_mid = yaw - 0.5 * dpsi_ned
        c, s = math.cos(yaw_mid), math.sin(yaw_mid)
        # x' = x + R(psi_bar) (f, r) - g b_xy;  psi' = psi - dpsi_o - g b_psi;  b' = phi b
        x[0, 0] += f * c + r * s - g_xy * x[3, 0]
        x[1, 0] += f * s - r * c - g_xy * x[4, 0]
        x[2, 0] = wrap_pi(yaw - dpsi_ned - g_yaw * x[5, 0])
        x[3, 0] *= phi_xy
        x[4, 0] *= phi_xy
        x[5, 0] *= phi_yaw


def _markov_blocks(dt_s: float, diff2: float, tau_s: float) -> tuple[float, float, float, float, float]:
    r"""Exact discretisation of an error e driven by a Gauss-Markov (Ornstein-Uhlenbeck) rate b.

    Continuous model (a = 1 / tau, b stationary with variance :math:`\sigma_b^2 = s^2 / (2\tau)`, so that
    the long-run diffusion of e is :math:`s^2` per second)::

        de = -b dt,   db = -a b dt + q dW,   q^2 = 2 sigma_b^2 / tau = s^2 / tau^2

    Over dt with phi = exp(-a dt)::

        e' = e - g b + w_e,   g = tau (1 - phi)
        b' = phi b + w_b
        Q_ee = q^2 tau^2 (dt - 2 tau (1 - phi) + tau (1 - phi^2) / 2)
        Q_eb = -q^2 tau^2 ((1 - phi) - (1 - phi^2) / 2)
        Q_bb = sigma_b^2 (1 - phi^2)

    Parameters
    ----------
    dt_s : float
        Interval, s.
    diff2 : float
        Long-run diffusion :math:`s^2` of e, unit^2 / s.
    tau_s : float
        Correlation time of the rate, s (> 0).

    Returns
    -------
    g, phi, q_ee, q_eb, q_bb : float
    """
    phi = math.exp(-dt_s / tau_s)
    om = -math.expm1(-dt_s / tau_s)  # 1 - phi, without cancellation
    om2 = -math.expm1(-2.0 * dt_s / tau_s)  # 1 - phi^2
    q2 = diff2 / (tau_s * tau_s)
    q_ee = q2 * tau_s * tau_s * (dt_s - 2.0 * tau_s * om + 0.5 * tau_s * om2)
    q_eb = -q2 * tau_s * tau_s * (om - 0.5 * om2)
    q_bb = 0.5 * diff2 / tau_s * om2
    return tau_s * om, phi, max(q_ee, 0.0), q_eb, q_bb


class RangerEkf:
    """EKF on (x, y, yaw) fusing odometry increments with ranger hits against the known map.

    Implements :class:`Localiser`. See the module docstring for the equations and rules.

    Parameters
    ----------
    known_map : KnownMap-like
        Anything with ``raycast_batch(origins_m (N, 3), directions (N, 3), max_range_m) -> (N,)``
        in world ENU metres (:class:`companion.world.KnownMap`).
    start_xy_m : sequence of float, shape (2,)
        Configured start (x, y), world ENU, metres: the initial mean.
    start_yaw_rad : float
        Configured start yaw, ENU, radians.
    start_z_m : float
        Initial altitude guess, m (replaced by the first down reading).
    config : EkfConfig, optional

    Attributes
    ----------
    last_update : RangerUpdate or None
        The latest ranger update (innovations and covariance), for the flight log.
    n_range_updates : int
        Horizontal ranger readings linearised so far (each with its 7-ray stencil).
    """

    def __init__(self, known_map: object, start_xy_m: Sequence[float], start_yaw_rad: float,
                 start_z_m: float = 0.0, config: EkfConfig | None = None) -> None:
        self.config = config or EkfConfig()
        self.known_map = known_map
        self._raycast = known_map.raycast_batch  # type: ignore[attr-defined]
        self._ekf = _OdometryEKF()
        self.last_update: RangerUpdate | None = None
        self.n_range_updates = 0
        self.n_relocalised = 0
        self.n_reloc_searches = 0
        self.reset(start_xy_m, start_yaw_rad, start_z_m)

    # ---------------------------------------------------------------------------------- state
    def reset(self, xy_m: Sequence[float], yaw_rad: float, z_m: float = 0.0,
              sigma_m: float | None = None, yaw_sigma_deg: float | None = None) -> None:
        """Restart the filter at a pose with a diagonal covariance.

        Parameters
        ----------
        xy_m : sequence of float, shape (2,)
            World position, metres.
        yaw_rad : float
            World yaw, ENU, radians.
        z_m : float
            Altitude guess, m (the first down reading replaces it).
        sigma_m, yaw_sigma_deg : float, optional
            Standard deviations; default the configured initial ones.
        """
        cfg = self.config
        s = cfg.initial_sigma_m if sigma_m is None else sigma_m
        sy = math.radians(cfg.initial_yaw_sigma_deg if yaw_sigma_deg is None else yaw_sigma_deg)
        self._ekf.x = np.array([[float(xy_m[0])], [float(xy_m[1])], [wrap_pi(float(yaw_rad))], [0.0], [0.0], [0.0]])
        self._ekf.P = np.diag([s * s, s * s, sy * sy, 0.0, 0.0, 0.0])
        self._reset_drift()
        self._z_m = float(z_m)
        self._z_init = False
        self._alt_jumps = 0
        self._odom: tuple[float, float, float, float, float | None] | None = None
        self._window: list[tuple[float, float, float, float, float, float, np.ndarray]] = []
        self._sets_since_reloc = 0
        self._bad_run = 0
        self._candidate: tuple[np.ndarray, tuple[float, float, float, float, float | None]] | None = None

    @property
    def pose(self) -> tuple[float, float, float, float]:
        """(x_m, y_m, z_m, yaw_rad), world ENU."""
        x = self._ekf.x
        return float(x[0, 0]), float(x[1, 0]), self._z_m, float(x[2, 0])

    @property
    def state(self) -> np.ndarray:
        """(x_m, y_m, yaw_rad), shape (3,) (a copy)."""
        return self._ekf.x[:3, 0].copy()

    @property
    def covariance(self) -> np.ndarray:
        """Covariance of (x, y, yaw), shape (3, 3) (a copy)."""
        return self._ekf.P[:3, :3].copy()

    @property
    def drift_rate(self) -> np.ndarray:
        """Estimated odometry drift rate (b_x m/s, b_y m/s, b_yaw rad/s), world ENU, shape (3,) (a copy)."""
        return self._ekf.x[3:, 0].copy()

    @property
    def full_covariance(self) -> np.ndarray:
        """Covariance of (x, y, yaw, b_x, b_y, b_yaw), shape (6, 6) (a copy)."""
        return self._ekf.P.copy()

    def _rate_sigma2(self) -> tuple[float, float]:
        """Stationary variances of the drift rates, sigma_b^2 = s^2 / (2 tau): ((m/s)^2, (rad/s)^2)."""
        cfg = self.config
        if cfg.drift_tau_s <= 0.0:
            return 0.0, 0.0
        sp, syaw = cfg.drift_sigma_m_per_sqrt_s, math.radians(cfg.drift_yaw_sigma_deg_per_sqrt_s)
        return sp * sp / (2.0 * cfg.drift_tau_s), syaw * syaw / (2.0 * cfg.drift_tau_s)

    def _reset_drift(self) -> None:
        """On the ground the odometry does not drift: b = 0, its prior N(0, sigma_b^2) uncorrelated."""
        ekf = self._ekf
        vb, vyaw = self._rate_sigma2()
        ekf.x[3:, 0] = 0.0
        ekf.P[3:, :] = 0.0
        ekf.P[:, 3:] = 0.0
        ekf.P[3, 3] = ekf.P[4, 4] = vb
        ekf.P[5, 5] = vyaw

    # ---------------------------------------------------------------------------------- predict
    def predict_odometry(self, t_s: float, odom_n_m: float, odom_e_m: float, odom_yaw_rad: float,
                         in_air: bool, odom_d_m: float | None = None) -> None:
        """Propagate with the odometry increment since the previous sample.

        Parameters
        ----------
        t_s : float
            Sample time, s (monotonic).
        odom_n_m, odom_e_m : float
            LOCAL_POSITION_NED x (north) and y (east), the odometry's local frame, metres.
        odom_yaw_rad : float
            ATTITUDE.yaw, the odometry's yaw (NED, clockwise from north), radians.
        in_air : bool
            Process noise grows with time in the air only.
        odom_d_m : float, optional
            LOCAL_POSITION_NED z (down), metres: if given, its increment carries z between two
            down-ranger readings.
        """
        prev = self._odom
        self._odom = (float(t_s), float(odom_n_m), float(odom_e_m), float(odom_yaw_rad),
                      None if odom_d_m is None else float(odom_d_m))
        if prev is None:
            return
        t0, n0, e0, yaw0, d0 = prev
        dt = max(float(t_s) - t0, 0.0)
        dn, de = float(odom_n_m) - n0, float(odom_e_m) - e0
        dpsi = wrap_pi(float(odom_yaw_rad) - yaw0)
        ym = yaw0 + 0.5 * dpsi
        c, s = math.cos(ym), math.sin(ym)
        f = c * dn + s * de
        r = -s * dn + c * de
        yaw = float(self._ekf.x[2, 0])
        cm, sm = math.cos(yaw - 0.5 * dpsi), math.sin(yaw - 0.5 * dpsi)
        dx, dy = f * cm + r * sm, f * sm - r * cm
        ekf = self._ekf
        if not in_air:
            self._reset_drift()
        ekf.F, ekf.Q, g_xy, g_yaw, phi_xy, phi_yaw = self._process_model(dt, dx, dy, in_air)
        ekf.predict(np.array([f, r, dpsi, g_xy, g_yaw, phi_xy, phi_yaw]))  # x = f(x, u);  P = F P F^T + Q
        if odom_d_m is not None and d0 is not None:
            self._z_m -= float(odom_d_m) - d0

    def _process_model(self, dt: float, dx: float, dy: float, in_air: bool
                       ) -> tuple[np.ndarray, np.ndarray, float, float, float, float]:
        """F, Q of one odometry step and the rate transition (g_xy, g_yaw, phi_xy, phi_yaw) (module docstring)."""
        cfg = self.config
        q = np.zeros((6, 6))
        if in_air and cfg.drift_tau_s > 0.0:
            # drift rates b (Gauss-Markov, tau): e' = e - g b + w_e,  b' = phi b + w_b  (see _markov_blocks)
            d_xy = cfg.drift_sigma_m_per_sqrt_s**2
            d_yaw = math.radians(cfg.drift_yaw_sigma_deg_per_sqrt_s) ** 2
            g_xy, phi_xy, qee, qeb, qbb = _markov_blocks(dt, d_xy, cfg.drift_tau_s)
            g_yaw, phi_yaw, qee_y, qeb_y, qbb_y = _markov_blocks(dt, d_yaw, cfg.drift_tau_s)
            wf = cfg.drift_white_frac * dt
            for i, (qe, qc, qb, w) in enumerate(((qee, qeb, qbb, d_xy), (qee, qeb, qbb, d_xy),
                                                  (qee_y, qeb_y, qbb_y, d_yaw))):
                q[i, i], q[i, i + 3], q[i + 3, i], q[i + 3, i + 3] = qe + wf * w, qc, qc, qb
        else:
            # white random walk Q = diag(s_p^2, s_p^2, s_psi^2) dt (on the ground: the ground figures, default 0)
            g_xy = g_yaw = 0.0
            phi_xy = phi_yaw = 1.0
            if in_air:
                sp, syaw = cfg.drift_sigma_m_per_sqrt_s, math.radians(cfg.drift_yaw_sigma_deg_per_sqrt_s)
            else:
                sp, syaw = cfg.ground_sigma_m_per_sqrt_s, math.radians(cfg.ground_yaw_sigma_deg_per_sqrt_s)
            q[0, 0] = q[1, 1] = sp * sp * dt
            q[2, 2] = syaw * syaw * dt
        # F = d f(x, u) / d x  (the increment turns with the estimated yaw; the rates are integrated by g)
        f = np.array([[1.0, 0.0, -dy, -g_xy, 0.0, 0.0],
                      [0.0, 1.0, dx, 0.0, -g_xy, 0.0],
                      [0.0, 0.0, 1.0, 0.0, 0.0, -g_yaw],
                      [0.0, 0.0, 0.0, phi_xy, 0.0, 0.0],
                      [0.0, 0.0, 0.0, 0.0, phi_xy, 0.0],
                      [0.0, 0.0, 0.0, 0.0, 0.0, phi_yaw]])
        return f, q, g_xy, g_yaw, phi_xy, phi_yaw

    # ---------------------------------------------------------------------------------- update
    def update_rangers(self, t_s: float, ranges_m: np.ndarray, roll_rad: float, pitch_rad: float) -> RangerUpdate:
        """Fuse the six ranger readings taken at ``t_s``.

        Parameters
        ----------
        t_s : float
            Reading time, s (for the log; the filter is not propagated to it).
        ranges_m : array_like, shape (6,)
            Ranges in the order of :data:`~companion.localisation.rangers.RANGER_GEOMETRY`, metres;
            nan for a ranger without a fresh reading.
        roll_rad, pitch_rad : float
            Body attitude (ATTITUDE), radians.

        Returns
        -------
        RangerUpdate
            Innovations per ranger, the posterior state and covariance (also kept in
            :attr:`last_update`).
        """
        cfg = self.config
        z = np.asarray(ranges_m, dtype=float).reshape(6)
        ekf = self._ekf
        x0 = ekf.x[:3, 0].copy()
        max_r = cfg.max_range_m
        extra = beam_dirs_enu(roll_rad, pitch_rad, float(x0[2]))[0]
        # --- one batched ray cast: 7 stencil rays per horizontal ranger + the up and down beams
        sqrt_p = self._stencil_sqrt(ekf.P[:3, :3])
        stencil, rays = self._cast_stencil(x0[None, :], sqrt_p, roll_rad, pitch_rad,
                                           extra=np.stack([extra[_UP], extra[_DOWN]]))
        stencil = stencil[0]
        sqrt_p_inv = np.linalg.inv(sqrt_p)

        innovations: list[RangerInnovation | None] = [None] * 6
        r_var = cfg.range_sigma_m**2
        gate2 = cfg.gate_sigma**2
        grazing2 = 1.0 / math.cos(math.radians(cfg.max_incidence_deg)) ** 2
        for k, i in enumerate(_H_IDX):
            name = RANGER_GEOMETRY[i].name
            meas = float(z[i])
            r = stencil[k]
            pred = float(r[0])
            if not math.isfinite(meas):
                innovations[i] = RangerInnovation(name, meas, pred, math.nan, math.nan, math.nan, "not_used")
                continue
            meas_max = meas >= max_r - 1e-6
            pred_max = pred >= max_r - 1e-6
            if meas_max and pred_max:
                innovations[i] = RangerInnovation(name, meas, pred, 0.0, math.nan, math.nan, "max_no_info")
                continue
            if pred_max:
                innovations[i] = RangerInnovation(name, meas, pred, meas - pred, math.nan, math.nan, "unmodelled")
                continue
            self.n_range_updates += 1
            h_row, nonlin_var = _divided_differences(r, sqrt_p_inv)
            if h_row[0] ** 2 + h_row[1] ** 2 > grazing2:
                innovations[i] = RangerInnovation(name, meas, pred, meas - pred, math.nan, math.nan, "grazing")
                continue
            if nonlin_var > cfg.edge_tol_m**2:
                innovations[i] = RangerInnovation(name, meas, pred, meas - pred, math.nan, math.nan, "edge")
                continue
            rv = (cfg.max_range_sigma_m**2 if meas_max else r_var) + (nonlin_var if cfg.second_order else 0.0)
            target = max_r if meas_max else meas
            # linearised prediction at the current (partly updated) state: h0 + H (x - x0)
            dxs = ekf.x[:3, 0] - x0
            dxs[2] = wrap_pi(dxs[2])
            pred_lin = pred + float(h_row @ dxs)
            innov = target - pred_lin
            # S = H P H^T + R;  d^2 = y^2 / S   (H = [h, 0, 0, 0]: the rates are seen through P's cross terms)
            s_m2 = float(h_row @ ekf.P[:3, :3] @ h_row) + rv
            d2 = innov * innov / s_m2
            if d2 > gate2:
                innovations[i] = RangerInnovation(name, meas, pred, innov, s_m2, d2, "gated")
                continue
            # K = P H^T S^-1;  x = x + K y;  P = (I - K H) P (I - K H)^T + K R K^T
            h_full = np.zeros((1, 6))
            h_full[0, :3] = h_row
            ekf.update(np.array([[target]]), h_full, np.array([[pred_lin]]), np.array([[rv]]))
            ekf.x[2, 0] = wrap_pi(float(ekf.x[2, 0]))
            innovations[i] = RangerInnovation(name, meas, pred, innov, s_m2, d2, "max_soft" if meas_max else "used")

        # --- up: logged only;  down: altitude
        up_pred = float(rays[0])
        innovations[_UP] = RangerInnovation("up", float(z[_UP]), up_pred, float(z[_UP]) - up_pred,
                                            math.nan, math.nan, "not_used")
        innovations[_DOWN] = self._altitude(float(z[_DOWN]), float(rays[1]), roll_rad, pitch_rad)
        relocalised = self._maybe_relocalise(z, roll_rad, pitch_rad, innovations) if cfg.reloc else False
        rec = RangerUpdate(float(t_s), tuple(innovations), ekf.x[:3, 0].copy(), self._z_m,  # type: ignore[arg-type]
                           ekf.P[:3, :3].copy(), relocalised)
        self.last_update = rec
        return rec

    # ---------------------------------------------------------------------------------- relocaliser
    def _maybe_relocalise(self, z: np.ndarray, roll_rad: float, pitch_rad: float,
                          innovations: Sequence[RangerInnovation | None]) -> bool:
        """Push the set into the scan window and run :meth:`relocalise` when the trigger holds."""
        cfg = self.config
        o = self._odom
        t, n, e, yo = (0.0, 0.0, 0.0, 0.0) if o is None else (o[0], o[1], o[2], o[3])
        self._window.append((t, n, e, yo, float(roll_rad), float(pitch_rad), z[_H_IDX].astype(float)))
        del self._window[:-cfg.reloc_window]
        self._sets_since_reloc += 1
        bad = sum(1 for i in _H_IDX if innovations[i] is not None
                  and innovations[i].status in ("gated", "edge", "unmodelled"))  # type: ignore[union-attr]
        lost = bad >= cfg.reloc_bad_readings
        # lock-out: the gate keeps rejecting what the map explains at another pose -> widen P
        self._bad_run = self._bad_run + 1 if lost else 0
        p = self._ekf.P[:3, :3]
        if self._bad_run >= cfg.lockout_sets and p[0, 0] + p[1, 1] < 2.0 * cfg.lockout_max_sigma_m**2:
            self._ekf.P[:3, :3] *= cfg.lockout_inflate
            self._bad_run = 0
        p = self._ekf.P[:3, :3]
        sd_pos = math.sqrt(float(np.linalg.eigvalsh(p[:2, :2])[-1]))
        if not (lost or sd_pos > cfg.reloc_sigma_m or p[2, 2] > math.radians(cfg.reloc_yaw_sigma_deg) ** 2):
            return False
        if self._sets_since_reloc < cfg.reloc_every or len(self._window) < min(2, cfg.reloc_window):
            return False
        self._sets_since_reloc = 0
        return self.relocalise(wide=lost)

    def relocalise(self, wide: bool = False) -> bool:
        r"""Bounded grid search of the pose against the scan window; replace the estimate if clearly better.

        The window holds the latest ``reloc_window`` ranger sets with the odometry sample at each; the
        set k's pose under a hypothesis :math:`h = (x, y, \psi)` for *now* is chained by the odometry's
        body-frame increment from set k to now (f_k, r_k, :math:`\Delta\psi_{o,k}`, as in the predict)::

            psi_k = psi + dpsi_o,k,   p_k = (x, y) + R(psi) (f_k, -r_k)

        Every horizontal beam of every set is ray cast from every hypothesis (one batch) and scored with a
        truncated quadratic (robust to a peer or clutter in a beam), plus the prior::

            e     = z - h(p_k, psi_k)               (max-range reading vs a predicted wall: max - h;
                                                     a return where nothing is predicted: the cap c)
            J(h)  = sum min(e^2 / v_k, c^2 / s^2)  +  (h - x)^T P^-1 (h - x),   v_k = s^2 (+ chain drift, see
                                                                      ``reloc_chain_frac``)

        The search is coarse to fine: a 5 x 5 x 5 grid over +-``reloc_span_sigma`` standard deviations
        (clipped to ``reloc_span_m`` / ``reloc_span_yaw_deg``; ``wide``: 7 x 7 x 7 and at least 0.4 m /
        8 deg, for a filter locked out by its own gate), then a 3 x 3 x 3 grid of half the step around the
        best. The best must be unique (every coarse hypothesis more than 1.5 steps from it scores worse by
        ``reloc_margin``: no jump to a look-alike place), and if :math:`J(x) - J(h^*) >` ``reloc_margin``
        the estimate becomes :math:`h^*` and P the spread
        of the fine grid's weights :math:`w \propto \exp(-J / 2)` plus the fine step squared per axis
        (the drift-rate states are kept, their cross-covariance with the pose zeroed).

        Drift rate in the window: the odometry yaw drifts at a rate b (NED, rad/s; the harness holds it
        for a second, 5 deg/s standard deviation), so the chained yaw of a set of age tau_k is off by
        b tau_k -- about 4 deg for the oldest set at 1 sigma, 0.3 m at 4 m. The fine stage scores every
        fine hypothesis with ``reloc_rate_steps`` rates and keeps the best (profile over the nuisance b)::

            psi_k = psi - dpsi_o,k - b tau_k,   J'(h) = min_b [ J(h; b) + (b / s_psi)^2 ]

        and the estimate's own score is profiled alike, so that the extra freedom does not favour a jump.

        Parameters
        ----------
        wide : bool
            Search at least +-0.4 m and +-8 deg.

        Returns
        -------
        bool
            True when the estimate was replaced.
        """
        cfg = self.config
        ekf = self._ekf
        if not self._window:
            return False
        self.n_reloc_searches += 1
        x0 = ekf.x[:3, 0].copy()
        p = ekf.P[:3, :3].copy()
        p_inv = np.linalg.inv(p + np.diag([1e-6, 1e-6, 1e-8]))
        sd = np.sqrt(np.diag(p))
        lo_m, hi_m = cfg.reloc_span_m
        lo_y, hi_y = (math.radians(a) for a in cfg.reloc_span_yaw_deg)
        if wide:
            lo_m, lo_y = max(lo_m, 0.4), max(lo_y, math.radians(8.0))
        span = np.array([np.clip(cfg.reloc_span_sigma * sd[0], lo_m, hi_m),
                         np.clip(cfg.reloc_span_sigma * sd[1], lo_m, hi_m),
                         np.clip(cfg.reloc_span_sigma * sd[2], lo_y, hi_y)])
        n_c = 7 if wide else 5
        g = np.linspace(-1.0, 1.0, n_c)
        offs = np.stack(np.meshgrid(g, g, g, indexing="ij"), axis=-1).reshape(-1, 3) * span
        cost = self._scan_cost(x0 + offs, x0, p_inv)
        c0 = float(cost[len(offs) // 2])  # the centre of the odd grid: the estimate itself
        kb = int(np.argmin(cost))
        best = offs[kb]
        coarse_step = 2.0 * span / (n_c - 1)
        # unique: every coarse hypothesis more than 1.5 steps away from the best scores clearly worse
        far = np.max(np.abs(offs - best) / coarse_step, axis=1) > 1.5
        if far.any() and float(cost[far].min()) - float(cost[kb]) <= cfg.reloc_margin:
            return False
        step = coarse_step / 2.0
        g3 = np.linspace(-1.0, 1.0, 3)
        fine = best + np.stack(np.meshgrid(g3, g3, g3, indexing="ij"), axis=-1).reshape(-1, 3) * step
        rates = self._rate_grid()
        if rates.size > 1:
            # the window's yaw-drift rate as a fourth, nuisance dimension (profiled out): fine x rates
            nf = len(fine)
            cost_f = self._scan_cost(np.repeat(x0 + fine, rates.size, axis=0), x0, p_inv,
                                     np.tile(rates, nf)).reshape(nf, rates.size).min(axis=1)
            c0 = min(c0, float(self._scan_cost(np.repeat(x0[None, :], rates.size, axis=0), x0, p_inv,
                                               rates).min()))
        else:
            cost_f = self._scan_cost(x0 + fine, x0, p_inv)
        k = int(np.argmin(cost_f))
        if c0 - float(cost_f[k]) <= cfg.reloc_margin:
            return False
        if not self._confirmed(x0 + fine[k], fine[k], p_inv, step):
            return False
        w = np.exp(-0.5 * (cost_f - cost_f[k]))
        w /= w.sum()
        mean = w @ fine
        d = fine - mean
        cov = cfg.reloc_cov_scale * ((d * w[:, None]).T @ d + np.diag(step**2))
        ekf.x[:3, 0] = x0 + fine[k]
        ekf.x[2, 0] = wrap_pi(float(ekf.x[2, 0]))
        ekf.P[:3, :3] = cov
        ekf.P[:3, 3:] = 0.0  # the rates are kept, their correlation with the replaced pose is not
        ekf.P[3:, :3] = 0.0
        self.n_relocalised += 1
        return True

    def _confirmed(self, new: np.ndarray, jump: np.ndarray, p_inv: np.ndarray, step: np.ndarray) -> bool:
        r"""Two-search confirmation of a large jump (a look-alike or a window chain error rarely persists).

        A jump with Mahalanobis length :math:`\sqrt{\delta^T P^{-1} \delta}` up to ``reloc_confirm_mahal``
        is taken at once. A longer one is held as a candidate (pose and odometry sample); it is taken
        when the next search, within ``reloc_confirm_s``, finds its best within two fine steps (at least
        ``reloc_confirm_tol``) of the candidate carried forward by the odometry increment since then
        (the predict's motion model)::

            psi_c' = psi_c - dpsi_o,   p_c' = p_c + R(psi_c - dpsi_o / 2) (f, -r)

        Parameters
        ----------
        new : ndarray, shape (3,)
            The search's best pose (x_m, y_m, yaw_rad).
        jump : ndarray, shape (3,)
            new - estimate.
        p_inv : ndarray, shape (3, 3)
            Inverse prior covariance.
        step : ndarray, shape (3,)
            Fine grid step (m, m, rad).

        Returns
        -------
        bool
            True when the jump may be taken now.
        """
        cfg = self.config
        o = self._odom
        if float(jump @ p_inv @ jump) <= cfg.reloc_confirm_mahal**2 or o is None:
            self._candidate = None
            return True
        cand, self._candidate = self._candidate, (new.copy(), o)
        if cand is None or o[0] - cand[1][0] > cfg.reloc_confirm_s:
            return False
        (cx, cy, cpsi), (_, n0, e0, y0, _) = cand[0], cand[1]
        dn, de = o[1] - n0, o[2] - e0
        dpsi = wrap_pi(o[3] - y0)
        ym = y0 + 0.5 * dpsi
        f, r = math.cos(ym) * dn + math.sin(ym) * de, -math.sin(ym) * dn + math.cos(ym) * de
        pm = cpsi - 0.5 * dpsi
        carried = np.array([cx + f * math.cos(pm) + r * math.sin(pm), cy + f * math.sin(pm) - r * math.cos(pm),
                            cpsi - dpsi])
        d = new - carried
        d[2] = wrap_pi(float(d[2]))
        tol_m, tol_yaw = cfg.reloc_confirm_tol
        if (math.hypot(d[0], d[1]) <= max(2.0 * float(max(step[0], step[1])), tol_m)
                and abs(d[2]) <= max(2.0 * float(step[2]), math.radians(tol_yaw))):
            self._candidate = None
            return True
        return False

    def _rate_grid(self) -> np.ndarray:
        """Yaw-drift rates tried in the fine search, rad/s (NED, the odometry yaw's error rate), shape (R,)."""
        cfg = self.config
        n = cfg.reloc_rate_steps
        if n <= 1:
            return np.zeros(1)
        return np.linspace(-1.0, 1.0, n) * cfg.reloc_rate_sigmas * math.radians(cfg.drift_yaw_sigma_deg_per_sqrt_s)

    def _scan_cost(self, hyps: np.ndarray, x0: np.ndarray, p_inv: np.ndarray,
                   rates: np.ndarray | None = None) -> np.ndarray:
        """Robust scan score J(h) of :meth:`relocalise` for hypotheses (H, 3); returns (H,).

        ``rates`` (H,), rad/s: the odometry yaw's drift rate b over the window per hypothesis (set k at age
        tau_k then has psi_k = psi - dpsi_o,k - b tau_k), with its prior (b / sigma_b)^2 added.
        """
        cfg = self.config
        win = self._window
        t_now, n_now, e_now, yo_now = win[-1][0], win[-1][1], win[-1][2], win[-1][3]
        c, s = math.cos(yo_now), math.sin(yo_now)
        nh, nw, nb = len(hyps), len(win), _H_IDX.size
        origins = np.empty((nh, nw, nb, 3))
        dirs = np.empty((nh, nw, nb, 3))
        ch, sh = np.cos(hyps[:, 2]), np.sin(hyps[:, 2])
        for k, (t_k, n, e, yo, roll, pitch, _) in enumerate(win):
            dn, de = n - n_now, e - e_now
            f, r = c * dn + s * de, -s * dn + c * de  # odometry body frame of *now*
            dpsi = wrap_pi(yo - yo_now)  # NED, clockwise
            origins[:, k, :, 0] = (hyps[:, 0] + f * ch + r * sh)[:, None]
            origins[:, k, :, 1] = (hyps[:, 1] + f * sh - r * ch)[:, None]
            yaw_k = hyps[:, 2] - dpsi if rates is None else hyps[:, 2] - dpsi - rates * (t_now - t_k)
            dirs[:, k] = beam_dirs_enu(roll, pitch, yaw_k)[:, _H_IDX]
        origins[..., 2] = self._z_m
        max_r = cfg.max_range_m
        pred = self._raycast(origins.reshape(-1, 3), dirs.reshape(-1, 3), max_r).reshape(nh, nw, nb)
        meas = np.stack([w[6] for w in win])[None, :, :]
        m_max = meas >= max_r - 1e-6
        p_max = pred >= max_r - 1e-6
        cap = cfg.reloc_cap_m
        err = np.where(m_max, max_r - pred, meas - pred)
        err = np.where(m_max & p_max, 0.0, np.where(~m_max & p_max, cap, err))
        err = np.where(np.isfinite(meas), err, 0.0)
        # residual variance of set k: the ranger scale plus the odometry chain's drift over its age tau_k
        age = np.array([max(t_now - w[0], 0.0) for w in win])[None, :, None]
        lever = np.where(np.isfinite(meas), np.minimum(meas, max_r), 0.0)
        sp2 = cfg.drift_sigma_m_per_sqrt_s**2
        syaw2 = math.radians(cfg.drift_yaw_sigma_deg_per_sqrt_s) ** 2
        var = cfg.reloc_robust_m**2 + cfg.reloc_chain_frac * age * (sp2 + lever * lever * syaw2)
        kappa2 = (cap / cfg.reloc_robust_m) ** 2
        scan = np.minimum(err * err / var, kappa2).sum(axis=(1, 2))
        d = hyps - x0
        d[:, 2] = (d[:, 2] + math.pi) % (2.0 * math.pi) - math.pi
        prior = np.einsum("ni,ij,nj->n", d, p_inv, d)
        if rates is not None:
            prior = prior + (rates / math.radians(cfg.drift_yaw_sigma_deg_per_sqrt_s)) ** 2
        return scan + prior

    def _stencil_sqrt(self, p: np.ndarray) -> np.ndarray:
        """Lower Cholesky factor of P, floored at the minimum steps (so the stencil never collapses)."""
        cfg = self.config
        floor = np.diag([cfg.jac_step_m**2, cfg.jac_step_m**2, math.radians(cfg.jac_step_yaw_deg) ** 2])
        return np.linalg.cholesky(p + floor)

    def _cast_stencil(self, poses: np.ndarray, sqrt_p: np.ndarray, roll_rad: float, pitch_rad: float,
                      extra: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
        """Ray cast the central-difference stencil of the horizontal rangers for K poses in one batch.

        Stencil j = 0 the pose x0, 2c+1 / 2c+2 the pose x0 +- gamma L[:, c] (c = 0, 1, 2), with
        L = ``sqrt_p`` and gamma = sqrt(3).

        Parameters
        ----------
        poses : ndarray, shape (K, 3)
            Nominal (x_m, y_m, yaw_rad), ENU.
        sqrt_p : ndarray, shape (3, 3)
            Lower square root of the covariance.
        roll_rad, pitch_rad : float
            Attitude, radians.
        extra : ndarray, shape (E, 3), optional
            Further directions cast from the first pose in the same batch.

        Returns
        -------
        stencil : ndarray, shape (K, 4, 7)
            Ranges, metres.
        extra_ranges : ndarray, shape (E,)
        """
        k = poses.shape[0]
        nh = _H_IDX.size
        steps = np.zeros((_N_STENCIL, 3))
        steps[1::2] = _GAMMA * sqrt_p.T
        steps[2::2] = -_GAMMA * sqrt_p.T
        pts = poses[:, None, :] + steps[None, :, :]  # (K, 7, 3)
        dirs = beam_dirs_enu(roll_rad, pitch_rad, pts[:, :, 2].ravel())[:, _H_IDX].reshape(k, _N_STENCIL, nh, 3)
        n_st = k * nh * _N_STENCIL
        n_extra = 0 if extra is None else len(extra)
        origins = np.empty((n_st + n_extra, 3))
        directions = np.empty_like(origins)
        o = origins[:n_st].reshape(k, nh, _N_STENCIL, 3)
        o[..., 0] = pts[:, None, :, 0]
        o[..., 1] = pts[:, None, :, 1]
        o[..., 2] = self._z_m
        directions[:n_st] = dirs.transpose(0, 2, 1, 3).reshape(-1, 3)
        if n_extra:
            origins[n_st:] = (poses[0, 0], poses[0, 1], self._z_m)
            directions[n_st:] = extra
        rays = self._raycast(origins, directions, self.config.max_range_m)
        return rays[:n_st].reshape(k, nh, _N_STENCIL), rays[n_st:]

    def heading_score(self, yaw_candidates_rad: np.ndarray, xy_m: Sequence[float] | None = None,
                      horizon_s: float = 0.5, yaw_lever_m: float = 2.0) -> np.ndarray:
        """Expected uncertainty after one ranger update for candidate headings (active sensing).

        For each candidate yaw the stencil is cast from ``xy_m`` (default: the estimate) with level
        attitude, the covariance is propagated by ``horizon_s`` of flight noise and updated with
        every usable horizontal ranger (the rules of :meth:`update_rangers` without the gate)::

            P_c = P + Q(horizon);   for each usable H_i:  P_c = P_c - P_c H_i^T H_i P_c / (H_i P_c H_i^T + R_i)
            score_c = P_c[x,x] + P_c[y,y] + yaw_lever^2 P_c[yaw,yaw]

        Parameters
        ----------
        yaw_candidates_rad : array_like, shape (K,)
            Candidate world yaws, ENU, radians.
        xy_m : sequence of float, shape (2,), optional
            Where to evaluate, metres.
        horizon_s : float
            Flight time of process noise added before the update, s.
        yaw_lever_m : float
            Converts yaw variance into position variance (a typical range), metres.

        Returns
        -------
        ndarray, shape (K,)
            Scores, m^2; lower is better.
        """
        cfg = self.config
        yaws = np.atleast_1d(np.asarray(yaw_candidates_rad, dtype=float))
        px, py = (float(self._ekf.x[0, 0]), float(self._ekf.x[1, 0])) if xy_m is None else map(float, xy_m)
        f, q, *_ = self._process_model(horizon_s, 0.0, 0.0, True)
        p0 = (f @ self._ekf.P @ f.T + q)[:3, :3]  # hover for the horizon: P' = F P F^T + Q, (x, y, yaw) block
        sqrt_p = self._stencil_sqrt(p0)
        sqrt_p_inv = np.linalg.inv(sqrt_p)
        poses = np.column_stack([np.full(yaws.size, px), np.full(yaws.size, py), yaws])
        stencil, _ = self._cast_stencil(poses, sqrt_p, 0.0, 0.0)
        r_var = cfg.range_sigma_m**2
        grazing2 = 1.0 / math.cos(math.radians(cfg.max_incidence_deg)) ** 2
        out = np.empty(yaws.size)
        for c in range(yaws.size):
            p = p0.copy()
            for r in stencil[c]:
                if r[0] >= cfg.max_range_m - 1e-6:
                    continue
                h, nonlin_var = _divided_differences(r, sqrt_p_inv)
                if h[0] ** 2 + h[1] ** 2 > grazing2 or nonlin_var > cfg.edge_tol_m**2:
                    continue
                ph = p @ h
                p -= np.outer(ph, ph) / (float(h @ ph) + r_var + nonlin_var)
            out[c] = p[0, 0] + p[1, 1] + yaw_lever_m**2 * p[2, 2]
        return out

    def _altitude(self, meas: float, pred: float, roll_rad: float, pitch_rad: float) -> RangerInnovation:
        """z = z_prior + (r_down - h_down) cos(roll) cos(pitch), with the jump rule."""
        cfg = self.config
        if not math.isfinite(meas) or meas >= cfg.max_range_m - 1e-6:
            return RangerInnovation("down", meas, pred, math.nan, math.nan, math.nan, "not_used")
        vertical = math.cos(roll_rad) * math.cos(pitch_rad)
        x, y = float(self._ekf.x[0, 0]), float(self._ekf.x[1, 0])
        km = self.known_map
        if not (math.isfinite(pred) and pred > 0.0) or not km.point_free(x, y, self._z_m):
            # the prior altitude is inside something (a box, above the ceiling): the ray cast from there measures
            # nothing, and z = z_prior + r_down would run away; restart from the highest surface of the column
            probe_m = km.upper_m[2] - 0.5 * km.voxel_m
            surface_m = 0.0
            if km.point_free(x, y, probe_m):
                surface_m = max(0.0, probe_m - km.raycast((x, y, probe_m), (0.0, 0.0, -1.0), probe_m + 1.0))
            self._z_m, self._alt_jumps, self._z_init = surface_m + meas * vertical, 0, True
            return RangerInnovation("down", meas, pred, math.nan, 0.0, 0.0, "altitude")
        dz = (meas - pred) * vertical
        if self._z_init and abs(dz) > cfg.alt_jump_m and self._alt_jumps + 1 < cfg.alt_jump_persist:
            self._alt_jumps += 1
            return RangerInnovation("down", meas, pred, meas - pred, 0.0, math.inf, "gated")
        self._alt_jumps = 0
        self._z_init = True
        self._z_m += dz
        return RangerInnovation("down", meas, pred, meas - pred, 0.0, 0.0, "altitude")


def _divided_differences(r: np.ndarray, sqrt_p_inv: np.ndarray) -> tuple[np.ndarray, float]:
    """Jacobian and nonlinearity of one ranger from its 7-ray stencil (central divided differences).

    With L the stencil's covariance square root and gamma = sqrt(3)::

        s_c  = (h(x0 + gamma L_c) - h(x0 - gamma L_c)) / (2 gamma)                   (= H L_c)
        H    = s L^-1
        q_c  = sqrt(gamma^2 - 1) / (2 gamma^2) (h(+) + h(-) - 2 h(x0))               (second order)
        nonlinearity variance = sum_c q_c^2

    Parameters
    ----------
    r : ndarray, shape (7,)
        Stencil ranges (nominal, then +- along each column of L), metres.
    sqrt_p_inv : ndarray, shape (3, 3)
        Inverse of L.

    Returns
    -------
    h : ndarray, shape (3,)
        dh / d(x, y, yaw).
    nonlin_var : float
        m^2.
    """
    plus, minus = r[1::2], r[2::2]
    s = (plus - minus) / (2.0 * _GAMMA)
    q = _Q_SCALE * (plus + minus - 2.0 * r[0])
    return s @ sqrt_p_inv, float(q @ q)

