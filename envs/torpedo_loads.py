"""The loads on the torpedo AUV: Fossen-style hydrodynamics as numba kernels, no PyBullet.

:mod:`reef_sb3.envs.torpedo` applies them to the PyBullet bodies.

This module holds the physics only; the Gymnasium API lives in :mod:`reef_sb3.envs.reef_auv`
(one vehicle, :class:`TorpedoAUV`) and :mod:`reef_sb3.envs.reef_auv_vec` (N vehicles in one
PyBullet world, :class:`TorpedoFleet`). Both apply the loads of one compiled (numba) kernel,
:func:`_loads`, so a vehicle of the fleet and a single vehicle follow the same arithmetic.

Frames: the *world* frame has x east, y north, z up (the seabed is the plane z = 0); the
*body* frame has x forward along the hull, y to port (left), z up. The body's origin in
PyBullet is its centre of gravity (CG); the centre of buoyancy (CB), about which Fossen writes
the hydrodynamic loads, lies ``cg_below_cb`` above it.

Every physics step applies exactly one force and one torque (world frame, at the CG):

* restoring loads: weight at the CG and buoyancy at the CB (neutrally buoyant, self-righting);
* thrust along body x from a propeller with a K_T(J) curve and a first-order shaft lag;
* rudder (vertical fins) lift and drag, non-linear in the fin angle up to the 45 deg swing;
* hull damping: linear (surge, sway and yaw fading with speed), quadratic surge drag, and the
  cross-flow drag integrated exactly along the hull;
* a depth-keeping heave force (an idealised controller that belongs to the vehicle).

All hydrodynamic loads act on the velocity relative to the water, ``v_r = v - v_current``,
so a passive vehicle drifts with the current, and a vehicle placed by ``reset`` starts moving
with the water (velocity over ground = the horizontal current), so that, the current being
uniform and constant, its motion through the water is the same as in still water. Added mass
is modelled by scaling each body-frame load component by ``m / (m + m_a)`` (diagonal added
mass) and adding the translational added-mass Coriolis forces (ours; Fossen zeroes them);
the Munk moment is left out, as Fossen does. PyBullet's gravity is off and its default
damping (0.04) is zeroed, so these are the only loads. The loads are evaluated so that
Bullet's semi-implicit Euler step integrates them to second order in the step (see
:func:`_loads`). Which choices are Fossen's and which are ours: ``torpedo_params.py``.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from reef_sb3.envs.rigid_body import base_step
from reef_sb3.envs.torpedo_params import TorpedoParams

_GRAVITY = 9.81  # [m/s^2]

# Layout of the float64 constants vector built by `vehicle_constants` (read by the kernels).
_K_SCALE = 0  # 6 entries: m / (m + m_a) per body-frame component (x, y, z, roll, pitch, yaw)
_K_DAMP = 6  # 6 entries: linear damping, same order
_K_CA = 12  # 3 entries: added-mass Coriolis force coefficients c_x, c_y, c_z [kg]
_K_SURGE = 15  # 1/2 rho C_D0 S [kg/m]
_K_CROSS = 16  # 1/2 rho C_Dc D [kg/m^2]
_K_HALF = 17  # half the hull length [m]
_K_FIN = 18  # 1/2 rho A_fin [kg/m]
_K_FIN_SLOPE = 19  # linear lift slope of the rudder [1/rad]
_K_FIN_CROSS = 20  # non-linear lift term of the rudder [1/rad^2]
_K_FIN_X = 21  # body x of the rudder [m]
_K_FIN_ALPHA = 22  # fin servo lag per physics step, a = 1 - exp(-dt / T_delta)
_K_PROP_ALPHA = 23  # shaft lag per physics step, a = 1 - exp(-dt / T_n)
_K_THRUST = 24  # rho D^4 (1 - t) [kg/m]
_K_WAKE = 25  # 1 - w
_K_PROP_D = 26  # propeller diameter [m]
_K_KT0 = 27  # K_T at J = 0
_K_KT_SLOPE = 28  # -dK_T/dJ
_K_REVERSE = 29  # reverse thrust factor
_K_H = 30  # CG below CB [m]
_K_WEIGHT = 31  # m g = buoyancy [N]
_K_KP = 32  # depth-keeping stiffness [N/m]
_K_KD = 33  # depth-keeping damping [N s/m]
_K_ALTITUDE = 34  # depth-keeping set point, world z of the CG [m]
_K_DEPTH_MAX = 35  # saturation of the depth-keeping force [N]
_K_N_MAX = 36  # largest shaft speed [rev/s]
_K_FIN_MAX = 37  # fin swing limit [rad]
_K_FADE = 38  # 6 entries: fade rate of each linear damping term [s/m], same order as _K_DAMP
_K_PROP_MEAN = 44  # shaft lag, mean over a step of the remaining gap: (T_n / dt) a
_K_FIN_MEAN = 45  # fin servo lag, the same: (T_delta / dt) a
_N_CONSTANTS = 46

ACTUATOR_FIELDS: tuple[str, ...] = (
    "shaft_speed",  # propeller speed [rev/s], signed
    "rudder_angle",  # [rad], positive pushes the stern to port: turns right
    "shaft_command",  # commanded shaft speed [rev/s]
    "rudder_command",  # commanded rudder angle [rad]
    "current_x",  # water velocity, world frame [m/s]
    "current_y",
    "current_z",
    *("vx_last", "vy_last", "vz_last"),  # CG velocity over ground at the last physics step,
    *("wx_last", "wy_last", "wz_last"),  # and angular velocity, world frame (the predictor's)
)
"""Layout of a vehicle's actuator, current and velocity-history vector (float64, 13), as the
kernels read and advance it."""
_N_ACT = len(ACTUATOR_FIELDS)

STATE_FIELDS: tuple[str, ...] = (
    *("x", "y", "z"),  # CG position, world frame [m]
    *("qx", "qy", "qz", "qw"),  # body-to-world quaternion
    *("vx", "vy", "vz"),  # CG velocity over ground, world frame [m/s]
    *("wx", "wy", "wz"),  # angular velocity, world frame [rad/s]
)
"""Layout of a vehicle's rigid-body state row (float64, 13), as PyBullet reports it."""
_N_STATE = len(STATE_FIELDS)


