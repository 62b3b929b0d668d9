"""The cascade itself: position -> velocity -> attitude -> rate -> mixer, two kernels on one flat state vector.

:func:`pos_vel_kernel` is PX4's ``PositionControl`` (position P, velocity PID, thrust vector, attitude setpoint);
:func:`att_rate_mix_kernel` is ``AttitudeControl``, ``RateControl`` and the quad-X mixer. Both are plain functions
of floats on one flat vector (the parameters at the ``P_*`` indices, the controller's state at the ``S_*`` ones),
so numba compiles them with explicit signatures at import (:data:`HAVE_NUMBA`; ``UAV_CONTROL_NO_NUMBA=1`` runs the
identical source interpreted). This is the one cohesive algorithm of :mod:`sitl_harness.control`, the reason it
is a little over 500 lines: the layout and the loops that read it belong together. The
:class:`~sitl_harness.control.Controller` fills the parameters and calls the kernels.
"""

from __future__ import annotations

import math
import os

try:  # pragma: no cover - depends on the environment
    if os.environ.get("UAV_CONTROL_NO_NUMBA"):
        raise ImportError("numba disabled by UAV_CONTROL_NO_NUMBA")
    import numba as _numba

    HAVE_NUMBA = True
except ImportError:  # pragma: no cover
    HAVE_NUMBA = False

__all__ = ["HAVE_NUMBA", "STATE_LEN", "att_rate_mix_kernel", "att_rate_mix_kernel_c", "pos_vel_kernel",
           "pos_vel_kernel_c"]


# ---------------------------------------------------------------------------------------------
# Flat state vector layout (parameters, then controller state). Module constants are
# compile-time constants for numba.

# fmt: off
(
    P_DT, P_DT_POS,
    P_XY_P, P_Z_P, P_XY_VP, P_XY_VI, P_XY_VD, P_Z_VP, P_Z_VI, P_Z_VD,
    P_XY_VMAX, P_Z_VMAX_UP, P_Z_VMAX_DN, P_ACC_HOR, P_TILT_COS, P_TILT_SIN,
    P_THR_HOVER, P_THR_MIN, P_THR_MAX, P_THR_XY_MARG, P_VD_ALPHA,
    P_ROLL_P, P_PITCH_P, P_YAW_P, P_YAW_W,
    P_RR_MAX, P_PR_MAX, P_YR_MAX,
    P_RR_P, P_RR_I, P_RR_D, P_RR_ILIM,
    P_PR_P, P_PR_I, P_PR_D, P_PR_ILIM,
    P_YR_P, P_YR_I, P_YR_D, P_YR_ILIM,
    P_RD_ALPHA,
    # mixer columns, per rotor i: roll, pitch, yaw factors at P_MIX + 3 i + {0, 1, 2}
    P_MIX,
) = range(42)
(
    S_VINT_N, S_VINT_E, S_VINT_D,
    S_VDOT_N, S_VDOT_E, S_VDOT_D,
    S_VPREV_N, S_VPREV_E, S_VPREV_D, S_VPREV_OK,
    S_QD_W, S_QD_X, S_QD_Y, S_QD_Z, S_THRUST, S_YAWRATE_FF,
    S_YAW_SP, S_YAW_OK,
    S_RINT_P, S_RINT_Q, S_RINT_R,
    S_RDOT_P, S_RDOT_Q, S_RDOT_R,
    S_RPREV_P, S_RPREV_Q, S_RPREV_R, S_RPREV_OK,
    S_SAT_R, S_SAT_P, S_SAT_Y,
    S_TILT_SP,
    S_END,
) = range(P_MIX + 12, P_MIX + 12 + 33)
# fmt: on
STATE_LEN = S_END


# ---------------------------------------------------------------------------------------------
# Kernels (numba-compatible plain Python: floats, math, a flat float vector)


