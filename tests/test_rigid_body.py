"""Bullet's rigid-body step reproduced (``reef_sb3.envs.rigid_body.base_step``) against
PyBullet's own ``stepSimulation`` of a free body with the same loads: equal to round-off.

(``tests/test_auv_vec_env.py`` holds whole AUV episodes of both to 1e-6 m.)"""

from __future__ import annotations

import math

import numpy as np
import pybullet
import pytest
from pybullet_utils.bullet_client import BulletClient

from reef_sb3.envs.rigid_body import base_step
from reef_sb3.envs.torpedo_params import TorpedoParams

DT = 1.0 / 200.0
WORLD = pybullet.WORLD_FRAME


def _bullet_body(client: BulletClient, mass: float, inertia: tuple[float, float, float]) -> int:
    """A free body as the AUV envs make one: no gravity, no damping, no collision shape."""
    client.setGravity(0.0, 0.0, 0.0)
    client.setPhysicsEngineParameter(fixedTimeStep=DT, numSubSteps=0)
    body = client.createMultiBody(baseMass=mass, baseCollisionShapeIndex=-1)
    client.changeDynamics(
        body,
        -1,
        linearDamping=0.0,
        angularDamping=0.0,
        localInertiaDiagonal=inertia,
        activationState=pybullet.ACTIVATION_STATE_DISABLE_SLEEPING,
    )
    return body


def _read(client: BulletClient, body: int) -> np.ndarray:
    pos, orn = client.getBasePositionAndOrientation(body)
    lin, ang = client.getBaseVelocity(body)
    return np.array([*pos, *orn, *lin, *ang])


def _same_attitude(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """``b``'s quaternion with the sign of ``a``'s (q and -q are one attitude; PyBullet
    reports it through a rotation matrix, which may flip the sign)."""
    return b if float(np.dot(a, b)) >= 0 else -b


@pytest.mark.parametrize(
    "mass, inertia, spin",
    [
        (31.03, TorpedoParams().inertia, 0.3),  # the AUV: slender, roll inertia 36x smaller
        (2.0, (0.5, 0.2, 0.9), 4.0),  # fast tumbling: gyroscopic terms matter
        (5.0, (0.1, 0.1, 0.1), 1e-4),  # below Bullet's small-angle threshold (0.001 rad/s)
    ],
)
def test_base_step_follows_pybullet(mass, inertia, spin):
    client = BulletClient(connection_mode=pybullet.DIRECT)
    body = _bullet_body(client, mass, inertia)
    start = pybullet.getQuaternionFromEuler((0.1, -0.2, 0.7))
    client.resetBasePositionAndOrientation(body, (1.0, 2.0, 3.0), start)
    client.resetBaseVelocity(body, (0.5, -0.1, 0.05), (spin, -0.5 * spin, 0.8 * spin))
    state = _read(client, body)
    rng = np.random.default_rng(0)
    scale = 0.0 if spin < 1e-3 else 1.0  # keep the slow body slow
    worst = 0.0
    for _ in range(2000):  # 10 s; longer, the tumbling body's spin grows chaotic
        force, torque = rng.normal(0.0, 20.0, 3) * scale, rng.normal(0.0, 1.0, 3) * scale
        client.applyExternalForce(body, -1, force.tolist(), state[:3].tolist(), WORLD)
        client.applyExternalTorque(body, -1, torque.tolist(), WORLD)
        client.stepSimulation()
        base_step(state, *force.tolist(), *torque.tolist(), mass, *inertia, DT)
        ref = _read(client, body)
        ref[3:7] = _same_attitude(state[3:7], ref[3:7])
        worst = max(worst, float(np.abs(ref - state).max()))
    client.disconnect()
    assert worst < 1e-9
    assert math.isclose(float(np.linalg.norm(state[3:7])), 1.0, abs_tol=1e-12)


def test_base_step_clamps_velocities_as_bullet():
    """Bullet clamps each velocity component to +-100 (m/s, rad/s)."""
    client = BulletClient(connection_mode=pybullet.DIRECT)
    body = _bullet_body(client, 1.0, (1.0, 1.0, 1.0))
    client.resetBaseVelocity(body, (99.0, 0.0, 0.0), (0.0, 0.0, 0.0))
    state = _read(client, body)
    for _ in range(3):
        client.applyExternalForce(body, -1, (1e5, 0.0, 0.0), state[:3].tolist(), WORLD)
        client.stepSimulation()
        base_step(state, 1e5, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0, 1.0, 1.0, 1.0, DT)
    ref = _read(client, body)
    client.disconnect()
    assert state[7] == 100.0
    np.testing.assert_allclose(state[:3], ref[:3], rtol=0, atol=1e-12)
    np.testing.assert_allclose(state[7:], ref[7:], rtol=0, atol=1e-12)