def vehicle_constants(params: TorpedoParams, pyb_freq: float, altitude: float) -> np.ndarray:
    """The parameters as the float64 vector the load kernels read (layout: the ``_K_*``
    indices of this module).

    :param params: vehicle parameters, SI units.
    :param pyb_freq: physics frequency [Hz] (sets the actuator lags per step).
    :param altitude: depth-keeping set point, height of the CG above the seabed [m].
    :raises ValueError: sway and heave added mass differ (the Coriolis terms assume equal).
    """
    p = params
    m = p.mass
    ix, iy, iz = p.inertia
    ma = p.added_mass
    if abs(ma[1] - ma[2]) > 1e-9:
        raise ValueError("the torpedo model needs equal sway and heave added mass")
    dt = 1.0 / pyb_freq
    m_heave = m + ma[2]
    wn = p.depth_natural_freq
    k = np.zeros(_N_CONSTANTS)
    k[_K_SCALE : _K_SCALE + 6] = (
        m / (m + ma[0]), m / (m + ma[1]), m / (m + ma[2]),
        ix / (ix + ma[3]), iy / (iy + ma[4]), iz / (iz + ma[5]),
    )  # fmt: skip
    k[_K_DAMP : _K_DAMP + 6] = p.linear_damping
    k[_K_FADE : _K_FADE + 6] = p.linear_damping_fade
    if p.added_mass_coriolis_forces:  # Kirchhoff: M_t (w x v) - w x (M_t v)
        k[_K_CA : _K_CA + 3] = (ma[1] - ma[0], ma[1] - ma[0], ma[2] - ma[0])
    else:  # Fossen's remus100.py: M_A (w x v) + his kept roll terms, see `_loads`
        k[_K_CA : _K_CA + 3] = (-ma[0], ma[1], ma[2])
    k[_K_SURGE] = 0.5 * p.rho * p.hull_drag_area
    k[_K_CROSS] = 0.5 * p.rho * p.cross_flow_cd * p.diameter
    k[_K_HALF] = 0.5 * p.length
    k[_K_FIN] = 0.5 * p.rho * p.fin_area
    k[_K_FIN_SLOPE] = p.fin_lift_slope
    k[_K_FIN_CROSS] = p.fin_cross_flow
    k[_K_FIN_X] = p.fin_x
    k[_K_FIN_ALPHA] = 1.0 - math.exp(-dt / p.fin_time_constant)
    k[_K_PROP_ALPHA] = 1.0 - math.exp(-dt / p.prop_time_constant)
    k[_K_PROP_MEAN] = p.prop_time_constant / dt * k[_K_PROP_ALPHA]
    k[_K_FIN_MEAN] = p.fin_time_constant / dt * k[_K_FIN_ALPHA]
    k[_K_THRUST] = p.rho * p.prop_diameter**4 * (1.0 - p.thrust_deduction)
    k[_K_WAKE] = 1.0 - p.wake_fraction
    k[_K_PROP_D] = p.prop_diameter
    k[_K_KT0] = p.prop_kt0
    k[_K_KT_SLOPE] = p.prop_kt_slope
    k[_K_REVERSE] = p.reverse_thrust_factor
    k[_K_H] = p.cg_below_cb
    k[_K_WEIGHT] = m * _GRAVITY  # = buoyancy: neutrally buoyant
    k[_K_KP] = m_heave * wn * wn
    k[_K_KD] = 2.0 * m_heave * wn
    k[_K_ALTITUDE] = float(altitude)
    k[_K_DEPTH_MAX] = p.depth_max_force
    k[_K_N_MAX] = p.prop_max_rpm / 60.0
    k[_K_FIN_MAX] = math.radians(p.fin_max_angle_deg)
    return k


