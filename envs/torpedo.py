"""The torpedo AUV as one PyBullet rigid body, with Fossen-style hydrodynamics.

This module holds the physics only; the Gymnasium API lives in :mod:`reef_sb3.envs.reef_auv`.

Frames: the *world* frame has x east, y north, z up (the seabed is the plane z = 0); the
*body* frame has x forward along the hull, y to port (left), z up. The body's origin in
PyBullet is its centre of gravity (CG); the centre of buoyancy (CB), about which Fossen writes
the hydrodynamic loads, lies ``cg_below_cb`` above it.

Every physics step applies exactly one force and one torque (world frame, at the CG):

* restoring loads: weight at the CG and buoyancy at the CB (neutrally buoyant, self-righting);
* thrust along body x from a propeller with a K_T(J) curve and a first-order shaft lag;
* rudder (vertical fins) lift and drag, non-linear in the fin angle up to the 45 deg swing;
* hull damping: linear (fading with speed), quadratic surge drag, and the cross-flow drag
  integrated exactly along the hull;
* a depth-keeping heave force (an idealised controller that belongs to the vehicle).

All hydrodynamic loads act on the velocity relative to the water, ``v_r = v - v_current``,
so a passive vehicle drifts with the current. Added mass is modelled by scaling each
body-frame load component by ``m / (m + m_a)`` (diagonal added mass) and adding the
translational added-mass Coriolis terms; the Munk moment is left out, as Fossen does.
PyBullet's gravity is off and its default damping (0.04) is zeroed, so these are the only
loads.
"""

from __future__ import annotations

import math

import pybullet
from pybullet_utils.bullet_client import BulletClient

from reef_sb3.envs.torpedo_params import TorpedoParams

_WORLD = pybullet.WORLD_FRAME
_GRAVITY = 9.81  # [m/s^2]


