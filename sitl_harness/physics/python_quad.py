"""Pure-Python reference backend: a flat-earth rigid-body 6-DOF in scalar float maths.

Same interface, parameters, motor lag and thrust map as :class:`~sitl_harness.physics.JSBSimQuad`;
it exists for CI without JSBSim and as an independent cross-check of the JSBSim model's units and
frames (the two agree to about a centimetre over a scripted flight).

Model (NED world, FRD body, CG origin)::

    m dv/dt   = R(q) F_b + F_drag + F_contact + m g e_d
    dp/dt     = v
    I dw/dt   = M_b - w x (I w)
    dq/dt     = 1/2 q (x) (0, w)

with ``F_b = (0, 0, -sum T_i)``, rotor moments ``r_i x (0, 0, -T_i) = (-y_i T_i, x_i T_i, 0)``, yaw
moment ``km sum dir_i T_i``, drag ``-(c1 + c2 |v|) v`` and, per foot below the floor, a vertical
spring-damper ``F_d = min(0, -(k depth + c v_d))`` (NED, push only) plus a viscous,
Coulomb-limited tangential friction ``F_t = -c_t v_t``, ``|F_t| <= mu |F_d|``.

Rotor thrusts and drag act with a one-step delay, exactly as in the JSBSim backend (where
``FGPropagate`` runs before the force models). Integration is semi-implicit (symplectic) Euler:
``v += a dt; p += v dt; w += dw dt`` and the
attitude is advanced with the exact exponential of the new body rate, then renormalised.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

from sitl_harness.physics.model import G_M_S2, MotorLag, QuadBackend, QuadParams, QuadState, make_state

DT_DEFAULT_S = 1.0 / 250.0
FRICTION_C_N_S_M = 50.0
"""Tangential (viscous) friction coefficient per foot [N/(m/s)], limited by ``mu`` times the load."""


class PurePythonQuad(QuadBackend):
    """Quadrotor physics in plain Python (flat earth, ``g = 9.80665``), same API as ``JSBSimQuad``.

    Parameters
    ----------
    params : QuadParams, optional
        Vehicle parameters.
    dt_s : float, optional
        Base step [s], default 1/250.
    """

    def __init__(self, params: QuadParams | None = None, dt_s: float = DT_DEFAULT_S) -> None:
        self.params = p = params if params is not None else QuadParams()
        self.dt_s = float(dt_s)
        self._m = p.mass_kg
        self._ixx, self._iyy, self._izz = p.inertia_kg_m2
        self._rotors = tuple((x, y) for x, y, _z in p.rotor_pos_frd_m)
        self._dirs = tuple(float(d) for d in p.rotor_dir)
        self._km = p.km_m
        self._c1 = p.drag_lin_n_s_m
        self._c2 = p.drag_quad_n_s2_m2
        self._feet = (*p.foot_pos_frd_m, *p.structure_pos_frd_m)
        self._k = p.contact_k_n_m
        self._c = p.contact_c_n_s_m
        self._mu = p.contact_mu
        self._near_floor_m = -(p.leg_height_m + p.frame_size_m)
        self.reset((0.0, 0.0, 0.0), 0.0)

    def reset(self, pos_ned_m: Sequence[float], yaw_rad: float) -> QuadState:
        """Stand the vehicle on the floor (spring equilibrium) under ``pos_ned_m[:2]``, heading ``yaw_rad``.

        Parameters
        ----------
        pos_ned_m : sequence of float, shape (2,) or (3,)
            North, east [m]; the down component is ignored (CG at
            ``-(leg_height_m - static_compression_m)``).
        yaw_rad : float
            Heading [rad].

        Returns
        -------
        QuadState
            Initial state at ``t_s = 0``.
        """
        p = self.params
        self._t = 0.0
        self._n = float(pos_ned_m[0])
        self._e = float(pos_ned_m[1])
        self._d = -(p.leg_height_m - p.static_compression_m)
        self._vn = self._ve = self._vd = 0.0
        self._qw = math.cos(0.5 * yaw_rad)
        self._qx = self._qy = 0.0
        self._qz = math.sin(0.5 * yaw_rad)
        if self._qw < 0.0:
            self._qw, self._qz = -self._qw, -self._qz
        self._p = self._q = self._r = 0.0
        self._lag = MotorLag(p, self.dt_s)
        self._stopped = False
        self._k_step = 0
        # forces latched in the previous step (one-step input delay, as JSBSim): rotor thrusts [N]
        # and drag [N, NED]
        self._t_lat = (0.0, 0.0, 0.0, 0.0)
        self._drag_lat = (0.0, 0.0, 0.0)
        g = G_M_S2
        self._state = self._make((0.0, 0.0, 0.0, 0.0), (0.0, 0.0, -g), True)
        return self._state

    def step(self, motor_cmd: Sequence[float]) -> QuadState:
        """Advance one base step.

        Parameters
        ----------
        motor_cmd : sequence of float, shape (4,)
            Normalised rotor commands in [0, 1], PX4 quad-X order (ignored after :meth:`stop`).

        Returns
        -------
        QuadState
            State at the end of the step.
        """
        dt = self.dt_s
        m = self._m
        t_new = (0.0, 0.0, 0.0, 0.0) if self._stopped else self._lag.update(motor_cmd)
        qw, qx, qy, qz = self._qw, self._qx, self._qy, self._qz
        wp, wq, wr = self._p, self._q, self._r
        vn, ve, vd = self._vn, self._ve, self._vd
        d = self._d
        # one-step input delay: act with the thrust and drag latched last step, latch the new ones
        # (drag from the velocity at the start of this step: F = -(c1 + c2 |v|) v)
        t0, t1, t2, t3 = self._t_lat
        dn_, de_, dd_ = self._drag_lat
        self._t_lat = t_new
        kd = -(self._c1 + self._c2 * math.sqrt(vn * vn + ve * ve + vd * vd))
        self._drag_lat = (kd * vn, kd * ve, kd * vd)

        # rotation matrix body -> NED, R = R(q)
        r11 = 1.0 - 2.0 * (qy * qy + qz * qz)
        r12 = 2.0 * (qx * qy - qw * qz)
        r13 = 2.0 * (qx * qz + qw * qy)
        r21 = 2.0 * (qx * qy + qw * qz)
        r22 = 1.0 - 2.0 * (qx * qx + qz * qz)
        r23 = 2.0 * (qy * qz - qw * qx)
        r31 = 2.0 * (qx * qz - qw * qy)
        r32 = 2.0 * (qy * qz + qw * qx)
        r33 = 1.0 - 2.0 * (qx * qx + qy * qy)

        # rotor forces and moments (body): F_b = (0, 0, -sum T), M = (-sum y T, sum x T, km sum dir T)
        tsum = t0 + t1 + t2 + t3
        (x0, y0), (x1, y1), (x2, y2), (x3, y3) = self._rotors
        d0, d1, d2, d3 = self._dirs
        ml = -(y0 * t0 + y1 * t1 + y2 * t2 + y3 * t3)
        mm = x0 * t0 + x1 * t1 + x2 * t2 + x3 * t3
        mn = self._km * (d0 * t0 + d1 * t1 + d2 * t2 + d3 * t3)

        # non-gravitational world force: thrust R (0,0,-T) + drag
        fn = -r13 * tsum + dn_
        fe = -r23 * tsum + de_
        fd = -r33 * tsum + dd_

        on_ground = False
        if d > self._near_floor_m:
            k = self._k
            c = self._c
            mu = self._mu
            for bx, by, bz in self._feet:
                depth = d + r31 * bx + r32 * by + r33 * bz
                if depth <= 0.0:
                    continue
                on_ground = True
                # foot velocity v + R (w x r)
                wx = wq * bz - wr * by
                wy = wr * bx - wp * bz
                wz = wp * by - wq * bx
                vfn = vn + r11 * wx + r12 * wy + r13 * wz
                vfe = ve + r21 * wx + r22 * wy + r23 * wz
                vfd = vd + r31 * wx + r32 * wy + r33 * wz
                cd = -(k * depth + c * vfd)  # push only: F_d <= 0 (up)
                if cd >= 0.0:
                    continue
                cn = -FRICTION_C_N_S_M * vfn
                ce = -FRICTION_C_N_S_M * vfe
                ft = math.sqrt(cn * cn + ce * ce)
                fmax = -mu * cd
                if ft > fmax:
                    s = fmax / ft
                    cn *= s
                    ce *= s
                fn += cn
                fe += ce
                fd += cd
                # body force R^T F and moment r x F_body
                bfx = r11 * cn + r21 * ce + r31 * cd
                bfy = r12 * cn + r22 * ce + r32 * cd
                bfz = r13 * cn + r23 * ce + r33 * cd
                ml += by * bfz - bz * bfy
                mm += bz * bfx - bx * bfz
                mn += bx * bfy - by * bfx

        # translation, semi-implicit Euler: v += (F/m + g e_d) dt; p += v dt
        inv_m = 1.0 / m
        vn += fn * inv_m * dt
        ve += fe * inv_m * dt
        vd += (fd * inv_m + G_M_S2) * dt
        self._n += vn * dt
        self._e += ve * dt
        self._d = d + vd * dt
        self._vn, self._ve, self._vd = vn, ve, vd

        # rotation: I dw/dt = M - w x (I w)  (diagonal I)
        ixx, iyy, izz = self._ixx, self._iyy, self._izz
        wp += (ml - (izz - iyy) * wq * wr) / ixx * dt
        wq += (mm - (ixx - izz) * wr * wp) / iyy * dt
        wr += (mn - (iyy - ixx) * wp * wq) / izz * dt
        self._p, self._q, self._r = wp, wq, wr

        # q <- q (x) exp(w dt / 2) = q (x) (cos a, sin a w/|w|),  a = |w| dt / 2
        wn = math.sqrt(wp * wp + wq * wq + wr * wr)
        if wn > 1e-12:
            a = 0.5 * wn * dt
            ca = math.cos(a)
            sa = math.sin(a) / wn
            ex, ey, ez = wp * sa, wq * sa, wr * sa
            qw, qx, qy, qz = (
                qw * ca - qx * ex - qy * ey - qz * ez,
                qw * ex + qx * ca + qy * ez - qz * ey,
                qw * ey - qx * ez + qy * ca + qz * ex,
                qw * ez + qx * ey - qy * ex + qz * ca,
            )
            inv = 1.0 / math.sqrt(qw * qw + qx * qx + qy * qy + qz * qz)
            self._qw, self._qx, self._qy, self._qz = qw * inv, qx * inv, qy * inv, qz * inv

        # specific force in body: R^T F_nongrav / m (with the pre-step attitude the force was built in)
        sf = (
            (r11 * fn + r21 * fe + r31 * fd) * inv_m,
            (r12 * fn + r22 * fe + r32 * fd) * inv_m,
            (r13 * fn + r23 * fe + r33 * fd) * inv_m,
        )
        self._k_step += 1
        self._t = self._k_step * dt
        self._state = st = self._make(t_new, sf, on_ground)
        return st

    def _make(
        self,
        thrust_n: tuple[float, float, float, float],
        sf: tuple[float, float, float],
        on_ground: bool,
    ) -> QuadState:
        w, x, y, z = self._qw, self._qx, self._qy, self._qz
        if w < 0.0:  # report the canonical sign (w >= 0), as the JSBSim backend does
            w, x, y, z = -w, -x, -y, -z
        # ZYX Euler from q; yaw in (-pi, pi]
        sp = 2.0 * (w * y - z * x)
        sp = 1.0 if sp > 1.0 else (-1.0 if sp < -1.0 else sp)
        yaw = math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))
        if yaw == -math.pi:
            yaw = math.pi
        return make_state(
            self._t,
            (self._n, self._e, self._d),
            (self._vn, self._ve, self._vd),
            (w, x, y, z),
            (math.atan2(2.0 * (w * x + y * z), 1.0 - 2.0 * (x * x + y * y)), math.asin(sp), yaw),
            (self._p, self._q, self._r),
            sf,
            thrust_n,
            on_ground,
        )



__all__ = ["PurePythonQuad"]
