"""Quadrotor flight physics for the SITL harness: SI units, local NED world frame, body FRD.

Two interchangeable backends implement :class:`QuadPhysics`:

* :class:`JSBSimQuad` - the project's own JSBSim model, generated from :class:`QuadParams`;
* :class:`PurePythonQuad` - a flat-earth rigid-body reference in plain Python.

Use :func:`make_physics` to pick one by name.
"""

from __future__ import annotations

from sitl_harness.physics.jsbsim_quad import JSBSimQuad
from sitl_harness.physics.model import G_M_S2, QuadParams, QuadPhysics, QuadState
from sitl_harness.physics.python_quad import PurePythonQuad

BACKENDS = ("jsbsim", "python")


def make_physics(backend: str, params: QuadParams | None = None, dt_s: float = 1.0 / 250.0) -> QuadPhysics:
    """Create a physics backend by name.

    Parameters
    ----------
    backend : {'jsbsim', 'python'}
        Which implementation.
    params : QuadParams, optional
        Vehicle parameters (default Iris-class).
    dt_s : float, optional
        Base step [s].

    Returns
    -------
    QuadPhysics
        A backend standing at the origin with yaw 0; call ``reset`` to place it.
    """
    name = backend.lower()
    if name == "jsbsim":
        return JSBSimQuad(params, dt_s)
    if name in ("python", "pure", "purepython"):
        return PurePythonQuad(params, dt_s)
    raise ValueError(f"unknown physics backend {backend!r}; expected one of {BACKENDS}")


__all__ = [
    "BACKENDS",
    "G_M_S2",
    "JSBSimQuad",
    "PurePythonQuad",
    "QuadParams",
    "QuadPhysics",
    "QuadState",
    "make_physics",
]
