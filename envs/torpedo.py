"""The torpedo AUV as rigid bodies: one vehicle in a PyBullet world (:class:`TorpedoAUV`), N
in one PyBullet world (:class:`TorpedoFleet`), or N integrated by compiled kernels that
reproduce PyBullet's step (:class:`NumbaTorpedoFleet`). Each physics step applies the force
and torque that the kernels of :mod:`reef_sb3.envs.torpedo_loads` compute (frames, loads and
their sources are described there).
"""

from __future__ import annotations

import math
from array import array
from collections.abc import Sequence

import numpy as np
import pybullet
from numba import njit
from pybullet_utils.bullet_client import BulletClient

from reef_sb3.envs.torpedo_loads import (
    ACTUATOR_FIELDS,
    STATE_FIELDS,
    actuator_command,
    fleet_integrate,
    fleet_loads,
    substep_loads,
    vehicle_constants,
)
from reef_sb3.envs.torpedo_params import TorpedoParams

_WORLD = pybullet.WORLD_FRAME


# ----------------------------------------------------------------------------------------
# Bodies
# ----------------------------------------------------------------------------------------
def _setup_world(client: BulletClient, dt: float) -> None:
    """No gravity (the loads hold the weight and buoyancy), fixed time step ``dt`` [s]."""
    client.setGravity(0.0, 0.0, 0.0)
    client.setPhysicsEngineParameter(fixedTimeStep=dt, numSubSteps=0)


def _create_body(
    client: BulletClient, params: TorpedoParams, position: Sequence[float], visual: bool
) -> int:
    """One vehicle body at ``position`` (world, m): its mass and inertia, no collision shape,
    PyBullet's damping zeroed, never asleep; a capsule to look at if ``visual``."""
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
    body = client.createMultiBody(
        baseMass=params.mass,
        baseCollisionShapeIndex=-1,
        baseVisualShapeIndex=visual_shape,
        basePosition=tuple(float(x) for x in position),
    )
    client.changeDynamics(
        body,
        -1,
        linearDamping=0.0,
        angularDamping=0.0,
        localInertiaDiagonal=params.inertia,
        activationState=pybullet.ACTIVATION_STATE_DISABLE_SLEEPING,
    )
    return body


def _start_state(
    act: np.ndarray, position: Sequence[float], altitude: float, heading: float
) -> np.ndarray:
    """The rigid-body state row (:data:`STATE_FIELDS`, 13) of a vehicle placed level at
    ``position`` (world x, y [m]) and ``altitude`` [m], heading ``heading`` [rad]
    counter-clockwise from world +x, moving with the water: its velocity over ground is the
    horizontal part of the current in ``act`` (world frame), with no rotation. In its state
    vector ``act`` (13,), the actuators come to rest and the velocity history becomes that
    velocity."""
    velocity = (float(act[4]), float(act[5]), 0.0)
    act[0:2] = 0.0
    act[7:10] = velocity
    act[10:13] = 0.0
    return np.array([
        float(position[0]), float(position[1]), float(altitude),
        *pybullet.getQuaternionFromEuler((0.0, 0.0, float(heading))),
        *velocity, 0.0, 0.0, 0.0,
    ])  # fmt: skip


def _place(
    client: BulletClient,
    body: int,
    act: np.ndarray,
    position: Sequence[float],
    altitude: float,
    heading: float,
) -> None:
    """Put ``body`` where :func:`_start_state` places a vehicle (``act`` follows)."""
    state = _start_state(act, position, altitude, heading).tolist()
    client.resetBasePositionAndOrientation(body, state[:3], state[3:7])
    client.resetBaseVelocity(body, state[7:10], state[10:13])


