r"""Monte Carlo localisation: the odometry's drift tracked by particles scored on the rangers against the map.

Why beside the EKF: the four horizontal beams see one point each, and in a pillar hall or beside a door many
poses explain a few readings alike. The EKF linearises at one pose, so a reading associated with the wrong face
pulls it confidently to the wrong place (docs/LOCALISATION.md). Particles keep every pose that explains the
readings, and their spread is the estimate's real uncertainty, which the planner and the reflex's margins read.

State of particle j: :math:`(x_j, y_j, \psi_j, b_{x,j}, b_{y,j}, b_{\psi,j})`, world ENU, the last three the
odometry's drift rates (m/s, rad/s), as in :class:`~companion.localisation.ekf.RangerEkf`.

Predict (odometry increment (f, r, dpsi_o) in the odometry's own body frame, as the EKF)::

    psi_bar = psi_j - dpsi_o / 2
    x_j  += f cos(psi_bar) + r sin(psi_bar) - b_x,j dt + w_x
    y_j  += f sin(psi_bar) - r cos(psi_bar) - b_y,j dt + w_y
    psi_j += -dpsi_o - b_psi,j dt + w_psi
    b_j   = phi b_j + sqrt(1 - phi^2) sigma_b n,   phi = exp(-dt / tau),  sigma_b^2 = s^2 / (2 tau)

with white w of variance ``white_frac`` s^2 dt (s the configured drift per sqrt(s)); in the air only.

Update (each horizontal ranger i with a reading z_i; h_ij the range cast from particle j: the nearest return
over the ranger's field of view, ``beam``, as the sensor reads it (:class:`~companion.world.BeamFan`))::

    z_i <  max:  l_ij = exp(-(z_i - h_ij)^2 / (2 sigma_hit^2)) + eps_short [z_i < h_ij] + eps_rand
    z_i >= max:  l_ij = 1 if h_ij >= max else eps_rand + exp(-(max - h_ij)^2 / (2 sigma_max^2))
    w_j <- w_j prod_i l_ij

then the weights are normalised; when the effective sample size 1 / sum w_j^2 falls below ``resample_frac`` N
the particles are resampled (systematic) and roughened by ``jitter_m`` / ``jitter_yaw_deg``.

Recovery (augmented MCL, Thrun et al., *Probabilistic Robotics*, Table 8.3): the readings' mean likelihood
under the prior weights, ``w_avg = sum_j w_j prod_i l_ij`` (about 1 when the cloud explains them), feeds a slow
and a fast average::

    w_slow += a_slow (w_avg - w_slow)        w_fast += a_fast (w_avg - w_fast)
    n_inject = N min(inject_max_frac, max(0, 1 - w_fast / (k max(w_slow, w_min))))      k = recovery_ratio

When the readings suddenly fit the cloud much worse than they used to (by more than ``k``; a change of view
alone moves ``w_avg`` by less) (the true pose has left it: a wrong face
taken for the right one, a yaw lost in a turn), or fit them badly whatever they did before (``w_fast`` below
``recovery_w_min``: a cloud that converged on a wrong pose at take-off has no better past; with four beams on
walls a cloud on the true pose scores about 0.4, one beam explained by none of its particles 0.1), the
particles are resampled and ``n_inject`` of them are
drawn afresh around the estimate (``inject_sigma_m``, ``inject_yaw_sigma_deg``, not over the whole map: the
odometry keeps the truth within a metre or two of it). They survive only if they explain the readings
better; the estimate's spread grows meanwhile, which the planner's margins read. eps_short takes a
return shorter than the map's (a peer, a person) as possible, eps_rand any other outlier, so that one odd beam
costs a particle a bounded log(eps) and never wipes out the true pose.

The pose is the weighted mean (yaw: the circular mean) and the covariance the weighted covariance of
(x, y, yaw - mean). The altitude comes from the down ranger, as in the EKF (:class:`DownRangerAltitude`).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from companion.frames import odometry_body_increment, wrap_pi
from companion.localisation.altitude import DownRangerAltitude
from companion.localisation.rangers import HORIZONTAL_RANGERS, RANGER_GEOMETRY, beam_dirs_enu, ranger_index
from companion.localisation.types import RangerInnovation, RangerUpdate
from companion.world.beams import MODEL_FAN, BeamFan

__all__ = ["MclConfig", "ParticleLocaliser"]

_H_IDX = HORIZONTAL_RANGERS
_UP, _DOWN = ranger_index("up"), ranger_index("down")


@dataclass(frozen=True)
class MclConfig:
    """Parameters of :class:`ParticleLocaliser` (units in the names)."""

    particles: int = 1000
    initial_sigma_m: float = 0.5
    initial_yaw_sigma_deg: float = 3.0
    odom_drift_sigma_m: float = 0.2
    odom_drift_yaw_sigma_deg: float = 5.0
    drift_tau_s: float = 0.5
    white_frac: float = 0.3
    sigma_hit_m: float = 0.1
    sigma_max_m: float = 0.3
    eps_short: float = 0.1
    eps_rand: float = 0.02
    ranger_max_m: float = 4.0
    beam: BeamFan = MODEL_FAN
    resample_frac: float = 0.5
    jitter_m: float = 0.01
    jitter_yaw_deg: float = 0.2
    alt_jump_m: float = 0.3
    alt_jump_persist: int = 5
    recovery_alpha_slow: float = 0.02
    recovery_alpha_fast: float = 0.2
    recovery_ratio: float = 0.5
    recovery_w_min: float = 0.02
    inject_max_frac: float = 0.1
    inject_sigma_m: float = 0.5
    inject_yaw_sigma_deg: float = 20.0
    seed: int = 0


class ParticleLocaliser:
    """Monte Carlo localisation against a known map (module docstring); a :class:`Localiser`.

    Parameters
    ----------
    known_map : KnownMap
        Ray casting (``raycast_batch``) and the free-space test of the altitude rule.
    start_xy_m : sequence of float, shape (2,)
        Where the UAV was placed, world ENU, m (the particles start around it).
    start_yaw_rad : float
    start_z_m : float
    config : MclConfig
    """

    def __init__(self, known_map: object, start_xy_m: Sequence[float], start_yaw_rad: float, start_z_m: float = 0.0,
                 config: MclConfig | None = None) -> None:
        self.config = cfg = config or MclConfig()
        self.known_map = known_map
        self._raycast = cfg.beam.bind(known_map.raycast_batch)  # type: ignore[attr-defined]
        self._rng = np.random.default_rng(cfg.seed)
        n = cfg.particles
        s, sy = cfg.initial_sigma_m, math.radians(cfg.initial_yaw_sigma_deg)
        p = np.empty((n, 6))
        p[:, 0] = start_xy_m[0] + s * self._rng.standard_normal(n)
        p[:, 1] = start_xy_m[1] + s * self._rng.standard_normal(n)
        p[:, 2] = start_yaw_rad + sy * self._rng.standard_normal(n)
        p[:, 3:] = 0.0
        self._p = p  # (N, 6): x, y, yaw, b_x, b_y, b_yaw
        self._w = np.full(n, 1.0 / n)
        self._alt = DownRangerAltitude(known_map, cfg.ranger_max_m, cfg.alt_jump_m, cfg.alt_jump_persist, start_z_m)
        self._odom: tuple[float, float, float, float, float | None] | None = None
        self._summary()
        self.last_update: RangerUpdate | None = None
        self.n_resamples = 0
        self.n_injected = 0
        self._w_slow = self._w_fast = math.nan  # recovery averages of the readings' mean likelihood

    # ---------------------------------------------------------------------------------- outputs
    def _summary(self) -> None:
        p, w = self._p, self._w
        c, s = float(w @ np.cos(p[:, 2])), float(w @ np.sin(p[:, 2]))
        yaw = math.atan2(s, c)
        d = np.column_stack([p[:, 0] - w @ p[:, 0], p[:, 1] - w @ p[:, 1], wrap_pi(p[:, 2] - yaw)])
        self._mean = np.array([float(w @ p[:, 0]), float(w @ p[:, 1]), yaw])
        self._cov = (d * w[:, None]).T @ d

    @property
    def pose(self) -> tuple[float, float, float, float]:
        """(x_m, y_m, z_m, yaw_rad), world ENU."""
        return float(self._mean[0]), float(self._mean[1]), self._alt.z_m, float(self._mean[2])

    @property
    def covariance(self) -> np.ndarray:
        """Weighted covariance of (x, y, yaw), shape (3, 3)."""
        return self._cov.copy()

    @property
    def drift_rate(self) -> np.ndarray:
        """Weighted mean odometry drift rate (b_x m/s, b_y m/s, b_yaw rad/s), world ENU, shape (3,)."""
        return self._w @ self._p[:, 3:]

    # ---------------------------------------------------------------------------------- predict
    def predict_odometry(self, t_s: float, odom_n_m: float, odom_e_m: float, odom_yaw_rad: float,
                         in_air: bool, odom_d_m: float | None = None) -> None:
        """Move every particle by the odometry increment since the previous sample (module docstring)."""
        prev = self._odom
        self._odom = (float(t_s), float(odom_n_m), float(odom_e_m), float(odom_yaw_rad),
                      None if odom_d_m is None else float(odom_d_m))
        if prev is None:
            return
        cfg = self.config
        t0, n0, e0, yaw0, d0 = prev
        dt = max(float(t_s) - t0, 0.0)
        f, r, dpsi = odometry_body_increment(n0, e0, yaw0, float(odom_n_m), float(odom_e_m), float(odom_yaw_rad))
        p = self._p
        psi_bar = p[:, 2] - 0.5 * dpsi
        cb, sb = np.cos(psi_bar), np.sin(psi_bar)
        p[:, 0] += f * cb + r * sb
        p[:, 1] += f * sb - r * cb
        p[:, 2] -= dpsi
        if in_air and dt > 0.0:
            sp, syaw = cfg.odom_drift_sigma_m, math.radians(cfg.odom_drift_yaw_sigma_deg)
            p[:, 0] -= p[:, 3] * dt
            p[:, 1] -= p[:, 4] * dt
            p[:, 2] -= p[:, 5] * dt
            n = len(p)
            white = math.sqrt(cfg.white_frac * dt)
            noise = self._rng.standard_normal((n, 6))
            p[:, 0] += white * sp * noise[:, 0]
            p[:, 1] += white * sp * noise[:, 1]
            p[:, 2] += white * syaw * noise[:, 2]
            phi = math.exp(-dt / cfg.drift_tau_s)
            q = math.sqrt(max(1.0 - phi * phi, 0.0) / (2.0 * cfg.drift_tau_s))
            p[:, 3:5] = phi * p[:, 3:5] + q * sp * noise[:, 3:5]
            p[:, 5] = phi * p[:, 5] + q * syaw * noise[:, 5]
        elif not in_air:
            p[:, 3:] = 0.0
        p[:, 2] = wrap_pi(p[:, 2])
        if odom_d_m is not None and d0 is not None:
            self._alt.z_m -= float(odom_d_m) - d0
        self._summary()

    # ---------------------------------------------------------------------------------- update
    def update_rangers(self, t_s: float, ranges_m: np.ndarray, roll_rad: float, pitch_rad: float) -> RangerUpdate:
        """Weight the particles by the horizontal rangers, resample when degenerate, then the altitude.

        Parameters
        ----------
        t_s : float
            Reading time, s.
        ranges_m : array_like, shape (6,)
            Ranges in the order of the ranger table, metres; nan for no fresh reading.
        roll_rad, pitch_rad : float
            Attitude, radians.
        """
        cfg = self.config
        z = np.asarray(ranges_m, dtype=float).reshape(6)
        p = self._p
        n, nh = len(p), _H_IDX.size
        z_alt = self._alt.z_m
        mean_before = self._mean.copy()
        dirs = beam_dirs_enu(roll_rad, pitch_rad, p[:, 2])  # (N, 6, 3)
        origins = np.empty((n * nh + 2, 3))
        origins[: n * nh, 0] = np.repeat(p[:, 0], nh)
        origins[: n * nh, 1] = np.repeat(p[:, 1], nh)
        origins[:, 2] = z_alt
        origins[n * nh:, :2] = mean_before[:2]
        directions = np.empty_like(origins)
        directions[: n * nh] = dirs[:, _H_IDX].reshape(-1, 3)
        extra = beam_dirs_enu(roll_rad, pitch_rad, float(mean_before[2]))[0]
        directions[n * nh] = extra[_UP]
        directions[n * nh + 1] = extra[_DOWN]
        rays = self._raycast(origins, directions, cfg.ranger_max_m)
        h = rays[: n * nh].reshape(n, nh)
        max_r = cfg.ranger_max_m - 1e-6
        log_w = np.log(np.maximum(self._w, 1e-300))
        innovations: list[RangerInnovation | None] = [None] * 6
        for k, i in enumerate(_H_IDX):
            name = RANGER_GEOMETRY[i].name
            meas = float(z[i])
            pred = float(self._w @ h[:, k])
            if not math.isfinite(meas):
                innovations[i] = RangerInnovation(name, meas, pred, math.nan, math.nan, math.nan, "not_used")
                continue
            hk = h[:, k]
            if meas >= max_r:
                like = np.where(hk >= max_r, 1.0,
                                cfg.eps_rand + np.exp(-0.5 * ((cfg.ranger_max_m - hk) / cfg.sigma_max_m) ** 2))
                status = "max_soft"
            else:
                like = (np.exp(-0.5 * ((meas - hk) / cfg.sigma_hit_m) ** 2) + cfg.eps_short * (meas < hk)
                        + cfg.eps_rand)
                status = "used"
            log_w += np.log(like)
            innovations[i] = RangerInnovation(name, meas, pred, meas - pred, math.nan, math.nan, status)
        top = float(log_w.max())
        w = np.exp(log_w - top)
        n_inject = self._recovery(math.exp(top) * float(w.sum()))  # sum_j w_j prod_i l_ij
        self._w = w / w.sum()
        if n_inject > 0 or 1.0 / float(self._w @ self._w) < cfg.resample_frac * n:
            self._resample(n_inject)
        self._summary()
        innovations[_UP] = RangerInnovation("up", float(z[_UP]), float(rays[-2]), float(z[_UP]) - float(rays[-2]),
                                            math.nan, math.nan, "not_used")
        innovations[_DOWN] = self._alt.update(float(self._mean[0]), float(self._mean[1]), float(z[_DOWN]),
                                              float(rays[-1]), roll_rad, pitch_rad)
        rec = RangerUpdate(float(t_s), tuple(innovations), self._mean.copy(), self._alt.z_m,  # type: ignore[arg-type]
                           self._cov.copy(), False)
        self.last_update = rec
        return rec

    def _recovery(self, w_avg: float) -> int:
        """Update the slow and fast averages with the readings' mean likelihood ``w_avg``; the particles to draw
        afresh (module docstring, Recovery)."""
        cfg = self.config
        if not math.isfinite(self._w_slow):
            self._w_slow = self._w_fast = w_avg
            return 0
        self._w_slow += cfg.recovery_alpha_slow * (w_avg - self._w_slow)
        self._w_fast += cfg.recovery_alpha_fast * (w_avg - self._w_fast)
        usual = cfg.recovery_ratio * max(self._w_slow, cfg.recovery_w_min)
        return int(min(cfg.inject_max_frac, max(0.0, 1.0 - self._w_fast / usual)) * len(self._p))

    def _resample(self, n_inject: int = 0) -> None:
        """Systematic resampling, then roughening; the last ``n_inject`` drawn afresh around the estimate."""
        cfg = self.config
        n = len(self._p)
        positions = (self._rng.random() + np.arange(n)) / n
        idx = np.minimum(np.searchsorted(np.cumsum(self._w), positions), n - 1)
        p = self._p[idx]
        jit = self._rng.standard_normal((n, 3))
        p[:, 0] += cfg.jitter_m * jit[:, 0]
        p[:, 1] += cfg.jitter_m * jit[:, 1]
        p[:, 2] += math.radians(cfg.jitter_yaw_deg) * jit[:, 2]
        if n_inject > 0:
            k = self._rng.choice(n, n_inject, replace=False)
            fresh = self._rng.standard_normal((n_inject, 3))
            p[k, 0] = self._mean[0] + cfg.inject_sigma_m * fresh[:, 0]
            p[k, 1] = self._mean[1] + cfg.inject_sigma_m * fresh[:, 1]
            p[k, 2] = wrap_pi(self._mean[2] + math.radians(cfg.inject_yaw_sigma_deg) * fresh[:, 2])
            self.n_injected += n_inject
        self._p = p
        self._w = np.full(n, 1.0 / n)
        self.n_resamples += 1
