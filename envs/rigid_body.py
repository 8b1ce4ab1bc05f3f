"""Bullet's step of a free rigid body, as a numba kernel: the arithmetic PyBullet applies to a
multibody base without links, joints, contacts, gravity or damping, reproduced to round-off.

:class:`~reef_sb3.envs.torpedo.NumbaTorpedoFleet` integrates its vehicles with it instead of
stepping a PyBullet world, so N vehicles cost one compiled call per control step rather than
five PyBullet calls per vehicle and physics step. ``tests/test_rigid_body.py`` holds it to
PyBullet's own step (random loads, 20,000 steps).

What PyBullet does (Bullet 3, ``btMultiBody.cpp``, ``btMultiBodyDynamicsWorld.cpp``; PyBullet
builds it in double precision). Bullet keeps the base's velocity ``v`` and angular velocity
``w`` in the world frame and its attitude as the world-to-body quaternion ``q_wb`` (the
conjugate of the body-to-world quaternion PyBullet reports). One ``stepSimulation`` of ``dt``:

1. ``computeAccelerationsArticulatedBodyAlgorithmMultiDof``: with ``R`` the world-to-body
   rotation of ``q_wb``, the body-frame velocities ``w_b = R w``, ``v_b = R v``; the
   zero-acceleration force ``(-(R tau) + w_b x (I w_b), -(R F) + m w_b x v_b)`` (the
   gyroscopic term ``m_useGyroTerm`` is on; the damping terms vanish at zero damping);
   the spatial acceleration ``a = -(that) / (I, m)`` (diagonal inertia, ``solveImatrix``);
   back in the world frame ``dw/dt = R^T a_ang`` and ``dv/dt = R^T (a_lin + w_b x v_b)``.
2. ``applyDeltaVeeMultiDof``: ``w += dt dw/dt``, ``v += dt dv/dt``, each component clamped to
   +-100 (``m_maxCoordinateVelocity``).
3. ``stepPositionsMultiDof``: ``x += dt v`` (the new ``v``), and the exponential map of the
   new ``w``: ``q_wb <- q_wb * (-u sin(|w| dt / 2) / |w|, cos(|w| dt / 2))`` with a Taylor
   expansion below ``|w| = 0.001`` rad/s and the angle limited to pi/4 per step, then
   normalised.

That is semi-implicit Euler: velocities first, then the pose with the new velocities.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

MAX_COORDINATE_VELOCITY = 100.0
"""Bullet's clamp of every velocity component [m/s, rad/s] (``m_maxCoordinateVelocity``)."""
_ANGULAR_MOTION_THRESHOLD = 0.25 * math.pi  # [rad] per step (ANGULAR_MOTION_THRESHOLD)


@njit(cache=True)
def _clamp(x: float) -> float:
    return min(max(x, -MAX_COORDINATE_VELOCITY), MAX_COORDINATE_VELOCITY)