def actuator_command(
    constants: np.ndarray, thrust_fraction: float, rudder_deg: float
) -> tuple[float, float]:
    """Commanded (shaft speed [rev/s], rudder angle [rad]) for a thrust fraction and a fin
    angle.

    :param constants: the vector of :func:`vehicle_constants`.
    :param thrust_fraction: in [-1, 1] (clipped), fraction of the maximum thrust (negative
        astern). Thrust goes with the square of the shaft speed, so the shaft is commanded to
        ``sign(f) * sqrt(|f|) * n_max``.
    :param rudder_deg: vertical-fin angle [deg]; positive turns the vehicle right (clockwise
        seen from above). Clipped to the fins' swing limit.
    """
    f = max(-1.0, min(1.0, float(thrust_fraction)))
    shaft = math.copysign(math.sqrt(abs(f)) * float(constants[_K_N_MAX]), f)
    fin_max = float(constants[_K_FIN_MAX])
    return shaft, max(-fin_max, min(fin_max, math.radians(float(rudder_deg))))


# ----------------------------------------------------------------------------------------
# The load kernels (numba; the one source of truth for the vehicle's loads)
# ----------------------------------------------------------------------------------------
@njit(cache=True)
def _signed_square(a: float, b: float, x0: float, x1: float) -> tuple[float, float]:
    """``int f|f|`` and ``int x f|f|`` over ``[x0, x1]`` where ``f = a + b x`` keeps its sign."""
    mid = a + b * 0.5 * (x0 + x1)
    sign = 1.0 if mid >= 0.0 else -1.0
    d1 = x1 - x0
    d2 = x1 * x1 - x0 * x0
    d3 = x1 * x1 * x1 - x0 * x0 * x0
    d4 = x1 * x1 * x1 * x1 - x0 * x0 * x0 * x0
    f2 = a * a * d1 + a * b * d2 + b * b * d3 / 3.0
    xf2 = a * a * d2 / 2.0 + 2.0 * a * b * d3 / 3.0 + b * b * d4 / 4.0
    return sign * f2, sign * xf2


@njit(cache=True)
def _cross_flow(a: float, b: float, half: float) -> tuple[float, float]:
    """Exact integrals of ``f|f|`` and ``x f|f|`` for ``f = a + b x`` over ``x in [-half, half]``.

    Returns ``(int f|f| dx, int x f|f| dx)``; splits at the sign change of ``f`` so each piece
    is a polynomial (no division by ``b`` except to locate the root).
    """
    x0, x1 = -half, half
    if b != 0.0:
        root = -a / b
        if x0 < root < x1:
            i0, j0 = _signed_square(a, b, x0, root)
            i1, j1 = _signed_square(a, b, root, x1)
            return i0 + i1, j0 + j1
    return _signed_square(a, b, x0, x1)