def pos_vel_kernel(
    st, pn, pe, pd, vn, ve, vd, qw, qx, qy, qz, spn, spe, spd, svn, sve, svd, syaw, syawr, landed
):  # pragma: no cover - the compiled path is measured through Controller
    """Position P + velocity PID + thrust vector + attitude setpoint (PX4 PositionControl).

    Writes the attitude setpoint ``st[S_QD_*]``, the collective thrust fraction ``st[S_THRUST]``
    and the yaw-rate feed-forward ``st[S_YAWRATE_FF]``. NaN setpoint components = not controlled.
    """
    dt = st[P_DT_POS]
    g = 9.80665

    # --- position P: v_sp = v_ff + K_p (p_sp - p); NaN handling per axis
    if spn == spn and spe == spe:
        wn = svn if svn == svn else 0.0
        we = sve if sve == sve else 0.0
        wn += st[P_XY_P] * (spn - pn)
        we += st[P_XY_P] * (spe - pe)
    else:
        wn = svn if svn == svn else 0.0
        we = sve if sve == sve else 0.0
    wd = svd if svd == svd else 0.0
    if spd == spd:
        wd += st[P_Z_P] * (spd - pd)
    # limits: |v_sp_xy| <= MPC_XY_VEL_MAX; -MPC_Z_VEL_MAX_UP <= v_sp_d <= MPC_Z_VEL_MAX_DN
    vxy = math.sqrt(wn * wn + we * we)
    vmax = st[P_XY_VMAX]
    if vxy > vmax:
        s = vmax / vxy
        wn *= s
        we *= s
    if wd < -st[P_Z_VMAX_UP]:
        wd = -st[P_Z_VMAX_UP]
    elif wd > st[P_Z_VMAX_DN]:
        wd = st[P_Z_VMAX_DN]

    # --- velocity derivative estimate (first difference, first-order low-pass)
    a = st[P_VD_ALPHA]
    if st[S_VPREV_OK] > 0.5:
        st[S_VDOT_N] += a * ((vn - st[S_VPREV_N]) / dt - st[S_VDOT_N])
        st[S_VDOT_E] += a * ((ve - st[S_VPREV_E]) / dt - st[S_VDOT_E])
        st[S_VDOT_D] += a * ((vd - st[S_VPREV_D]) / dt - st[S_VDOT_D])
    st[S_VPREV_N] = vn
    st[S_VPREV_E] = ve
    st[S_VPREV_D] = vd
    st[S_VPREV_OK] = 1.0

    if landed:
        st[S_VINT_N] = 0.0
        st[S_VINT_E] = 0.0

    # --- velocity PID in acceleration units: a_sp = K_p e + int - K_d dv/dt
    en = wn - vn
    ee = we - ve
    ed = wd - vd
    an = st[P_XY_VP] * en + st[S_VINT_N] - st[P_XY_VD] * st[S_VDOT_N]
    ae = st[P_XY_VP] * ee + st[S_VINT_E] - st[P_XY_VD] * st[S_VDOT_E]
    ad = st[P_Z_VP] * ed + st[S_VINT_D] - st[P_Z_VD] * st[S_VDOT_D]
    # horizontal acceleration limit MPC_ACC_HOR
    axy = math.sqrt(an * an + ae * ae)
    acc_hor = st[P_ACC_HOR]
    an_l = an
    ae_l = ae
    if axy > acc_hor:
        s = acc_hor / axy
        an_l = an * s
        ae_l = ae * s

    # --- acceleration -> thrust (PX4 _accelerationControl)
    # body z (down axis in NED) b = normalize(-a_n, -a_e, g), tilted at most MPC_TILTMAX_AIR
    bx = -an_l
    by = -ae_l
    bz = g
    nb = math.sqrt(bx * bx + by * by + bz * bz)
    bx /= nb
    by /= nb
    bz /= nb
    if bz < st[P_TILT_COS]:
        # b = cos(tilt) e_d + sin(tilt) * (horizontal part of b, normalised)
        h = math.sqrt(bx * bx + by * by)
        bx = st[P_TILT_SIN] * bx / h
        by = st[P_TILT_SIN] * by / h
        bz = st[P_TILT_COS]
    hover = st[P_THR_HOVER]
    # collective thrust along -b: c = (a_d hover / g - hover) / (e_d . b), at most -THR_MIN
    c = (ad * hover / g - hover) / bz
    if c > -st[P_THR_MIN]:
        c = -st[P_THR_MIN]
    tn = bx * c
    te = by * c
    td = bz * c

    # vertical anti-windup: stop integrating into the saturation
    thr_max = st[P_THR_MAX]
    if (td >= -st[P_THR_MIN] and ed >= 0.0) or (td <= -thr_max and ed <= 0.0):
        ed = 0.0
    # vertical priority with horizontal margin
    txy = math.sqrt(tn * tn + te * te)
    marg = txy if txy < st[P_THR_XY_MARG] else st[P_THR_XY_MARG]
    tzmax2 = thr_max * thr_max - marg * marg
    if td < -math.sqrt(tzmax2):
        td = -math.sqrt(tzmax2)
    txymax2 = thr_max * thr_max - td * td
    txymax = math.sqrt(txymax2) if txymax2 > 0.0 else 0.0
    if txy > txymax:
        s = txymax / txy
        tn *= s
        te *= s
    # tracking anti-windup (horizontal): e <- e - (2 / K_p) (a_sp - a_limited)
    kprod = g / hover
    pn_ = tn * kprod
    pe_ = te * kprod
    if an_l * an_l + ae_l * ae_l < pn_ * pn_ + pe_ * pe_:
        pn_ = an_l
        pe_ = ae_l
    arw = 2.0 / st[P_XY_VP]
    en -= arw * (an - pn_)
    ee -= arw * (ae - pe_)
    if not landed:
        st[S_VINT_N] += st[P_XY_VI] * en * dt
        st[S_VINT_E] += st[P_XY_VI] * ee * dt
    st[S_VINT_D] += st[P_Z_VI] * ed * dt

    # --- yaw setpoint (PX4: NaN = not controlled -> hold; yaw rate integrates the setpoint)
    yaw = math.atan2(2.0 * (qw * qz + qx * qy), 1.0 - 2.0 * (qy * qy + qz * qz))
    if landed or st[S_YAW_OK] < 0.5:
        st[S_YAW_SP] = yaw
        st[S_YAW_OK] = 1.0
    yr_max = st[P_YR_MAX]
    if syaw == syaw:
        # wrap to (-pi, pi]
        ysp = syaw - 2.0 * math.pi * math.floor((syaw + math.pi) / (2.0 * math.pi))
        if ysp <= -math.pi:
            ysp += 2.0 * math.pi
        st[S_YAW_SP] = ysp
        yff = syawr if syawr == syawr else 0.0
    elif syawr == syawr:
        yff = syawr
        if yff > yr_max:
            yff = yr_max
        elif yff < -yr_max:
            yff = -yr_max
        ysp = st[S_YAW_SP] + yff * dt
        # do not run away from the vehicle when the yaw rate saturates
        dy = ysp - yaw
        dy -= 2.0 * math.pi * math.floor((dy + math.pi) / (2.0 * math.pi))
        lim = 0.5
        if dy > lim:
            dy = lim
        elif dy < -lim:
            dy = -lim
        ysp = yaw + dy  # within (-pi - 0.5, pi + 0.5]; wrap
        if ysp > math.pi:
            ysp -= 2.0 * math.pi
        elif ysp <= -math.pi:
            ysp += 2.0 * math.pi
        st[S_YAW_SP] = ysp
    else:
        yff = 0.0
    st[S_YAWRATE_FF] = yff
    ysp = st[S_YAW_SP]

    # --- thrust vector + yaw -> attitude (PX4 ControlMath::bodyzToAttitude)
    tnorm = math.sqrt(tn * tn + te * te + td * td)
    if tnorm > 1e-6:
        zx = -tn / tnorm
        zy = -te / tnorm
        zz = -td / tnorm
    else:
        zx = 0.0
        zy = 0.0
        zz = 1.0
    # y_C = (-sin yaw, cos yaw, 0); x_B = y_C x z_B, normalised
    ycx = -math.sin(ysp)
    ycy = math.cos(ysp)
    xx = ycy * zz
    xy = -ycx * zz
    xz = ycx * zy - ycy * zx
    if zz < 0.0:
        xx = -xx
        xy = -xy
        xz = -xz
    nx = math.sqrt(xx * xx + xy * xy + xz * xz)
    xx /= nx
    xy /= nx
    xz /= nx
    # y_B = z_B x x_B
    yx = zy * xz - zz * xy
    yy = zz * xx - zx * xz
    yz = zx * xy - zy * xx
    # R = [x_B y_B z_B] (columns) -> quaternion (Shepperd's method)
    r11 = xx
    r21 = xy
    r31 = xz
    r12 = yx
    r22 = yy
    r32 = yz
    r13 = zx
    r23 = zy
    r33 = zz
    tr = r11 + r22 + r33
    if tr > 0.0:
        s = 2.0 * math.sqrt(tr + 1.0)
        w = 0.25 * s
        x = (r32 - r23) / s
        y = (r13 - r31) / s
        z = (r21 - r12) / s
    elif r11 > r22 and r11 > r33:
        s = 2.0 * math.sqrt(1.0 + r11 - r22 - r33)
        w = (r32 - r23) / s
        x = 0.25 * s
        y = (r12 + r21) / s
        z = (r13 + r31) / s
    elif r22 > r33:
        s = 2.0 * math.sqrt(1.0 + r22 - r11 - r33)
        w = (r13 - r31) / s
        x = (r12 + r21) / s
        y = 0.25 * s
        z = (r23 + r32) / s
    else:
        s = 2.0 * math.sqrt(1.0 + r33 - r11 - r22)
        w = (r21 - r12) / s
        x = (r13 + r31) / s
        y = (r23 + r32) / s
        z = 0.25 * s
    st[S_QD_W] = w
    st[S_QD_X] = x
    st[S_QD_Y] = y
    st[S_QD_Z] = z
    st[S_THRUST] = tnorm
    st[S_TILT_SP] = math.acos(zz if zz < 1.0 else 1.0)
    return tnorm


