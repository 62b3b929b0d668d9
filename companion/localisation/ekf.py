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
relocalisation (the relocaliser, after the update) replaces the pose and its covariance but keeps the rates
and their variance (their correlation with the replaced pose is dropped): the odometry's drift rate does not
change because the pose estimate jumped. A white floor ``drift_white_frac`` = 0.3 of the diffusion is added
on x, y, yaw (the exponential correlation is only an approximation of the autopilot's drift).

Update (rangers against the map)
--------------------------------
For each horizontal ranger i the expected range is cast in the known map from the estimated
pose, the beam direction being the body direction rotated by roll, pitch (ATTITUDE) and the
*estimated* yaw: :math:`h_i(\mathbf{x}) = \mathrm{raycast}(p(\mathbf{x}), R(\phi, \theta, \psi)\,
d_i)`, the nearest return over the ranger's field of view (``beam``, :class:`~companion.world.BeamFan`), as
the sensor reads it. The Jacobian is a numerical central difference over (x, y, yaw), taken along the columns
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
* max range (the ranger reads >= ``ranger_max_m``: "nothing within range"): when the prediction is
  also >= max range there is no information (``max_no_info``); when the map predicts a shorter
  range the reading is a one-sided constraint "range >= max", fused as a soft update towards
  ``ranger_max_m`` with the wide ``max_range_sigma_m`` (``max_soft``) and the same gate, which lets
  near misses at the end of the range pull the estimate gently and rejects the rest.
* ``unmodelled``: a return although the map predicts nothing within range (a peer, clutter, or a
  large estimate error): the linearised model has no slope there, so the reading is skipped.
* ``altitude``: the down ranger sets z (below); ``not_used``: the up ranger (logged only).

After the update the :class:`~companion.localisation.relocaliser.Relocaliser` (scan-window grid search and
lock-out recovery, ``EkfConfig.reloc``) may replace the pose and its covariance; see its module for why and how.

Altitude
--------
z comes from the down ranger over the map's surface under the estimate
(:class:`~companion.localisation.altitude.DownRangerAltitude`, ``alt_jump_m`` / ``alt_jump_persist``).

The figures measured with this filter and with the variants tried (drift models, noise floors, relocaliser
options), each with the command that measures it, are in docs/LOCALISATION.md.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field, fields

import numpy as np

from companion.frames import odometry_body_increment, wrap_pi
from companion.localisation.altitude import DownRangerAltitude
from companion.localisation.rangers import HORIZONTAL_RANGERS, RANGER_GEOMETRY, beam_dirs_enu, ranger_index
from companion.localisation.relocaliser import FLAT_KEYS, OdometrySample, Relocaliser, RelocaliserConfig
from companion.localisation.types import RangerInnovation, RangerUpdate
from companion.world.beams import MODEL_FAN, BeamFan

__all__ = ["EkfConfig", "RangerEkf"]

_H_IDX = HORIZONTAL_RANGERS
_UP, _DOWN = ranger_index("up"), ranger_index("down")
_N_STENCIL = 7  # nominal, +-x, +-y, +-yaw
_GAMMA = math.sqrt(3.0)  # central-difference step in standard deviations (optimal for Gaussians)
_Q_SCALE = math.sqrt(_GAMMA**2 - 1.0) / (2.0 * _GAMMA**2)


@dataclass(frozen=True)
class EkfConfig:
    r"""Tuning of :class:`RangerEkf` (paper defaults where the paper gives one).

    Attributes
    ----------
    odom_drift_sigma_m : float
        Odometry x, y drift in flight, m/sqrt(s) (paper: 0.2 m per 1 s manoeuvre): the long-run
        diffusion of the position error, :math:`\mathrm{Var}\,e(T) \to s_p^2 T`.
    odom_drift_yaw_sigma_deg : float
        Odometry yaw drift in flight, deg/sqrt(s) (paper: 5 deg per manoeuvre), likewise.
    drift_tau_s : float
        Correlation time of the drift *rate* (Gauss-Markov state of the filter), s. The rate's
        stationary standard deviation is :math:`s_p / \sqrt{2\tau}` (m/s), so that the diffusion
        stays :math:`s_p^2`; 0.5 s (default) matches a rate redrawn every second (0.2 m/s). 0 is
        the white random walk :math:`Q = s_p^2\,dt` with the rate states unused (measured worse in
        closed loop, docs/LOCALISATION.md).
    drift_white_frac : float
        White-noise floor on x, y, yaw as a fraction of the diffusion (model mismatch of the
        Gauss-Markov approximation), :math:`Q_{white} = f\,s_p^2\,dt`.
    ground_drift_sigma_m, ground_drift_yaw_sigma_deg : float
        The same on the ground (default 0: odometry does not drift standing still).
    initial_sigma_m : float
        Initial x, y standard deviation, m (paper: 0.5).
    initial_yaw_sigma_deg : float
        Initial yaw standard deviation, deg.
    ranger_sigma_m : float
        Ranger noise standard deviation used in R, m (sensor noise plus model error).
    ranger_max_m : float
        Ranger maximum range, m: a reading at or beyond it means "nothing within range".
    beam : BeamFan
        The rangers' field of view in the range model (the sensor's: the nearest return over it).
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
    reloc : RelocaliserConfig
        The scan-window relocaliser and the lock-out recovery (:mod:`companion.localisation.relocaliser`).
        The flat names of its fields (``reloc``, ``reloc_window``, ``lockout_sets``, ...), as this
        configuration had them before the relocaliser got its own, are read by :meth:`from_flat`.
    """

    odom_drift_sigma_m: float = 0.2
    odom_drift_yaw_sigma_deg: float = 5.0
    drift_tau_s: float = 0.5
    drift_white_frac: float = 0.3
    ground_drift_sigma_m: float = 0.0
    ground_drift_yaw_sigma_deg: float = 0.0
    initial_sigma_m: float = 0.5
    initial_yaw_sigma_deg: float = 3.0
    ranger_sigma_m: float = 0.03
    ranger_max_m: float = 4.0
    beam: BeamFan = MODEL_FAN
    max_range_sigma_m: float = 0.3
    gate_sigma: float = 3.0
    jac_step_m: float = 0.01
    jac_step_yaw_deg: float = 0.2
    edge_tol_m: float = 0.5
    max_incidence_deg: float = 60.0
    second_order: bool = True
    alt_jump_m: float = 0.3
    alt_jump_persist: int = 5
    reloc: RelocaliserConfig = field(default_factory=RelocaliserConfig)

    @classmethod
    def from_flat(cls, **values: object) -> EkfConfig:
        """An EkfConfig from flat field names: the filter's own, and the relocaliser's as ``reloc`` (enabled),
        ``reloc_<field>`` and ``lockout_<field>`` (:data:`~companion.localisation.relocaliser.FLAT_KEYS`).

        Raises
        ------
        TypeError
            For a name that is neither.
        """
        reloc = {FLAT_KEYS[k]: v for k, v in values.items() if k in FLAT_KEYS}
        own = {k: v for k, v in values.items() if k not in FLAT_KEYS}
        return cls(**own, reloc=RelocaliserConfig(**reloc))  # type: ignore[arg-type]

    def flat(self) -> dict[str, object]:
        """Every field by its flat name (the inverse of :meth:`from_flat`)."""
        out: dict[str, object] = {f.name: getattr(self, f.name) for f in fields(self) if f.name != "reloc"}
        out.update((k, getattr(self.reloc, name)) for k, name in FLAT_KEYS.items())
        return out


class _OdometryEKF:
    """The extended Kalman filter's state, with the nonlinear odometry motion model.

    State ``x`` (6, 1) = (x, y, yaw, b_x, b_y, b_yaw), covariance ``P`` (6, 6); ``F`` and ``Q`` (6, 6) are
    set before each :meth:`predict`. ``u`` = (f_m, r_m, dpsi_ned_rad, g_xy_s, g_yaw_s, phi_xy, phi_yaw):
    body-frame increment, odometry yaw increment, and the Gauss-Markov transition of the drift rates (see
    :func:`_markov_blocks`).

    ``predict`` and ``update`` are the equations and the arithmetic of filterpy's ``ExtendedKalmanFilter``,
    written here because filterpy's ``kalman`` package loads ``scipy.stats``: 45 MB of resident memory in every
    companion for two methods.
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

    Implements :class:`~companion.localisation.types.Localiser`. See the module docstring for the equations and
    rules; the relocaliser (:attr:`relocaliser`) runs after every ranger update when ``config.reloc.enabled``.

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
    relocaliser : Relocaliser
        The scan-window relocaliser and lock-out recovery of this filter (its window, triggers and counts).
    """

    def __init__(self, known_map: object, start_xy_m: Sequence[float], start_yaw_rad: float,
                 start_z_m: float = 0.0, config: EkfConfig | None = None) -> None:
        self.config = config or EkfConfig()
        self.known_map = known_map
        self._raycast = self.config.beam.bind(known_map.raycast_batch)  # type: ignore[attr-defined]
        self._ekf = _OdometryEKF()
        self.last_update: RangerUpdate | None = None
        self.n_range_updates = 0
        cfg = self.config
        self.relocaliser = Relocaliser(cfg.reloc, self._raycast, cfg.ranger_max_m, cfg.odom_drift_sigma_m,
                                       cfg.odom_drift_yaw_sigma_deg)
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
        self.altitude = DownRangerAltitude(self.known_map, cfg.ranger_max_m, cfg.alt_jump_m, cfg.alt_jump_persist,
                                           z_m)
        self._odom: OdometrySample | None = None
        self.relocaliser.reset()

    @property
    def pose(self) -> tuple[float, float, float, float]:
        """(x_m, y_m, z_m, yaw_rad), world ENU."""
        x = self._ekf.x
        return float(x[0, 0]), float(x[1, 0]), self.altitude.z_m, float(x[2, 0])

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
        sp, syaw = cfg.odom_drift_sigma_m, math.radians(cfg.odom_drift_yaw_sigma_deg)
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
        f, r, dpsi = odometry_body_increment(n0, e0, yaw0, float(odom_n_m), float(odom_e_m), float(odom_yaw_rad))
        yaw = float(self._ekf.x[2, 0])
        cm, sm = math.cos(yaw - 0.5 * dpsi), math.sin(yaw - 0.5 * dpsi)
        dx, dy = f * cm + r * sm, f * sm - r * cm
        ekf = self._ekf
        if not in_air:
            self._reset_drift()
        ekf.F, ekf.Q, g_xy, g_yaw, phi_xy, phi_yaw = self._process_model(dt, dx, dy, in_air)
        ekf.predict(np.array([f, r, dpsi, g_xy, g_yaw, phi_xy, phi_yaw]))  # x = f(x, u);  P = F P F^T + Q
        if odom_d_m is not None and d0 is not None:
            self.altitude.z_m -= float(odom_d_m) - d0

    def _process_model(self, dt: float, dx: float, dy: float, in_air: bool
                       ) -> tuple[np.ndarray, np.ndarray, float, float, float, float]:
        """F, Q of one odometry step and the rate transition (g_xy, g_yaw, phi_xy, phi_yaw) (module docstring)."""
        cfg = self.config
        q = np.zeros((6, 6))
        if in_air and cfg.drift_tau_s > 0.0:
            # drift rates b (Gauss-Markov, tau): e' = e - g b + w_e,  b' = phi b + w_b  (see _markov_blocks)
            d_xy = cfg.odom_drift_sigma_m**2
            d_yaw = math.radians(cfg.odom_drift_yaw_sigma_deg) ** 2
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
                sp, syaw = cfg.odom_drift_sigma_m, math.radians(cfg.odom_drift_yaw_sigma_deg)
            else:
                sp, syaw = cfg.ground_drift_sigma_m, math.radians(cfg.ground_drift_yaw_sigma_deg)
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
        max_r = cfg.ranger_max_m
        extra = beam_dirs_enu(roll_rad, pitch_rad, float(x0[2]))[0]
        # --- one batched ray cast: 7 stencil rays per horizontal ranger + the up and down beams
        sqrt_p = self._stencil_sqrt(ekf.P[:3, :3])
        stencil, rays = self._cast_stencil(x0[None, :], sqrt_p, roll_rad, pitch_rad,
                                           extra=np.stack([extra[_UP], extra[_DOWN]]))
        stencil = stencil[0]
        sqrt_p_inv = np.linalg.inv(sqrt_p)

        innovations: list[RangerInnovation | None] = [None] * 6
        r_var = cfg.ranger_sigma_m**2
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
        innovations[_DOWN] = self.altitude.update(float(ekf.x[0, 0]), float(ekf.x[1, 0]), float(z[_DOWN]),
                                                  float(rays[1]), roll_rad, pitch_rad)
        z_m = self.altitude.z_m
        relocalised = self.relocaliser.after_update(ekf.x, ekf.P, self._odom, z_m, z, roll_rad, pitch_rad,
                                                    innovations) if cfg.reloc.enabled else False
        rec = RangerUpdate(float(t_s), tuple(innovations), ekf.x[:3, 0].copy(), z_m,  # type: ignore[arg-type]
                           ekf.P[:3, :3].copy(), relocalised)
        self.last_update = rec
        return rec

    def relocalise(self, wide: bool = False) -> bool:
        """Run the relocaliser's search now (:meth:`Relocaliser.relocalise`); True when the estimate was replaced."""
        return self.relocaliser.relocalise(self._ekf.x, self._ekf.P, self._odom, self.altitude.z_m, wide=wide)

    @property
    def n_relocalised(self) -> int:
        """Estimates the relocaliser replaced so far."""
        return self.relocaliser.n_relocalised

    @property
    def n_reloc_searches(self) -> int:
        """Relocaliser searches run so far."""
        return self.relocaliser.n_searches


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
        o[..., 2] = self.altitude.z_m
        directions[:n_st] = dirs.transpose(0, 2, 1, 3).reshape(-1, 3)
        if n_extra:
            origins[n_st:] = (poses[0, 0], poses[0, 1], self.altitude.z_m)
            directions[n_st:] = extra
        rays = self._raycast(origins, directions, self.config.ranger_max_m)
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
        r_var = cfg.ranger_sigma_m**2
        grazing2 = 1.0 / math.cos(math.radians(cfg.max_incidence_deg)) ** 2
        out = np.empty(yaws.size)
        for c in range(yaws.size):
            p = p0.copy()
            for r in stencil[c]:
                if r[0] >= cfg.ranger_max_m - 1e-6:
                    continue
                h, nonlin_var = _divided_differences(r, sqrt_p_inv)
                if h[0] ** 2 + h[1] ** 2 > grazing2 or nonlin_var > cfg.edge_tol_m**2:
                    continue
                ph = p @ h
                p -= np.outer(ph, ph) / (float(h @ ph) + r_var + nonlin_var)
            out[c] = p[0, 0] + p[1, 1] + yaw_lever_m**2 * p[2, 2]
        return out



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