@njit(cache=True)
def _loads(
    k: np.ndarray,
    act: np.ndarray,
    z: float,
    qx: float, qy: float, qz: float, qw: float,
    lx: float, ly: float, lz: float,
    ax: float, ay: float, az: float,
) -> tuple[float, float, float, float, float, float]:  # fmt: skip
    """The total force and torque on the CG over the next physics step, world frame [N, N m]
    (fx, fy, fz, tx, ty, tz); advances the actuator lags and the velocity history in ``act``.

    The loads are second-order accurate in the step ``dt``. Bullet integrates semi-implicitly
    (``v += dt a``, then ``x += dt v``), so the position and attitude it reports are at the
    step's start ``t`` and the velocities are the mean over the step before, i.e. at
    ``t - dt/2``. The loads are evaluated at ``t``: with the attitude as given, the velocities
    extrapolated half a step (``1.5 v - 0.5 v_last``), and each actuator lag at its exact
    mean over the coming step. First-order loads (at the velocities as given) put a 100 s
    random trajectory at 20 Hz 0.4-2.3 m off the converged one; these put it 4-23 cm off
    (``bench/auv_physics.py``).

    :param k: the constants of :func:`vehicle_constants`.
    :param act: the vehicle's state vector (:data:`ACTUATOR_FIELDS`, 13), updated in place.
    :param z: world height of the CG [m].
    :param qx: ``qx, qy, qz, qw``: body-to-world quaternion.
    :param lx: ``lx, ly, lz``: CG velocity over ground, world frame [m/s].
    :param ax: ``ax, ay, az``: angular velocity, world frame [rad/s].
    """
    # Actuator lags, exact over the step: the state moves a fraction a of the gap to the
    # command; the loads see the mean over the step, command - (T / dt) a gap.
    shaft, rudder = act[0], act[1]
    act[0] = shaft + k[_K_PROP_ALPHA] * (act[2] - shaft)
    act[1] = rudder + k[_K_FIN_ALPHA] * (act[3] - rudder)
    n = act[2] + k[_K_PROP_MEAN] * (shaft - act[2])
    delta = act[3] + k[_K_FIN_MEAN] * (rudder - act[3])
    # Velocities at the step's start, from the last two (at t - dt/2 and t - 3 dt/2).
    last_lx, last_ly, last_lz = act[7], act[8], act[9]
    last_ax, last_ay, last_az = act[10], act[11], act[12]
    act[7], act[8], act[9], act[10], act[11], act[12] = lx, ly, lz, ax, ay, az
    lx, ly, lz = 1.5 * lx - 0.5 * last_lx, 1.5 * ly - 0.5 * last_ly, 1.5 * lz - 0.5 * last_lz
    ax, ay, az = 1.5 * ax - 0.5 * last_ax, 1.5 * ay - 0.5 * last_ay, 1.5 * az - 0.5 * last_az
    # Body-to-world rotation matrix R (columns: body axes in world coordinates).
    r00 = 1.0 - 2.0 * (qy * qy + qz * qz)
    r01 = 2.0 * (qx * qy - qz * qw)
    r02 = 2.0 * (qx * qz + qy * qw)
    r10 = 2.0 * (qx * qy + qz * qw)
    r11 = 1.0 - 2.0 * (qx * qx + qz * qz)
    r12 = 2.0 * (qy * qz - qx * qw)
    r20 = 2.0 * (qx * qz - qy * qw)
    r21 = 2.0 * (qy * qz + qx * qw)
    r22 = 1.0 - 2.0 * (qx * qx + qy * qy)
    # Velocity relative to the water and angular velocity, body frame: R^T (.).
    wx, wy, wz = lx - act[4], ly - act[5], lz - act[6]
    u = r00 * wx + r10 * wy + r20 * wz
    v = r01 * wx + r11 * wy + r21 * wz
    w = r02 * wx + r12 * wy + r22 * wz
    p = r00 * ax + r10 * ay + r20 * az
    q = r01 * ax + r11 * ay + r21 * az
    r = r02 * ax + r12 * ay + r22 * az
    speed = math.sqrt(u * u + v * v + w * w)

    # Hull damping about the CB: linear, term i faded by exp(-k_i U_r) (Fossen fades surge
    # and sway, where quadratic drag and lift take over at speed) ...
    fx = -k[_K_DAMP] * math.exp(-k[_K_FADE] * speed) * u - k[_K_SURGE] * abs(u) * u
    fy = -k[_K_DAMP + 1] * math.exp(-k[_K_FADE + 1] * speed) * v
    fz = -k[_K_DAMP + 2] * math.exp(-k[_K_FADE + 2] * speed) * w
    mx = -k[_K_DAMP + 3] * math.exp(-k[_K_FADE + 3] * speed) * p
    my = -k[_K_DAMP + 4] * math.exp(-k[_K_FADE + 4] * speed) * q
    mz = -k[_K_DAMP + 5] * math.exp(-k[_K_FADE + 5] * speed) * r
    # ... and cross-flow drag integrated along the hull (local velocities v + x r, w - x q).
    k_cross = k[_K_CROSS]
    s0, s1 = _cross_flow(v, r, k[_K_HALF])
    fy -= k_cross * s0
    mz -= k_cross * s1
    s0, s1 = _cross_flow(w, -q, k[_K_HALF])
    fz -= k_cross * s0
    my += k_cross * s1

    # Rudder (vertical fins) at x_f: side force q_f C_L(delta) along body y (positive delta
    # pushes the stern to port, turning right; Fossen's -q C_L delta with his y to starboard),
    # drag q_f C_L(delta) |delta| along -x (Fossen's q C_L delta^2). As in Fossen, the fins take
    # the deflection delta as their angle of attack: the inflow angle at the fins,
    # atan((v + x_f r) / u), from sway and yaw rate, is ignored (26 deg in the steady 45 deg
    # turn, which is therefore tighter). The dynamic pressure is q_f = 1/2 rho A u|u| on the
    # surge speed through the water (ours: Fossen's U_rh^2 = u^2 + v^2 has no sign, so the
    # fins would not reverse astern). Lift of a low-aspect-ratio fin (ours),
    # C_L = a delta + c delta |delta|, holds over the 45 deg swing where Fossen's linear
    # a delta holds to about 15 deg. The stern planes stay at 0 deg, so they add no load; fin
    # damping is in the hull terms.
    if delta != 0.0:
        cl = k[_K_FIN_SLOPE] * delta + k[_K_FIN_CROSS] * delta * abs(delta)
        q_fin = k[_K_FIN] * u * abs(u)
        side = q_fin * cl
        fy += side
        fx -= q_fin * cl * delta
        mz += k[_K_FIN_X] * side

    # Propeller thrust along body x, K_T linear in the advance ratio J.
    if n != 0.0:
        advance = k[_K_WAKE] * u * (1.0 if n > 0.0 else -1.0)
        j = max(0.0, advance / (abs(n) * k[_K_PROP_D]))
        kt = max(0.0, k[_K_KT0] - k[_K_KT_SLOPE] * j)
        thrust = k[_K_THRUST] * kt * n * abs(n)
        fx += thrust if n > 0.0 else k[_K_REVERSE] * thrust

    # Move the hydrodynamic loads from the CB (at +h on body z) to the CG: M += r_cb x F.
    h = k[_K_H]
    mx -= h * fy
    my += h * fx
    # Restoring moment of the buoyancy at the CB (the weight acts at the CG): r_cb x B.
    mx -= h * k[_K_WEIGHT] * r21
    my += h * k[_K_WEIGHT] * r20
    # Depth keeping: a PD heave force towards the set altitude, world z, at the CG.
    fz_world = -k[_K_KP] * (z - k[_K_ALTITUDE]) - k[_K_KD] * lz
    fz_world = max(-k[_K_DEPTH_MAX], min(k[_K_DEPTH_MAX], fz_world))
    fx += r20 * fz_world
    fy += r21 * fz_world
    fz += r22 * fz_world

    # Added mass, translational. PyBullet integrates m (dv/dt + w x v) = F_pb (body frame,
    # v = v_r: the current is constant in the world). For a vehicle M_t dv_r/dt + C v_r = F,
    # F_pb = m M_t^-1 (F + M_t (w x v_r) - C v_r): the terms below, then the m / M_t scaling.
    # - Ours (added_mass_coriolis_forces): Kirchhoff's C v_r = w x (M_t v_r), whose added-mass
    #   part is the force half of Fossen's C_A; its moment half, the Munk moment, is left out.
    #   Terms: (M_t (w x v_r) - w x (M_t v_r)) = (c (r v - q w), c r u, -c q u), c = m_a,y - m_a,x.
    # - Fossen's remus100.py zeroes the force half with the Munk moment (CA[0][4], CA[0][5],
    #   CA[1][5], CA[2][4], l.325-334), leaving C v_r = m (w x v_r) + the roll entries
    #   CA[1][3] p = -m_a,z w p and CA[2][3] p = m_a,y v p; the terms are then
    #   (-m_a,x (r v - q w), m_a,y r u, -m_a,z q u) (with m_a,y = m_a,z).
    ca = _K_CA
    fx += k[ca] * (r * v - q * w)
    fy += k[ca + 1] * r * u
    fz -= k[ca + 2] * q * u
    fx, fy, fz = fx * k[_K_SCALE], fy * k[_K_SCALE + 1], fz * k[_K_SCALE + 2]
    mx, my, mz = mx * k[_K_SCALE + 3], my * k[_K_SCALE + 4], mz * k[_K_SCALE + 5]
    return (
        r00 * fx + r01 * fy + r02 * fz,
        r10 * fx + r11 * fy + r12 * fz,
        r20 * fx + r21 * fy + r22 * fz,
        r00 * mx + r01 * my + r02 * mz,
        r10 * mx + r11 * my + r12 * mz,
        r20 * mx + r21 * my + r22 * mz,
    )