@njit(cache=True)
def base_step(
    s: np.ndarray,
    fx: float, fy: float, fz: float,
    tx: float, ty: float, tz: float,
    mass: float, i0: float, i1: float, i2: float,
    dt: float,
) -> None:  # fmt: skip
    """Advance one free rigid body by one Bullet step of ``dt`` [s], in place.

    :param s: (13,) state row: CG position, world [m]; body-to-world quaternion (x, y, z,
        w); CG velocity, world [m/s]; angular velocity, world [rad/s] (PyBullet's
        ``getBasePositionAndOrientation`` and ``getBaseVelocity``).
    :param fx: ``fx, fy, fz``: force at the CG over the step, world frame [N].
    :param tx: ``tx, ty, tz``: torque over the step, world frame [N m].
    :param mass: [kg].
    :param i0: ``i0, i1, i2``: principal moments of inertia about the CG, along body x, y,
        z [kg m^2].
    """
    qx, qy, qz, qw = -s[3], -s[4], -s[5], s[6]  # q_wb
    # btMatrix3x3::setRotation(q_wb): R, world to body.
    sc = 2.0 / (qx * qx + qy * qy + qz * qz + qw * qw)
    xs, ys, zs = qx * sc, qy * sc, qz * sc
    wxs, wys, wzs = qw * xs, qw * ys, qw * zs
    xxs, xys, xzs = qx * xs, qx * ys, qx * zs
    yys, yzs, zzs = qy * ys, qy * zs, qz * zs
    r00, r01, r02 = 1.0 - (yys + zzs), xys - wzs, xzs + wys
    r10, r11, r12 = xys + wzs, 1.0 - (xxs + zzs), yzs - wxs
    r20, r21, r22 = xzs - wys, yzs + wxs, 1.0 - (xxs + yys)
    vx, vy, vz = s[7], s[8], s[9]
    wx, wy, wz = s[10], s[11], s[12]
    # Body-frame angular and linear velocity.
    p = r00 * wx + r01 * wy + r02 * wz
    q = r10 * wx + r11 * wy + r12 * wz
    r = r20 * wx + r21 * wy + r22 * wz
    u = r00 * vx + r01 * vy + r02 * vz
    v = r10 * vx + r11 * vy + r12 * vz
    w = r20 * vx + r21 * vy + r22 * vz
    # Zero-acceleration spatial force, body frame.
    hp, hq, hr = i0 * p, i1 * q, i2 * r
    za0 = -(r00 * tx + r01 * ty + r02 * tz) + (q * hr - r * hq)
    za1 = -(r10 * tx + r11 * ty + r12 * tz) + (r * hp - p * hr)
    za2 = -(r20 * tx + r21 * ty + r22 * tz) + (p * hq - q * hp)
    cu, cv, cw = q * w - r * v, r * u - p * w, p * v - q * u  # w_b x v_b
    zl0 = -(r00 * fx + r01 * fy + r02 * fz) + mass * cu
    zl1 = -(r10 * fx + r11 * fy + r12 * fz) + mass * cv
    zl2 = -(r20 * fx + r21 * fy + r22 * fz) + mass * cw
    # Spatial acceleration, body frame; the linear part as the world frame sees it.
    aa0, aa1, aa2 = -(za0 / i0), -(za1 / i1), -(za2 / i2)
    al0, al1, al2 = -(zl0 / mass) + cu, -(zl1 / mass) + cv, -(zl2 / mass) + cw
    # Velocities, world frame (R^T), then the pose with them.
    wx = _clamp(wx + (r00 * aa0 + r10 * aa1 + r20 * aa2) * dt)
    wy = _clamp(wy + (r01 * aa0 + r11 * aa1 + r21 * aa2) * dt)
    wz = _clamp(wz + (r02 * aa0 + r12 * aa1 + r22 * aa2) * dt)
    vx = _clamp(vx + (r00 * al0 + r10 * al1 + r20 * al2) * dt)
    vy = _clamp(vy + (r01 * al0 + r11 * al1 + r21 * al2) * dt)
    vz = _clamp(vz + (r02 * al0 + r12 * al1 + r22 * al2) * dt)
    s[7], s[8], s[9], s[10], s[11], s[12] = vx, vy, vz, wx, wy, wz
    s[0] += dt * vx
    s[1] += dt * vy
    s[2] += dt * vz
    angle = math.sqrt(wx * wx + wy * wy + wz * wz)
    if angle * dt > _ANGULAR_MOTION_THRESHOLD:
        angle = 0.5 * (0.5 * math.pi) / dt
    if angle < 0.001:
        half = 0.5 * dt - (dt * dt * dt) * 0.020833333333 * angle * angle
    else:
        half = math.sin(0.5 * angle * dt) / angle
    bx, by, bz, bw = -wx * half, -wy * half, -wz * half, math.cos(angle * dt * 0.5)
    nx = qw * bx + qx * bw + qy * bz - qz * by
    ny = qw * by + qy * bw + qz * bx - qx * bz
    nz = qw * bz + qz * bw + qx * by - qy * bx
    nw = qw * bw - qx * bx - qy * by - qz * bz
    norm = math.sqrt(nx * nx + ny * ny + nz * nz + nw * nw)
    s[3], s[4], s[5], s[6] = -nx / norm, -ny / norm, -nz / norm, nw / norm