def _carry_with_water(
    act: np.ndarray, current: Sequence[float], lin: Sequence[float]
) -> tuple[float, float, float]:
    """Change the water velocity in ``act`` (13,) to ``current`` (world frame [m/s]) between
    two physics steps, carrying the vehicle with the water: return its new velocity over
    ground (world [m/s]), ``lin`` changed by the current's change, and change the velocity
    history in ``act`` alike; its angular velocity is kept (the caller sets both).

    This is how a neutrally buoyant body meets a change of a spatially uniform flow: with the
    pressure gradient that accelerates the water (Froude-Krylov force, rho V dc/dt = m dc/dt
    for a body that weighs its displaced water) and the added-mass force m_a (dc/dt - dv/dt),
    (m + m_a) dv_r/dt = F(v_r): the velocity through the water v_r, and so every load, is
    not changed by the current's change (docs/design.md#time-varying-currents)."""
    cx, cy, cz = current
    old = act[4:10].tolist()
    dx, dy, dz = cx - old[0], cy - old[1], cz - old[2]
    act[4:10] = (cx, cy, cz, old[3] + dx, old[4] + dy, old[5] + dz)
    return lin[0] + dx, lin[1] + dy, lin[2] + dz


class TorpedoAUV:
    """A torpedo AUV in a PyBullet world, stepped at ``pyb_freq`` with explicit loads.

    :param client: the PyBullet client that owns the body (the env owns the client).
    :param params: vehicle parameters, SI units.
    :param pyb_freq: physics frequency [Hz].
    :param altitude: depth-keeping set point, height of the CG above the seabed [m].
    :param visual: give the body a capsule to look at (PyBullet's GUI).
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
        self.constants = vehicle_constants(params, pyb_freq, altitude)
        self._cid = client._client
        _setup_world(client, self.dt)
        self.body = _create_body(client, params, (0.0, 0.0, self.altitude), visual)
        self.actuators = np.zeros(len(ACTUATOR_FIELDS))
        """(13,) actuator, current and velocity-history state (:data:`ACTUATOR_FIELDS`),
        read and advanced by the kernel."""
        self.reset((0.0, 0.0), 0.0)

    # ------------------------------------------------------------------------------------
    def reset(self, position_xy: tuple[float, float], heading: float) -> None:
        """Place the vehicle level at ``position_xy`` (world, m) and ``heading`` (rad,
        counter-clockwise from world +x), moving with the water (velocity over ground = the
        horizontal part of :attr:`current`, set it first), not rotating, actuators at rest."""
        _place(self.client, self.body, self.actuators, position_xy, self.altitude, heading)

    def command(self, thrust_fraction: float, rudder_deg: float) -> None:
        """Set actuator commands held until the next call (see :func:`actuator_command`)."""
        self.actuators[2:4] = actuator_command(self.constants, thrust_fraction, rudder_deg)

    def set_current(self, current: tuple[float, float, float]) -> None:
        """Set the water velocity, world frame [m/s], constant until changed. The loads see
        it at once; the vehicle starts moving with it at the next :meth:`reset`."""
        self.actuators[4:7] = (float(current[0]), float(current[1]), float(current[2]))

    def change_current(self, current: Sequence[float]) -> None:
        """Change the water velocity to ``current``, world frame [m/s], between physics steps,
        carrying the vehicle with the water (:func:`_carry_with_water`): its motion through
        the water goes on as before."""
        lin, ang = pybullet.getBaseVelocity(self.body, self._cid)
        velocity = _carry_with_water(self.actuators, current, lin)
        pybullet.resetBaseVelocity(self.body, velocity, ang, physicsClientId=self._cid)

    @property
    def current(self) -> tuple[float, float, float]:
        """The water velocity, world frame [m/s]."""
        cx, cy, cz = self.actuators[4:7].tolist()
        return cx, cy, cz

    @property
    def shaft_speed(self) -> float:
        """Propeller speed [rev/s], signed."""
        return float(self.actuators[0])

    @property
    def rudder_angle(self) -> float:
        """Rudder angle [rad]; positive pushes the stern to port (turns right)."""
        return float(self.actuators[1])

    def advance(self, n_steps: int) -> None:
        """Run ``n_steps`` physics steps of ``dt`` seconds with the current commands."""
        body, cid, k, act = self.body, self._cid, self.constants, self.actuators
        get_pose = pybullet.getBasePositionAndOrientation
        get_velocity = pybullet.getBaseVelocity
        apply_force = pybullet.applyExternalForce
        apply_torque = pybullet.applyExternalTorque
        step = pybullet.stepSimulation
        loads = substep_loads
        for _ in range(n_steps):
            pos, orn = get_pose(body, cid)
            lin, ang = get_velocity(body, cid)
            force, torque = loads(k, act, pos, orn, lin, ang)
            apply_force(body, -1, force, pos, _WORLD, cid)
            apply_torque(body, -1, torque, _WORLD, cid)
            step(cid)

    # ------------------------------------------------------------------------------------
    def raw_state(
        self,
    ) -> tuple[tuple[float, float, float], tuple[float, ...], tuple[float, ...], tuple[float, ...]]:
        """PyBullet's (CG position world [m], body-to-world quaternion (x, y, z, w), velocity
        over ground world [m/s], angular velocity world [rad/s])."""
        pos, orn = pybullet.getBasePositionAndOrientation(self.body, self._cid)
        lin, ang = pybullet.getBaseVelocity(self.body, self._cid)
        return pos, orn, lin, ang

    def state(self) -> tuple[tuple[float, ...], float, tuple[float, ...], tuple[float, ...]]:
        """Return (CG position world [m], heading [rad], velocity over ground world [m/s],
        angular velocity world [rad/s]). Heading is the angle of body x in the world xy
        plane, counter-clockwise from east."""
        pos, orn, lin, ang = self.raw_state()
        return pos, quaternion_heading(*orn), lin, ang


@njit(cache=True)
def quaternion_heading(qx: float, qy: float, qz: float, qw: float) -> float:
    """Heading [rad] of body x in the world xy plane, counter-clockwise from east, of the
    body-to-world quaternion (x, y, z, w)."""
    return math.atan2(2.0 * (qx * qy + qz * qw), 1.0 - 2.0 * (qy * qy + qz * qz))


class TorpedoFleet:
    """N torpedo AUVs in one PyBullet world (one body each, no collision shapes, so no
    contact), stepped together at ``pyb_freq`` with the loads of :func:`fleet_loads`.

    Vehicle ``i`` lives around its own world origin ``origins[i]``; origins should lie far
    apart (tens of metres), as Bullet's broadphase costs grow with the number of bodies whose
    bounds overlap, even without collision shapes.

    The fleet keeps every vehicle's rigid-body state of the last read in :attr:`state`, so a
    step reads each body's state once per physics step: the first physics step of
    :meth:`advance` uses the state read after the previous one (by :meth:`read`). This holds
    while nothing else moves the bodies, which is why the fleet owns its client.

    :param client: the PyBullet client (owned by the caller, used only by this fleet).
    :param params: vehicle parameters, SI units (the same for every vehicle).
    :param pyb_freq: physics frequency [Hz].
    :param altitude: depth-keeping set point, height of the CG above the seabed [m].
    :param origins: (N, 2) world positions of the vehicles' start points [m].
    """

    def __init__(
        self,
        client: BulletClient,
        params: TorpedoParams,
        pyb_freq: float,
        altitude: float,
        origins: np.ndarray,
    ) -> None:
        self.client = client
        self.params = params
        self.dt = 1.0 / pyb_freq
        self.altitude = float(altitude)
        self.constants = vehicle_constants(params, pyb_freq, altitude)
        self.origins = np.asarray(origins, dtype=np.float64)
        self._cid = client._client
        _setup_world(client, self.dt)
        n = len(self.origins)
        self.bodies = [
            _create_body(client, params, (x, y, self.altitude), False)
            for x, y in self.origins.tolist()
        ]
        self.actuators = np.zeros((n, len(ACTUATOR_FIELDS)))
        """(N, 13) actuator, current and velocity-history states (:data:`ACTUATOR_FIELDS`)."""
        self.state = np.zeros((n, len(STATE_FIELDS)))
        """(N, 13) rigid-body states (:data:`STATE_FIELDS`) of the last :meth:`read`."""
        self._asleep = np.zeros(n, dtype=bool)
        self._force = np.zeros((n, 3))
        self._torque = np.zeros((n, 3))
        self.read(np.arange(n))

    def __len__(self) -> int:
        return len(self.bodies)

    def reset(self, i: int, position_xy: Sequence[float], heading: float) -> None:
        """Place vehicle ``i`` level at ``position_xy`` (world, m) and ``heading`` (rad),
        moving with the water (velocity over ground = the horizontal part of its current in
        :attr:`actuators`, set it first), not rotating, actuators at rest. Call :meth:`read`
        before the next :meth:`advance`.

        :raises RuntimeError: the vehicle is frozen (:meth:`wake` it first).
        """
        if self._asleep[i]:
            raise RuntimeError(f"vehicle {i} is frozen: wake() the fleet before reset()")
        _place(self.client, self.bodies[i], self.actuators[i], position_xy, self.altitude, heading)

    def freeze(self, i: int) -> None:
        """Stop vehicle ``i`` and put its body to sleep, so the world's steps skip it (it
        costs nearly nothing until :meth:`wake`)."""
        body = self.bodies[i]
        self.client.resetBaseVelocity(body, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0))
        self.client.changeDynamics(
            body, -1, activationState=pybullet.ACTIVATION_STATE_ENABLE_SLEEPING
        )
        self.client.changeDynamics(body, -1, activationState=pybullet.ACTIVATION_STATE_SLEEP)
        self._asleep[i] = True

    def wake(self) -> None:
        """Wake every frozen vehicle.

        Bullet integrates a woken body only from the second world step after waking, so this
        steps the world once, without loads: every vehicle moves on by one physics step.
        Call it only before placing every vehicle anew with :meth:`reset`.
        """
        asleep = np.flatnonzero(self._asleep).tolist()
        for i in asleep:
            for state in (
                pybullet.ACTIVATION_STATE_DISABLE_SLEEPING,
                pybullet.ACTIVATION_STATE_WAKE_UP,
            ):
                self.client.changeDynamics(self.bodies[i], -1, activationState=state)
        if asleep:
            pybullet.stepSimulation(self._cid)
        self._asleep[:] = False

    def change_current(self, i: int, current: Sequence[float]) -> None:
        """Change vehicle ``i``'s water velocity to ``current``, world frame [m/s], between
        physics steps, carrying it with the water as :meth:`TorpedoAUV.change_current` does;
        its row of :attr:`state` follows."""
        state = self.state[i]
        state[7:10] = _carry_with_water(self.actuators[i], current, state[7:10].tolist())
        pybullet.resetBaseVelocity(
            self.bodies[i], state[7:10].tolist(), state[10:13].tolist(), physicsClientId=self._cid
        )

    def read(self, index: np.ndarray) -> np.ndarray:
        """Read the rigid-body states of the vehicles ``index`` (M,) from PyBullet into
        :attr:`state` and return them, (M, 13) in the order of ``index``."""
        cid = self._cid
        get_pose = pybullet.getBasePositionAndOrientation
        get_velocity = pybullet.getBaseVelocity
        bodies = self.bodies
        flat: list[float] = []
        for i in index.tolist():
            pos, orn = get_pose(bodies[i], cid)
            lin, ang = get_velocity(bodies[i], cid)
            flat += pos
            flat += orn
            flat += lin
            flat += ang
        rows = np.frombuffer(array("d", flat)).reshape(len(index), len(STATE_FIELDS))
        self.state[index] = rows
        return rows

    def advance(self, n_steps: int, index: np.ndarray) -> np.ndarray:
        """Run ``n_steps`` physics steps with the current commands, applying loads to the
        vehicles ``index`` (M,) only, then read their states.

        :param index: increasing vehicle indices (int64); every other vehicle should be
            frozen (:meth:`freeze`), as it gets no loads.
        :return: (M, 13) states after the steps, in the order of ``index`` (also in
            :attr:`state`).
        """
        cid, k, act = self._cid, self.constants, self.actuators
        get_pose = pybullet.getBasePositionAndOrientation
        get_velocity = pybullet.getBaseVelocity
        apply_force = pybullet.applyExternalForce
        apply_torque = pybullet.applyExternalTorque
        step = pybullet.stepSimulation
        m = len(index)
        bodies = [self.bodies[i] for i in index.tolist()]
        force, torque = self._force[:m], self._torque[:m]
        state = self.state[index]
        positions = state[:, :3].tolist()
        for s in range(n_steps):
            if s:
                flat: list[float] = []
                positions = []
                for body in bodies:
                    pos, orn = get_pose(body, cid)
                    lin, ang = get_velocity(body, cid)
                    positions.append(pos)
                    flat += pos
                    flat += orn
                    flat += lin
                    flat += ang
                state = np.frombuffer(array("d", flat)).reshape(m, len(STATE_FIELDS))
            fleet_loads(k, act, index, state, force, torque)
            for body, pos, f, t in zip(
                bodies, positions, force.tolist(), torque.tolist(), strict=True
            ):
                apply_force(body, -1, f, pos, _WORLD, cid)
                apply_torque(body, -1, t, _WORLD, cid)
            step(cid)
        return self.read(index)


class NumbaTorpedoFleet:
    """N torpedo AUVs integrated by compiled kernels, without PyBullet: the interface and
    the dynamics of :class:`TorpedoFleet`, at a fraction of its cost.

    Each physics step applies the loads of :func:`~reef_sb3.envs.torpedo_loads._loads` and
    the rigid-body step PyBullet would take (:func:`~reef_sb3.envs.rigid_body.base_step`,
    Bullet's arithmetic reproduced); all vehicles and all physics steps of a control step are
    one call (:func:`~reef_sb3.envs.torpedo_loads.fleet_integrate`). A vehicle follows the
    trajectory of :class:`TorpedoAUV` in its own PyBullet world to round-off
    (``tests/test_auv_vec_env.py``). Vehicles do not interact, so :attr:`origins` only set
    where each starts.

    :param params: vehicle parameters, SI units (the same for every vehicle).
    :param pyb_freq: physics frequency [Hz].
    :param altitude: depth-keeping set point, height of the CG above the seabed [m].
    :param origins: (N, 2) world positions of the vehicles' start points [m].
    """

    def __init__(
        self, params: TorpedoParams, pyb_freq: float, altitude: float, origins: np.ndarray
    ) -> None:
        self.params = params
        self.dt = 1.0 / pyb_freq
        self.altitude = float(altitude)
        self.constants = vehicle_constants(params, pyb_freq, altitude)
        self.origins = np.asarray(origins, dtype=np.float64)
        n = len(self.origins)
        self.actuators = np.zeros((n, len(ACTUATOR_FIELDS)))
        """(N, 13) actuator, current and velocity-history states (:data:`ACTUATOR_FIELDS`)."""
        self.state = np.zeros((n, len(STATE_FIELDS)))
        """(N, 13) rigid-body states (:data:`STATE_FIELDS`), the vehicles' own (no copy)."""
        self.state[:, :2] = self.origins
        self.state[:, 2] = self.altitude
        self.state[:, 6] = 1.0
        self._mass = float(params.mass)
        self._inertia = np.asarray(params.inertia, dtype=np.float64)

    def __len__(self) -> int:
        return len(self.state)

    def reset(self, i: int, position_xy: Sequence[float], heading: float) -> None:
        """Place vehicle ``i`` as :meth:`TorpedoFleet.reset` does."""
        self.state[i] = _start_state(self.actuators[i], position_xy, self.altitude, heading)

    def freeze(self, i: int) -> None:
        """Stop vehicle ``i`` (zero velocities); it moves only when :meth:`advance` is given
        its index, which costs a frozen vehicle nothing."""
        self.state[i, 7:13] = 0.0

    def wake(self) -> None:
        """Nothing to do: a vehicle is simulated exactly when :meth:`advance` names it."""

    def change_current(self, i: int, current: Sequence[float]) -> None:
        """Change vehicle ``i``'s water velocity as :meth:`TorpedoFleet.change_current`."""
        state = self.state[i]
        state[7:10] = _carry_with_water(self.actuators[i], current, state[7:10].tolist())

    def read(self, index: np.ndarray) -> np.ndarray:
        """(M, 13) copy of the rigid-body states of the vehicles ``index`` (M,)."""
        return self.state[index]

    def advance(self, n_steps: int, index: np.ndarray) -> np.ndarray:
        """Run ``n_steps`` physics steps of the vehicles ``index`` (M,) with their current
        commands; return their (M, 13) states after the steps, in the order of ``index``."""
        fleet_integrate(
            self.constants, self.actuators, index, self.state, n_steps, self._mass,
            self._inertia, self.dt,
        )  # fmt: skip
        return self.state[index]