@njit(cache=True)
def substep_loads(
    k: np.ndarray,
    act: np.ndarray,
    pos: tuple[float, float, float],
    orn: tuple[float, float, float, float],
    lin: tuple[float, float, float],
    ang: tuple[float, float, float],
) -> tuple[tuple[float, float, float], tuple[float, float, float]]:
    """:func:`_loads` of one vehicle from PyBullet's tuples: ``(force, torque)``, world frame
    [N, N m]; advances ``act`` (13,) (:data:`ACTUATOR_FIELDS`).

    :raises ValueError: ``act`` is not 13 long."""
    if act.shape[0] != _N_ACT:
        raise ValueError("act must have the 13 entries of ACTUATOR_FIELDS")
    f = _loads(k, act, pos[2], orn[0], orn[1], orn[2], orn[3], *lin, *ang)
    return (f[0], f[1], f[2]), (f[3], f[4], f[5])


@njit(cache=True)
def fleet_loads(
    k: np.ndarray,
    act: np.ndarray,
    index: np.ndarray,
    state: np.ndarray,
    force: np.ndarray,
    torque: np.ndarray,
) -> None:
    """:func:`_loads` of the vehicles ``index`` (M,) of a fleet, in one call.

    :param act: (N, 13) state vectors (:data:`ACTUATOR_FIELDS`) of the whole fleet; rows
        ``index`` are advanced.
    :param state: (M, 13) rigid-body states (:data:`STATE_FIELDS`) of those vehicles, in the
        order of ``index``.
    :param force: (M, 3) output, world frame [N].
    :param torque: (M, 3) output, world frame [N m].
    :raises ValueError: ``act`` does not have 13 columns, or ``state`` is shorter than
        ``index``.
    """
    if act.shape[1] != _N_ACT:
        raise ValueError("act must have the 13 columns of ACTUATOR_FIELDS")
    if state.shape[0] < index.shape[0]:
        raise ValueError("state needs one row per index")
    for j in range(index.shape[0]):
        s = state[j]
        f = _loads(
            k, act[index[j]], s[2], s[3], s[4], s[5], s[6], s[7], s[8], s[9], s[10], s[11], s[12]
        )
        force[j, 0] = f[0]
        force[j, 1] = f[1]
        force[j, 2] = f[2]
        torque[j, 0] = f[3]
        torque[j, 1] = f[4]
        torque[j, 2] = f[5]