class TorpedoAUV:
    """A torpedo AUV in a PyBullet world, stepped at ``pyb_freq`` with explicit loads.

    :param client: the PyBullet client that owns the body (the env owns the client).
    :param params: vehicle parameters, SI units.
    :param pyb_freq: physics frequency [Hz].
    :param altitude: depth-keeping set point, height of the CG above the seabed [m].
    """

    def __init__(
        self,
        client: BulletClient,
        params: TorpedoParams,
        pyb_freq: float,
        altitude: float,
        visual: bool = False,
    ) -> None:
        self.client = client
        self.params = params
        self.dt = 1.0 / pyb_freq
        self.altitude = float(altitude)
        self._cid = client._client
        client.setGravity(0.0, 0.0, 0.0)
        client.setPhysicsEngineParameter(fixedTimeStep=self.dt, numSubSteps=0)
        visual_shape = -1
        if visual:
            visual_shape = client.createVisualShape(
                pybullet.GEOM_CAPSULE,
                radius=params.diameter / 2,
                length=params.length - params.diameter,
                rgbaColor=(1.0, 0.85, 0.1, 1.0),
                visualFramePosition=(0.0, 0.0, params.cg_below_cb),
                visualFrameOrientation=pybullet.getQuaternionFromEuler((0.0, math.pi / 2, 0.0)),
            )
        self.body = client.createMultiBody(
            baseMass=params.mass,
            baseCollisionShapeIndex=-1,
            baseVisualShapeIndex=visual_shape,
            basePosition=(0.0, 0.0, self.altitude),
        )
        client.changeDynamics(
            self.body,
            -1,
            linearDamping=0.0,
            angularDamping=0.0,
            localInertiaDiagonal=params.inertia,
            activationState=pybullet.ACTIVATION_STATE_DISABLE_SLEEPING,
        )
        self._precompute()
        self.thrust_command = 0.0
        self.rudder_command = 0.0
        self.current = (0.0, 0.0, 0.0)
        self.reset((0.0, 0.0), 0.0)

    def _precompute(self) -> None:
        """Turn the parameters into the plain-float constants of the substep."""
        p = self.params
        m = p.mass
        ix, iy, iz = p.inertia
        ma = p.added_mass
        self._scale = (
            m / (m + ma[0]), m / (m + ma[1]), m / (m + ma[2]),
            ix / (ix + ma[3]), iy / (iy + ma[4]), iz / (iz + ma[5]),
        )  # fmt: skip
        if abs(ma[1] - ma[2]) > 1e-9:
            raise ValueError("the torpedo model needs equal sway and heave added mass")
        self._added_mass_difference = ma[1] - ma[0]
        self._lin_damp = p.linear_damping
        self._k_surge = 0.5 * p.rho * p.hull_drag_area
        self._k_cross = 0.5 * p.rho * p.cross_flow_cd * p.diameter
        self._half_len = 0.5 * p.length
        self._k_fin = 0.5 * p.rho * p.fin_area
        self._fin_max = math.radians(p.fin_max_angle_deg)
        self._fin_alpha = 1.0 - math.exp(-self.dt / p.fin_time_constant)
        self._prop_alpha = 1.0 - math.exp(-self.dt / p.prop_time_constant)
        self._n_max = p.prop_max_rpm / 60.0
        self._k_thrust = p.rho * p.prop_diameter**4 * (1.0 - p.thrust_deduction)
        self._weight = m * _GRAVITY  # = buoyancy: neutrally buoyant
        m_heave = m + ma[2]
        wn = p.depth_natural_freq
        self._kp_depth = m_heave * wn * wn
        self._kd_depth = 2.0 * m_heave * wn

    # ------------------------------------------------------------------------------------
    def reset(self, position_xy: tuple[float, float], heading: float) -> None:
        """Place the vehicle at rest, level, at ``position_xy`` (world, m) and ``heading``
        (rad, counter-clockwise from world +x), with actuators at rest."""
        self.client.resetBasePositionAndOrientation(
            self.body,
            (float(position_xy[0]), float(position_xy[1]), self.altitude),
            pybullet.getQuaternionFromEuler((0.0, 0.0, float(heading))),
        )
        self.client.resetBaseVelocity(self.body, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0))
        self.shaft_speed = 0.0  # propeller speed [rev/s], signed
        self.rudder_angle = 0.0  # [rad], positive pushes the stern to port: turns right

    def command(self, thrust_fraction: float, rudder_deg: float) -> None:
        """Set actuator commands held until the next call.

        :param thrust_fraction: in [-1, 1], fraction of the maximum thrust (negative astern).
            Thrust goes with the square of the shaft speed, so the shaft is commanded to
            ``sign(f) * sqrt(|f|) * n_max``.
        :param rudder_deg: vertical-fin angle [deg]; positive turns the vehicle right
            (clockwise seen from above). Clipped to the fins' swing limit.
        """
        f = max(-1.0, min(1.0, float(thrust_fraction)))
        self.thrust_command = math.copysign(math.sqrt(abs(f)) * self._n_max, f)
        rudder = math.radians(float(rudder_deg))
        self.rudder_command = max(-self._fin_max, min(self._fin_max, rudder))

    def set_current(self, current: tuple[float, float, float]) -> None:
        """Set the water velocity, world frame [m/s], constant until changed."""
        self.current = (float(current[0]), float(current[1]), float(current[2]))

    def advance(self, n_steps: int) -> None:
        """Run ``n_steps`` physics steps of ``dt`` seconds with the current commands."""
        body, cid = self.body, self._cid
        get_pose = pybullet.getBasePositionAndOrientation
        get_velocity = pybullet.getBaseVelocity
        apply_force = pybullet.applyExternalForce
        apply_torque = pybullet.applyExternalTorque
        step = pybullet.stepSimulation
        for _ in range(n_steps):
            self.shaft_speed += self._prop_alpha * (self.thrust_command - self.shaft_speed)
            self.rudder_angle += self._fin_alpha * (self.rudder_command - self.rudder_angle)
            pos, orn = get_pose(body, cid)
            lin, ang = get_velocity(body, cid)
            force, torque = self._loads(pos[2], orn, lin, ang)
            apply_force(body, -1, force, pos, _WORLD, cid)
            apply_torque(body, -1, torque, _WORLD, cid)
            step(cid)

    # ------------------------------------------------------------------------------------
    def _loads(
        self,
        z: float,
        orn: tuple[float, float, float, float],
        lin: tuple[float, float, float],
        ang: tuple[float, float, float],
    ) -> tuple[tuple[float, float, float], tuple[float, float, float]]:
        """Total force and torque on the CG, world frame [N, N m].

        :param z: world height of the CG [m].
        :param orn: body-to-world quaternion (x, y, z, w).
        :param lin: CG velocity over ground, world frame [m/s].
        :param ang: angular velocity, world frame [rad/s].
        """
        qx, qy, qz, qw = orn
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
        cx, cy, cz = self.current
        wx, wy, wz = lin[0] - cx, lin[1] - cy, lin[2] - cz
        u = r00 * wx + r10 * wy + r20 * wz
        v = r01 * wx + r11 * wy + r21 * wz
        w = r02 * wx + r12 * wy + r22 * wz
        p = r00 * ang[0] + r10 * ang[1] + r20 * ang[2]
        q = r01 * ang[0] + r11 * ang[1] + r21 * ang[2]
        r = r02 * ang[0] + r12 * ang[1] + r22 * ang[2]
        speed = math.sqrt(u * u + v * v + w * w)

        # Hull damping about the CB: linear (surge, sway, yaw fade as exp(-3 U_r), as in
        # Fossen, where drag and lift dominate at speed) ...
        d = self._lin_damp
        fade = math.exp(-3.0 * speed)
        fx = -d[0] * fade * u - self._k_surge * abs(u) * u
        fy = -d[1] * fade * v
        fz = -d[2] * w
        mx = -d[3] * p
        my = -d[4] * q
        mz = -d[5] * fade * r
        # ... and cross-flow drag integrated along the hull (local velocities v + x r, w - x q).
        s0, s1 = _cross_flow(v, r, self._half_len)
        fy -= self._k_cross * s0
        mz -= self._k_cross * s1
        s0, s1 = _cross_flow(w, -q, self._half_len)
        fz -= self._k_cross * s0
        my += self._k_cross * s1

        # Rudder (vertical fins) at x_f, in the surge flow as in Fossen: side force
        # -q_f C_L(delta) along body y (positive delta pushes the stern to port, turning right),
        # drag q_f C_L(delta) |delta| along -x, q_f = 1/2 rho A u|u| (reversed astern). The
        # stern planes stay at 0 deg, so they add no load; fin damping is in the hull terms.
        side, drag = self._rudder(u)
        fy += side
        fx -= drag
        mz += self.params.fin_x * side

        # Propeller thrust along body x, K_T linear in the advance ratio J.
        n = self.shaft_speed
        if n != 0.0:
            p_ = self.params
            advance = (1.0 - p_.wake_fraction) * u * (1.0 if n > 0.0 else -1.0)
            j = max(0.0, advance / (abs(n) * p_.prop_diameter))
            kt = max(0.0, p_.prop_kt0 - p_.prop_kt_slope * j)
            thrust = self._k_thrust * kt * n * abs(n)
            fx += thrust if n > 0.0 else p_.reverse_thrust_factor * thrust

        # Move the hydrodynamic loads from the CB (at +h on body z) to the CG: M += r_cb x F.
        h = self.params.cg_below_cb
        mx -= h * fy
        my += h * fx
        # Restoring moment of the buoyancy at the CB (the weight acts at the CG): r_cb x B.
        mx -= h * self._weight * r21
        my += h * self._weight * r20
        # Depth keeping: a PD heave force towards the set altitude, world z, at the CG.
        fz_world = -self._kp_depth * (z - self.altitude) - self._kd_depth * lin[2]
        fz_world = max(-self.params.depth_max_force, min(self.params.depth_max_force, fz_world))
        fx += r20 * fz_world
        fy += r21 * fz_world
        fz += r22 * fz_world

        # Added mass. PyBullet integrates m (dv/dt + w x v) = F; the vehicle obeys
        # M_t dv_r/dt + w x (M_t v_r) = F (Fossen's C_A without the Munk moment, which he
        # zeroes). Adding M_t (w x v_r) - w x (M_t v_r) and scaling by m / M_t gives that.
        dm = self._added_mass_difference  # m_a,y - m_a,x (= m_a,z - m_a,x)
        fx += dm * (r * v - q * w)
        fy += dm * r * u
        fz -= dm * q * u
        k = self._scale
        fx, fy, fz = fx * k[0], fy * k[1], fz * k[2]
        mx, my, mz = mx * k[3], my * k[4], mz * k[5]
        force = (
            r00 * fx + r01 * fy + r02 * fz,
            r10 * fx + r11 * fy + r12 * fz,
            r20 * fx + r21 * fy + r22 * fz,
        )
        torque = (
            r00 * mx + r01 * my + r02 * mz,
            r10 * mx + r11 * my + r12 * mz,
            r20 * mx + r21 * my + r22 * mz,
        )
        return force, torque

    def _rudder(self, u: float) -> tuple[float, float]:
        """Side force (body y) and drag (along body -x, signed with ``u``) of the rudder [N]
        at surge velocity ``u`` relative to the water [m/s].

        Lift of a low-aspect-ratio fin, ``C_L = a*delta + c*delta*|delta|``, which holds over
        the fins' 45 deg swing where Fossen's linear ``a*delta`` holds to about 15 deg.
        """
        delta = self.rudder_angle
        if delta == 0.0:
            return 0.0, 0.0
        p = self.params
        cl = p.fin_lift_slope * delta + p.fin_cross_flow * delta * abs(delta)
        q = self._k_fin * u * abs(u)
        return q * cl, q * cl * delta

    # ------------------------------------------------------------------------------------
    def state(self) -> tuple[tuple[float, ...], float, tuple[float, ...], tuple[float, ...]]:
        """Return (CG position world [m], heading [rad], velocity over ground world [m/s],
        angular velocity world [rad/s]). Heading is the angle of body x in the world xy
        plane, counter-clockwise from east."""
        pos, orn = pybullet.getBasePositionAndOrientation(self.body, self._cid)
        lin, ang = pybullet.getBaseVelocity(self.body, self._cid)
        qx, qy, qz, qw = orn
        heading = math.atan2(2.0 * (qx * qy + qz * qw), 1.0 - 2.0 * (qy * qy + qz * qz))
        return pos, heading, lin, ang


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


def _signed_square(a: float, b: float, x0: float, x1: float) -> tuple[float, float]:
    """``int f|f|`` and ``int x f|f|`` over ``[x0, x1]`` where ``f = a + b x`` keeps its sign."""
    mid = a + b * 0.5 * (x0 + x1)
    sign = 1.0 if mid >= 0.0 else -1.0
    d1 = x1 - x0
    d2 = x1 * x1 - x0 * x0
    d3 = x1**3 - x0**3
    d4 = x1**4 - x0**4
    f2 = a * a * d1 + a * b * d2 + b * b * d3 / 3.0
    xf2 = a * a * d2 / 2.0 + 2.0 * a * b * d3 / 3.0 + b * b * d4 / 4.0
    return sign * f2, sign * xf2