def att_rate_mix_kernel(st, qw, qx, qy, qz, p, q, r, landed):  # pragma: no cover - see above
    """Attitude P (PX4 AttitudeControl) -> rate PID (RateControl) -> quad-X mixer.

    Returns the four normalised rotor commands ``u_i = sqrt(f_i)``, PX4 order.
    """
    dt = st[P_DT]
    # ---------------- attitude: rate_sp = K .* 2 sign(qe_w) qe_vec, qe = q^-1 (x) qd_mixed
    dw = st[S_QD_W]
    dx = st[S_QD_X]
    dy = st[S_QD_Y]
    dz = st[S_QD_Z]
    # thrust axes e_z = R(q) (0, 0, 1) for current and desired attitude
    ezx = 2.0 * (qx * qz + qw * qy)
    ezy = 2.0 * (qy * qz - qw * qx)
    ezz = 1.0 - 2.0 * (qx * qx + qy * qy)
    edx = 2.0 * (dx * dz + dw * dy)
    edy = 2.0 * (dy * dz - dw * dx)
    edz = 1.0 - 2.0 * (dx * dx + dy * dy)
    # shortest rotation e_z -> e_z_d (world frame): (1 + e_z.e_d, e_z x e_d), normalised
    cx = ezy * edz - ezz * edy
    cy = ezz * edx - ezx * edz
    cz = ezx * edy - ezy * edx
    cw = ezx * edx + ezy * edy + ezz * edz
    if cw < -0.99999 and cx * cx + cy * cy + cz * cz < 1e-10:
        # opposite axes: any perpendicular axis, 180 deg
        rw, rx, ry, rz = dw, dx, dy, dz
    else:
        cw += 1.0
        nr = math.sqrt(cw * cw + cx * cx + cy * cy + cz * cz)
        cw /= nr
        cx /= nr
        cy /= nr
        cz /= nr
        # reduced setpoint qd_red = q_tilt (x) q (world-frame tilt correction applied to q)
        rw = cw * qw - cx * qx - cy * qy - cz * qz
        rx = cw * qx + cx * qw + cy * qz - cz * qy
        ry = cw * qy - cx * qz + cy * qw + cz * qx
        rz = cw * qz + cx * qy - cy * qx + cz * qw
        if abs(rx) > 1.0 - 1e-5 or abs(ry) > 1.0 - 1e-5:
            rw, rx, ry, rz = dw, dx, dy, dz
    # q_mix = qd_red^-1 (x) qd  (a pure yaw rotation about the desired thrust axis)
    mw = rw * dw + rx * dx + ry * dy + rz * dz
    mz = rw * dz - rz * dw + rx * dy - ry * dx
    if mw < 0.0:
        mw = -mw
        mz = -mz
    mw = 1.0 if mw > 1.0 else mw
    mz = 1.0 if mz > 1.0 else (-1.0 if mz < -1.0 else mz)
    # qd_new = qd_red (x) (cos(w acos(m_w)), 0, 0, sin(w asin(m_z)))
    yw = st[P_YAW_W]
    aw = math.cos(yw * math.acos(mw))
    az = math.sin(yw * math.asin(mz))
    nw = rw * aw - rz * az
    nx = rx * aw + ry * az
    ny = ry * aw - rx * az
    nz = rz * aw + rw * az
    # qe = q^-1 (x) qd_new
    ew = qw * nw + qx * nx + qy * ny + qz * nz
    ex = qw * nx - qx * nw - qy * nz + qz * ny
    ey = qw * ny + qx * nz - qy * nw - qz * nx
    ez = qw * nz - qx * ny + qy * nx - qz * nw
    sgn = 2.0 if ew >= 0.0 else -2.0
    rsp_p = st[P_ROLL_P] * sgn * ex
    rsp_q = st[P_PITCH_P] * sgn * ey
    rsp_r = st[P_YAW_P] * sgn * ez
    # yaw-rate feed-forward about the world down axis, in body: R^T e_d = third row of R(q)
    yff = st[S_YAWRATE_FF]
    rsp_p += 2.0 * (qx * qz - qw * qy) * yff
    rsp_q += 2.0 * (qy * qz + qw * qx) * yff
    rsp_r += (1.0 - 2.0 * (qx * qx + qy * qy)) * yff
    lim = st[P_RR_MAX]
    rsp_p = lim if rsp_p > lim else (-lim if rsp_p < -lim else rsp_p)
    lim = st[P_PR_MAX]
    rsp_q = lim if rsp_q > lim else (-lim if rsp_q < -lim else rsp_q)
    lim = st[P_YR_MAX]
    rsp_r = lim if rsp_r > lim else (-lim if rsp_r < -lim else rsp_r)

    # ---------------- rate PID: u = K_p e + int - K_d d(omega)/dt (filtered)
    a = st[P_RD_ALPHA]
    if st[S_RPREV_OK] > 0.5:
        st[S_RDOT_P] += a * ((p - st[S_RPREV_P]) / dt - st[S_RDOT_P])
        st[S_RDOT_Q] += a * ((q - st[S_RPREV_Q]) / dt - st[S_RDOT_Q])
        st[S_RDOT_R] += a * ((r - st[S_RPREV_R]) / dt - st[S_RDOT_R])
    st[S_RPREV_P] = p
    st[S_RPREV_Q] = q
    st[S_RPREV_R] = r
    st[S_RPREV_OK] = 1.0
    e_p = rsp_p - p
    e_q = rsp_q - q
    e_r = rsp_r - r
    u_r = st[P_RR_P] * e_p + st[S_RINT_P] - st[P_RR_D] * st[S_RDOT_P]
    u_p = st[P_PR_P] * e_q + st[S_RINT_Q] - st[P_PR_D] * st[S_RDOT_Q]
    u_y = st[P_YR_P] * e_r + st[S_RINT_R] - st[P_YR_D] * st[S_RDOT_R]
    if landed:
        st[S_RINT_P] = 0.0
        st[S_RINT_Q] = 0.0
        st[S_RINT_R] = 0.0
    else:
        # integrate unless the mixer saturated in the direction of the error; PX4's i-factor
        # fades the integration out for large errors: f = max(0, 1 - (e / 400 deg/s)^2)
        k400 = 1.0 / math.radians(400.0)
        if not (st[S_SAT_R] * e_p > 0.0):
            f = e_p * k400
            f = 1.0 - f * f
            if f > 0.0:
                v = st[S_RINT_P] + f * st[P_RR_I] * e_p * dt
                lim = st[P_RR_ILIM]
                st[S_RINT_P] = lim if v > lim else (-lim if v < -lim else v)
        if not (st[S_SAT_P] * e_q > 0.0):
            f = e_q * k400
            f = 1.0 - f * f
            if f > 0.0:
                v = st[S_RINT_Q] + f * st[P_PR_I] * e_q * dt
                lim = st[P_PR_ILIM]
                st[S_RINT_Q] = lim if v > lim else (-lim if v < -lim else v)
        if not (st[S_SAT_Y] * e_r > 0.0):
            f = e_r * k400
            f = 1.0 - f * f
            if f > 0.0:
                v = st[S_RINT_R] + f * st[P_YR_I] * e_r * dt
                lim = st[P_YR_ILIM]
                st[S_RINT_R] = lim if v > lim else (-lim if v < -lim else v)

    # ---------------- mixer: f_i = t + roll R_i + pitch P_i + yaw Y_i, f_i in [0, 1]
    u_r = 1.0 if u_r > 1.0 else (-1.0 if u_r < -1.0 else u_r)
    u_p = 1.0 if u_p > 1.0 else (-1.0 if u_p < -1.0 else u_p)
    u_y = 1.0 if u_y > 1.0 else (-1.0 if u_y < -1.0 else u_y)
    m = P_MIX
    rp0 = u_r * st[m + 0] + u_p * st[m + 1]
    rp1 = u_r * st[m + 3] + u_p * st[m + 4]
    rp2 = u_r * st[m + 6] + u_p * st[m + 7]
    rp3 = u_r * st[m + 9] + u_p * st[m + 10]
    lo = min(rp0, rp1, rp2, rp3)
    hi = max(rp0, rp1, rp2, rp3)
    sat_r = 0.0
    sat_p = 0.0
    sat_y = 0.0
    spread = hi - lo
    if spread > 1.0:
        # roll/pitch alone exceed the range: scale them down, flag saturation
        s = 1.0 / spread
        rp0 *= s
        rp1 *= s
        rp2 *= s
        rp3 *= s
        lo *= s
        hi *= s
        sat_r = 1.0 if u_r > 0.0 else -1.0
        sat_p = 1.0 if u_p > 0.0 else -1.0
    # collective: keep the demanded thrust if possible, else shift it (roll/pitch priority)
    t = st[S_THRUST]
    if t + hi > 1.0:
        t = 1.0 - hi
    if t + lo < 0.0:
        t = -lo
    o0 = t + rp0
    o1 = t + rp1
    o2 = t + rp2
    o3 = t + rp3
    # yaw: largest |u_y| that keeps every f_i in [0, 1]
    ylo = -1e9
    yhi = 1e9
    y0 = st[m + 2]
    y1 = st[m + 5]
    y2 = st[m + 8]
    y3 = st[m + 11]
    for o, yc in ((o0, y0), (o1, y1), (o2, y2), (o3, y3)):
        if yc > 0.0:
            v = (1.0 - o) / yc
            yhi = v if v < yhi else yhi
            v = -o / yc
            ylo = v if v > ylo else ylo
        elif yc < 0.0:
            v = -o / yc
            yhi = v if v < yhi else yhi
            v = (1.0 - o) / yc
            ylo = v if v > ylo else ylo
    uy = u_y
    if ylo > yhi:
        uy = 0.0
        sat_y = 1.0 if u_y > 0.0 else -1.0
    elif uy > yhi:
        uy = yhi
        sat_y = 1.0
    elif uy < ylo:
        uy = ylo
        sat_y = -1.0
    st[S_SAT_R] = sat_r
    st[S_SAT_P] = sat_p
    st[S_SAT_Y] = sat_y
    f0 = o0 + uy * y0
    f1 = o1 + uy * y1
    f2 = o2 + uy * y2
    f3 = o3 + uy * y3
    # thrust fraction -> rotor command: T = T_max u^2  =>  u = sqrt(f)
    f0 = 0.0 if f0 < 0.0 else (1.0 if f0 > 1.0 else f0)
    f1 = 0.0 if f1 < 0.0 else (1.0 if f1 > 1.0 else f1)
    f2 = 0.0 if f2 < 0.0 else (1.0 if f2 > 1.0 else f2)
    f3 = 0.0 if f3 < 0.0 else (1.0 if f3 > 1.0 else f3)
    return (math.sqrt(f0), math.sqrt(f1), math.sqrt(f2), math.sqrt(f3))


if HAVE_NUMBA:
    # explicit signatures: compiled (or loaded from the cache) once at import, never re-specialised
    # for int arguments; ints and numpy scalars are converted to float64 on the call
    _f64 = _numba.float64
    pos_vel_kernel_c = _numba.njit(_f64(_f64[:], *([_f64] * 18), _numba.boolean), cache=True)(pos_vel_kernel)
    att_rate_mix_kernel_c = _numba.njit(
        _numba.types.UniTuple(_f64, 4)(_f64[:], *([_f64] * 7), _numba.boolean), cache=True
    )(att_rate_mix_kernel)
else:  # pragma: no cover
    pos_vel_kernel_c = pos_vel_kernel
    att_rate_mix_kernel_c = att_rate_mix_kernel
