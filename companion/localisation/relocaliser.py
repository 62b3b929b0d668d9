r"""Scan-window relocaliser and lock-out recovery of the map-based EKF (:class:`~companion.localisation.RangerEkf`).

Why
---
After a stretch of open space (no structure within the 4 m range) the EKF's estimate is tenths of a metre and
several degrees off; the stencil straddles edges (``edge``), the gate rejects the true readings or a pillar
reading is associated with the wrong face, and the filter locks onto a wrong pose. Linearised updates cannot
leave such a wrong basin. Two remedies, run by the filter after every ranger set
(:meth:`Relocaliser.after_update`):

* while the position sigma exceeds ``sigma_m`` (or yaw ``yaw_sigma_deg``), or after a set with
  ``bad_readings`` rejected readings, a bounded coarse-to-fine grid search of (x, y, yaw)
  (:meth:`Relocaliser.relocalise`) scores the last ``window`` ranger sets (chained by odometry) against the map
  with a robust truncated-quadratic score plus the prior, the odometry yaw's drift rate over the window
  optionally profiled out in the fine stage; a unique, clearly better hypothesis replaces the estimate;
* lock-out: ``lockout_sets`` consecutive sets with rejected readings multiply P by ``lockout_inflate``.

The relocaliser replaces the estimate often; most jumps help, a few are wrong. Guards against the wrong ones:
a large jump (beyond ``confirm_mahal`` under P) must be found again by the next search (a look-alike rarely
persists, :meth:`Relocaliser._confirmed`), and the scan score's residual scale ``robust_m`` is 0.1 m, not the
rangers' 1 cm, so that the prior keeps a say (the chained window is itself uncertain by 0.1-0.3 m: 0.2 m/sqrt(s)
and 5 deg/sqrt(s) of odometry drift over its 1 s). The figures behind these choices (how often it jumps, how
many jumps are wrong, each tried variant) are in docs/LOCALISATION.md.

The relocaliser holds the window and its triggers; the filter's state (x (6, 1), P (6, 6)) is handed to it and
changed in place: a relocalisation replaces the pose and its covariance, keeps the drift rates and their
variance, and zeroes their cross-covariance with the replaced pose.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, fields

import numpy as np

from companion.frames import odometry_body_increment, wrap_pi
from companion.localisation.rangers import HORIZONTAL_RANGERS, beam_dirs_enu
from companion.localisation.types import RangerInnovation

__all__ = ["FLAT_KEYS", "Relocaliser", "RelocaliserConfig"]

#: One odometry sample as the filter keeps it: (t_s, n_m, e_m, yaw_ned_rad, d_m or None).
OdometrySample = tuple[float, float, float, float, float | None]


@dataclass(frozen=True)
class RelocaliserConfig:
    r"""Tuning of :class:`Relocaliser` (``EkfConfig.reloc``).

    Flat names (``EkfConfig.from_flat``, ``benchmarks.bench_ekf --ekf``): ``reloc`` for ``enabled``,
    ``lockout_*`` as they are, ``reloc_<field>`` for every other field (see :data:`FLAT_KEYS`).

    Attributes
    ----------
    enabled : bool
        Run the relocaliser after every ranger set (flat name ``reloc``).
    window : int
        Ranger sets in the window (the latest one included), chained by odometry.
    sigma_m, yaw_sigma_deg : float
        The search runs while the largest x, y standard deviation or the yaw standard deviation exceeds these,
        or after a set with ``bad_readings`` gated / unexplained readings.
    every : int
        Run it at most every this many ranger sets.
    bad_readings : int
        Gated, edge or unmodelled horizontal readings in one set that also trigger a search.
    span_sigma : float
        Half-width of the search box in standard deviations of P (clipped to ``span_m`` / ``span_yaw_deg``).
    span_m, span_yaw_deg : tuple of float, length 2
        Smallest and largest half-width of the search box, m / deg.
    robust_m, cap_m : float
        Residual scale and truncation of the robust (truncated quadratic) scan score, m. The scale is 0.1 m, not
        the rangers' noise: the window's residuals are dominated by the odometry chaining and are correlated
        between beams, so a smaller scale lets the window overrule the prior (runaway chains of relocalisations;
        docs/LOCALISATION.md).
    margin : float
        The best hypothesis replaces the estimate only if its score is lower than the estimate's by this much
        (units of chi-square).
    cov_scale : float
        Factor on the relocalised covariance (the window's odometry chaining drifts too).
    chain_frac : float
        Residual variance of set k of the window grows by this fraction of the odometry's drift over its age
        tau_k, :math:`s^2 + f\,\tau_k (s_p^2 + r^2 s_\psi^2)` (r the reading). Default 0 (at 1 the down-weighted
        window no longer re-localises decisively; docs/LOCALISATION.md).
    rate_steps, rate_sigmas : int, float
        The fine search profiles out the odometry yaw's drift rate over the window: ``rate_steps`` rates evenly
        over +-``rate_sigmas`` :math:`s_\psi` (per second), each with its prior (b / s_psi)^2; 1 (default) = no
        rate (the window chained by the raw odometry yaw).
    confirm_mahal, confirm_s, confirm_tol : float, float, tuple of float
        Two-search confirmation of large jumps (see :meth:`Relocaliser._confirmed`): a jump longer than
        ``confirm_mahal`` (Mahalanobis, under P) is only taken when the next search within ``confirm_s``
        seconds finds it again, to within two fine steps or ``confirm_tol`` (m, deg).
    lockout_sets, lockout_inflate, lockout_max_sigma_m : int, float, float
        Lock-out recovery: after ``lockout_sets`` consecutive sets with ``bad_readings`` rejected readings,
        P (x, y, yaw) is multiplied by ``lockout_inflate`` (while the position standard deviation is below
        ``lockout_max_sigma_m``), which widens the gate and the search box.
    """

    enabled: bool = True
    window: int = 10
    sigma_m: float = 0.2
    yaw_sigma_deg: float = 6.0
    every: int = 2
    bad_readings: int = 2
    span_sigma: float = 3.0
    span_m: tuple[float, float] = (0.1, 1.2)
    span_yaw_deg: tuple[float, float] = (3.0, 25.0)
    robust_m: float = 0.1
    cap_m: float = 0.25
    margin: float = 9.0
    cov_scale: float = 1.0
    chain_frac: float = 0.0
    rate_steps: int = 1
    confirm_mahal: float = 2.0
    confirm_s: float = 0.5
    confirm_tol: tuple[float, float] = (0.1, 2.0)
    rate_sigmas: float = 1.0
    lockout_sets: int = 3
    lockout_inflate: float = 4.0
    lockout_max_sigma_m: float = 1.0


def _flat_key(name: str) -> str:
    if name == "enabled":
        return "reloc"
    return name if name.startswith("lockout_") else f"reloc_{name}"


#: Flat name (as the EKF's configuration had them before the split: ``reloc``, ``reloc_window``,
#: ``lockout_sets``, ...) -> :class:`RelocaliserConfig` field.
FLAT_KEYS: dict[str, str] = {_flat_key(f.name): f.name for f in fields(RelocaliserConfig)}


class Relocaliser:
    """The scan window, its triggers, the grid search and the lock-out of one filter.

    Parameters
    ----------
    config : RelocaliserConfig
    raycast : callable
        ``raycast_batch(origins_m (N, 3), directions (N, 3), max_range_m) -> (N,)`` of the known map, world ENU.
    ranger_max_m : float
        Ranger maximum range, m.
    odom_drift_sigma_m, odom_drift_yaw_sigma_deg : float
        The odometry's drift in flight (the filter's): the chain variance and the yaw-rate prior.

    Attributes
    ----------
    n_relocalised, n_searches : int
        Estimates replaced and searches run so far.
    """

    def __init__(self, config: RelocaliserConfig, raycast: Callable[[np.ndarray, np.ndarray, float], np.ndarray],
                 ranger_max_m: float, odom_drift_sigma_m: float, odom_drift_yaw_sigma_deg: float) -> None:
        self.config = config
        self._raycast = raycast
        self._ranger_max_m = ranger_max_m
        self._sp = odom_drift_sigma_m
        self._syaw = math.radians(odom_drift_yaw_sigma_deg)
        self.n_relocalised = 0
        self.n_searches = 0
        self.reset()

    def reset(self) -> None:
        """Forget the window, the trigger counts and a held candidate (the filter restarted)."""
        self._window: list[tuple[float, float, float, float, float, float, np.ndarray]] = []
        self._sets_since_reloc = 0
        self._bad_run = 0
        self._candidate: tuple[np.ndarray, OdometrySample] | None = None

    def after_update(self, x: np.ndarray, p_full: np.ndarray, odom: OdometrySample | None, z_m: float,
                     ranges_m: np.ndarray, roll_rad: float, pitch_rad: float,
                     innovations: Sequence[RangerInnovation | None]) -> bool:
        """Push a ranger set into the window, apply the lock-out and run :meth:`relocalise` when a trigger holds.

        Parameters
        ----------
        x, p_full : ndarray, shape (6, 1) and (6, 6)
            The filter's state and covariance, changed in place.
        odom : tuple or None
            The filter's latest odometry sample (t_s, n_m, e_m, yaw_ned_rad, d_m), None before the first.
        z_m : float
            The filter's altitude, m.
        ranges_m : ndarray, shape (6,)
            The set's readings (order of the ranger table), metres.
        roll_rad, pitch_rad : float
            Attitude of the set, radians.
        innovations : sequence of RangerInnovation, length 6
            What the filter's update did with each reading.

        Returns
        -------
        bool
            True when the estimate was replaced.
        """
        cfg = self.config
        t, n, e, yo = (0.0, 0.0, 0.0, 0.0) if odom is None else (odom[0], odom[1], odom[2], odom[3])
        h_ranges = ranges_m[HORIZONTAL_RANGERS].astype(float)
        self._window.append((t, n, e, yo, float(roll_rad), float(pitch_rad), h_ranges))
        del self._window[:-cfg.window]
        self._sets_since_reloc += 1
        bad = sum(1 for i in HORIZONTAL_RANGERS if innovations[i] is not None
                  and innovations[i].status in ("gated", "edge", "unmodelled"))  # type: ignore[union-attr]
        lost = bad >= cfg.bad_readings
        # lock-out: the gate keeps rejecting what the map explains at another pose -> widen P
        self._bad_run = self._bad_run + 1 if lost else 0
        p = p_full[:3, :3]
        if self._bad_run >= cfg.lockout_sets and p[0, 0] + p[1, 1] < 2.0 * cfg.lockout_max_sigma_m**2:
            p_full[:3, :3] *= cfg.lockout_inflate
            self._bad_run = 0
        p = p_full[:3, :3]
        sd_pos = math.sqrt(float(np.linalg.eigvalsh(p[:2, :2])[-1]))
        if not (lost or sd_pos > cfg.sigma_m or p[2, 2] > math.radians(cfg.yaw_sigma_deg) ** 2):
            return False
        if self._sets_since_reloc < cfg.every or len(self._window) < min(2, cfg.window):
            return False
        self._sets_since_reloc = 0
        return self.relocalise(x, p_full, odom, z_m, wide=lost)

    def relocalise(self, x: np.ndarray, p_full: np.ndarray, odom: OdometrySample | None, z_m: float,
                   wide: bool = False) -> bool:
        r"""Bounded grid search of the pose against the scan window; replace the estimate if clearly better.

        The window holds the latest ``window`` ranger sets with the odometry sample at each; the set k's pose
        under a hypothesis :math:`h = (x, y, \psi)` for *now* is chained by the odometry's body-frame increment
        from set k to now (f_k, r_k, :math:`\Delta\psi_{o,k}`, as in the filter's predict)::

            psi_k = psi + dpsi_o,k,   p_k = (x, y) + R(psi) (f_k, -r_k)

        Every horizontal beam of every set is ray cast from every hypothesis (one batch) and scored with a
        truncated quadratic (robust to a peer or clutter in a beam), plus the prior::

            e     = z - h(p_k, psi_k)               (max-range reading vs a predicted wall: max - h;
                                                     a return where nothing is predicted: the cap c)
            J(h)  = sum min(e^2 / v_k, c^2 / s^2)  +  (h - x)^T P^-1 (h - x),   v_k = s^2 (+ chain drift, see
                                                                      ``chain_frac``)

        The search is coarse to fine: a 5 x 5 x 5 grid over +-``span_sigma`` standard deviations (clipped to
        ``span_m`` / ``span_yaw_deg``; ``wide``: 7 x 7 x 7 and at least 0.4 m / 8 deg, for a filter locked out
        by its own gate), then a 3 x 3 x 3 grid of half the step around the best. The best must be unique (every
        coarse hypothesis more than 1.5 steps from it scores worse by ``margin``: no jump to a look-alike
        place), and if :math:`J(x) - J(h^*) >` ``margin`` the estimate becomes :math:`h^*` and P the spread of
        the fine grid's weights :math:`w \propto \exp(-J / 2)` plus the fine step squared per axis (the
        drift-rate states are kept, their cross-covariance with the pose zeroed).

        Drift rate in the window: the odometry yaw drifts at a rate b (NED, rad/s; the harness holds it for a
        second, 5 deg/s standard deviation), so the chained yaw of a set of age tau_k is off by b tau_k -- about
        4 deg for the oldest set at 1 sigma, 0.3 m at 4 m. The fine stage scores every fine hypothesis with
        ``rate_steps`` rates and keeps the best (profile over the nuisance b)::

            psi_k = psi - dpsi_o,k - b tau_k,   J'(h) = min_b [ J(h; b) + (b / s_psi)^2 ]

        and the estimate's own score is profiled alike, so that the extra freedom does not favour a jump.

        Parameters
        ----------
        x, p_full : ndarray, shape (6, 1) and (6, 6)
            The filter's state and covariance, changed in place.
        odom : tuple or None
            The filter's latest odometry sample (for the confirmation).
        z_m : float
            The filter's altitude, m (the height of every cast ray).
        wide : bool
            Search at least +-0.4 m and +-8 deg.

        Returns
        -------
        bool
            True when the estimate was replaced.
        """
        cfg = self.config
        if not self._window:
            return False
        self.n_searches += 1
        x0 = x[:3, 0].copy()
        p = p_full[:3, :3].copy()
        p_inv = np.linalg.inv(p + np.diag([1e-6, 1e-6, 1e-8]))
        sd = np.sqrt(np.diag(p))
        lo_m, hi_m = cfg.span_m
        lo_y, hi_y = (math.radians(a) for a in cfg.span_yaw_deg)
        if wide:
            lo_m, lo_y = max(lo_m, 0.4), max(lo_y, math.radians(8.0))
        span = np.array([np.clip(cfg.span_sigma * sd[0], lo_m, hi_m),
                         np.clip(cfg.span_sigma * sd[1], lo_m, hi_m),
                         np.clip(cfg.span_sigma * sd[2], lo_y, hi_y)])
        n_c = 7 if wide else 5
        g = np.linspace(-1.0, 1.0, n_c)
        offs = np.stack(np.meshgrid(g, g, g, indexing="ij"), axis=-1).reshape(-1, 3) * span
        cost = self._scan_cost(x0 + offs, x0, p_inv, z_m)
        c0 = float(cost[len(offs) // 2])  # the centre of the odd grid: the estimate itself
        kb = int(np.argmin(cost))
        best = offs[kb]
        coarse_step = 2.0 * span / (n_c - 1)
        # unique: every coarse hypothesis more than 1.5 steps away from the best scores clearly worse
        far = np.max(np.abs(offs - best) / coarse_step, axis=1) > 1.5
        if far.any() and float(cost[far].min()) - float(cost[kb]) <= cfg.margin:
            return False
        step = coarse_step / 2.0
        g3 = np.linspace(-1.0, 1.0, 3)
        fine = best + np.stack(np.meshgrid(g3, g3, g3, indexing="ij"), axis=-1).reshape(-1, 3) * step
        rates = self._rate_grid()
        if rates.size > 1:
            # the window's yaw-drift rate as a fourth, nuisance dimension (profiled out): fine x rates
            nf = len(fine)
            cost_f = self._scan_cost(np.repeat(x0 + fine, rates.size, axis=0), x0, p_inv, z_m,
                                     np.tile(rates, nf)).reshape(nf, rates.size).min(axis=1)
            c0 = min(c0, float(self._scan_cost(np.repeat(x0[None, :], rates.size, axis=0), x0, p_inv, z_m,
                                               rates).min()))
        else:
            cost_f = self._scan_cost(x0 + fine, x0, p_inv, z_m)
        k = int(np.argmin(cost_f))
        if c0 - float(cost_f[k]) <= cfg.margin:
            return False
        if not self._confirmed(x0 + fine[k], fine[k], p_inv, step, odom):
            return False
        w = np.exp(-0.5 * (cost_f - cost_f[k]))
        w /= w.sum()
        mean = w @ fine
        d = fine - mean
        cov = cfg.cov_scale * ((d * w[:, None]).T @ d + np.diag(step**2))
        x[:3, 0] = x0 + fine[k]
        x[2, 0] = wrap_pi(float(x[2, 0]))
        p_full[:3, :3] = cov
        p_full[:3, 3:] = 0.0  # the rates are kept, their correlation with the replaced pose is not
        p_full[3:, :3] = 0.0
        self.n_relocalised += 1
        return True

    def _confirmed(self, new: np.ndarray, jump: np.ndarray, p_inv: np.ndarray, step: np.ndarray,
                   odom: OdometrySample | None) -> bool:
        r"""Two-search confirmation of a large jump (a look-alike or a window chain error rarely persists).

        A jump with Mahalanobis length :math:`\sqrt{\delta^T P^{-1} \delta}` up to ``confirm_mahal`` is taken at
        once. A longer one is held as a candidate (pose and odometry sample); it is taken when the next search,
        within ``confirm_s``, finds its best within two fine steps (at least ``confirm_tol``) of the candidate
        carried forward by the odometry increment since then (the predict's motion model)::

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
        odom : tuple or None
            The filter's latest odometry sample.

        Returns
        -------
        bool
            True when the jump may be taken now.
        """
        cfg = self.config
        o = odom
        if float(jump @ p_inv @ jump) <= cfg.confirm_mahal**2 or o is None:
            self._candidate = None
            return True
        cand, self._candidate = self._candidate, (new.copy(), o)
        if cand is None or o[0] - cand[1][0] > cfg.confirm_s:
            return False
        (cx, cy, cpsi), (_, n0, e0, y0, _) = cand[0], cand[1]
        f, r, dpsi = odometry_body_increment(n0, e0, y0, o[1], o[2], o[3])
        pm = cpsi - 0.5 * dpsi
        carried = np.array([cx + f * math.cos(pm) + r * math.sin(pm), cy + f * math.sin(pm) - r * math.cos(pm),
                            cpsi - dpsi])
        d = new - carried
        d[2] = wrap_pi(float(d[2]))
        tol_m, tol_yaw = cfg.confirm_tol
        if (math.hypot(d[0], d[1]) <= max(2.0 * float(max(step[0], step[1])), tol_m)
                and abs(d[2]) <= max(2.0 * float(step[2]), math.radians(tol_yaw))):
            self._candidate = None
            return True
        return False

    def _rate_grid(self) -> np.ndarray:
        """Yaw-drift rates tried in the fine search, rad/s (NED, the odometry yaw's error rate), shape (R,)."""
        cfg = self.config
        n = cfg.rate_steps
        if n <= 1:
            return np.zeros(1)
        return np.linspace(-1.0, 1.0, n) * cfg.rate_sigmas * self._syaw

    def _scan_cost(self, hyps: np.ndarray, x0: np.ndarray, p_inv: np.ndarray, z_m: float,
                   rates: np.ndarray | None = None) -> np.ndarray:
        """Robust scan score J(h) of :meth:`relocalise` for hypotheses (H, 3); returns (H,).

        ``z_m``: the height of every cast ray, m. ``rates`` (H,), rad/s: the odometry yaw's drift rate b over the
        window per hypothesis (set k at age tau_k then has psi_k = psi - dpsi_o,k - b tau_k), with its prior
        (b / sigma_b)^2 added.
        """
        cfg = self.config
        win = self._window
        t_now, n_now, e_now, yo_now = win[-1][0], win[-1][1], win[-1][2], win[-1][3]
        c, s = math.cos(yo_now), math.sin(yo_now)
        nh, nw, nb = len(hyps), len(win), HORIZONTAL_RANGERS.size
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
            dirs[:, k] = beam_dirs_enu(roll, pitch, yaw_k)[:, HORIZONTAL_RANGERS]
        origins[..., 2] = z_m
        max_r = self._ranger_max_m
        pred = self._raycast(origins.reshape(-1, 3), dirs.reshape(-1, 3), max_r).reshape(nh, nw, nb)
        meas = np.stack([w[6] for w in win])[None, :, :]
        m_max = meas >= max_r - 1e-6
        p_max = pred >= max_r - 1e-6
        cap = cfg.cap_m
        err = np.where(m_max, max_r - pred, meas - pred)
        err = np.where(m_max & p_max, 0.0, np.where(~m_max & p_max, cap, err))
        err = np.where(np.isfinite(meas), err, 0.0)
        # residual variance of set k: the ranger scale plus the odometry chain's drift over its age tau_k
        age = np.array([max(t_now - w[0], 0.0) for w in win])[None, :, None]
        lever = np.where(np.isfinite(meas), np.minimum(meas, max_r), 0.0)
        sp2 = self._sp**2
        syaw2 = self._syaw ** 2
        var = cfg.robust_m**2 + cfg.chain_frac * age * (sp2 + lever * lever * syaw2)
        kappa2 = (cap / cfg.robust_m) ** 2
        scan = np.minimum(err * err / var, kappa2).sum(axis=(1, 2))
        d = hyps - x0
        d[:, 2] = wrap_pi(d[:, 2])
        prior = np.einsum("ni,ij,nj->n", d, p_inv, d)
        if rates is not None:
            prior = prior + (rates / self._syaw) ** 2
        return scan + prior