@njit(cache=True)
def fleet_integrate(
    k: np.ndarray,
    act: np.ndarray,
    index: np.ndarray,
    state: np.ndarray,
    n_steps: int,
    mass: float,
    inertia: np.ndarray,
    dt: float,
) -> None:
    """``n_steps`` physics steps of the vehicles ``index`` (M,) of a fleet in one call: each
    step the loads of :func:`_loads` and Bullet's rigid-body step
    (:func:`~reef_sb3.envs.rigid_body.base_step`), as PyBullet would apply them.

    :param act: (N, 13) state vectors (:data:`ACTUATOR_FIELDS`) of the whole fleet; rows
        ``index`` are advanced.
    :param state: (N, 13) rigid-body states (:data:`STATE_FIELDS`) of the whole fleet; rows
        ``index`` are advanced in place.
    :param inertia: (3,) principal moments of inertia about the CG [kg m^2].
    :raises ValueError: ``act`` or ``state`` does not have 13 columns.
    """
    if act.shape[1] != _N_ACT or state.shape[1] != _N_STATE:
        raise ValueError("act and state must have the 13 columns of their fields")
    i0, i1, i2 = inertia[0], inertia[1], inertia[2]
    for j in range(index.shape[0]):
        a, s = act[index[j]], state[index[j]]
        for _ in range(n_steps):
            f = _loads(k, a, s[2], s[3], s[4], s[5], s[6], s[7], s[8], s[9], s[10], s[11], s[12])
            base_step(s, f[0], f[1], f[2], f[3], f[4], f[5], mass, i0, i1, i2, dt)
