"""core/frames.py: the one rotation R_b^n = Rz(psi) Ry(theta), its quaternion, and P."""

from __future__ import annotations

import math

import numpy as np
import pytest

from auv_nacfb.core.frames import (
    body_to_world,
    pitch_yaw_from_quaternion,
    quaternion_from_pitch_yaw,
    rotation_matrix,
    virtual_target_position,
    world_to_body,
)

SEEDS = (0, 1, 2, 3, 4)


def rot_z(psi: float) -> np.ndarray:
    """Rotation about the z axis by psi (body to world), written from its definition."""
    c, s = math.cos(psi), math.sin(psi)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def rot_y(theta: float) -> np.ndarray:
    """Rotation about the y axis by theta (body to world), written from its definition."""
    c, s = math.cos(theta), math.sin(theta)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def trig(theta, psi):
    """Return the trigonometric values the rotation functions take."""
    return np.cos(theta), np.sin(theta), np.cos(psi), np.sin(psi)


@pytest.mark.parametrize('seed', SEEDS)
def test_rotation_is_rz_psi_ry_theta_and_proper(seed: int) -> None:
    """R_b^n equals Rz(psi) Ry(theta), is orthonormal and has determinant +1."""
    rng = np.random.default_rng(seed)
    theta, psi = rng.uniform(-1.5, 1.5), rng.uniform(-math.pi, math.pi)
    rot = rotation_matrix(theta, psi)
    np.testing.assert_allclose(rot, rot_z(psi) @ rot_y(theta), atol=1e-15)
    np.testing.assert_allclose(rot.T @ rot, np.eye(3), atol=1e-14)
    assert np.linalg.det(rot) == pytest.approx(1.0, abs=1e-14)


@pytest.mark.parametrize('seed', SEEDS)
def test_world_to_body_inverts_body_to_world(seed: int) -> None:
    """(R_b^n)^T R_b^n = I applied to vectors, and both agree with the matrix."""
    rng = np.random.default_rng(10 + seed)
    theta, psi = rng.uniform(-1.5, 1.5), rng.uniform(-7.0, 7.0)
    vector = rng.normal(scale=3.0, size=3)
    world = body_to_world(*trig(theta, psi), *vector)
    np.testing.assert_allclose(world, rot_z(psi) @ rot_y(theta) @ vector, atol=1e-14)
    np.testing.assert_allclose(world_to_body(*trig(theta, psi), *world), vector, atol=1e-14)


def test_one_expression_for_floats_and_arrays() -> None:
    """The plant (floats) and the KPIs / bags (arrays) get bit-identical rotations."""
    rng = np.random.default_rng(7)
    theta, psi = rng.uniform(-1.5, 1.5, 40), rng.uniform(-4.0, 4.0, 40)
    u, v, w = rng.normal(size=(3, 40))
    arrays = np.array(body_to_world(*trig(theta, psi), u, v, w))
    for k in range(40):
        t = (math.cos(theta[k]), math.sin(theta[k]), math.cos(psi[k]), math.sin(psi[k]))
        floats = body_to_world(*t, float(u[k]), float(v[k]), float(w[k]))
        assert tuple(arrays[:, k].tolist()) == floats
        back = np.array(world_to_body(*trig(theta, psi), *arrays))[:, k]
        assert tuple(back.tolist()) == world_to_body(*t, *floats)


def test_quaternion_is_rz_psi_ry_theta() -> None:
    """The odom quaternion is Rz(psi) Ry(theta) and decodes back to theta, psi."""
    theta, psi = np.meshgrid(np.linspace(-1.5, 1.5, 13), np.linspace(-3.1, 3.1, 17))
    x, y, z, w = np.moveaxis(quaternion_from_pitch_yaw(theta, psi), -1, 0)
    # Rotation matrix of the quaternion against Rz(psi) Ry(theta), element by element.
    r00 = 1 - 2 * (y * y + z * z)
    r10 = 2 * (x * y + w * z)
    r20 = 2 * (x * z - w * y)
    r21 = 2 * (y * z + w * x)
    r22 = 1 - 2 * (x * x + y * y)
    np.testing.assert_allclose(r00, np.cos(psi) * np.cos(theta), atol=1e-14)
    np.testing.assert_allclose(r10, np.sin(psi) * np.cos(theta), atol=1e-14)
    np.testing.assert_allclose(r20, -np.sin(theta), atol=1e-14)
    np.testing.assert_allclose(r21, 0.0, atol=1e-14)
    np.testing.assert_allclose(r22, np.cos(theta), atol=1e-14)
    theta_back, psi_back = pitch_yaw_from_quaternion(np.stack((x, y, z, w), axis=-1))
    np.testing.assert_allclose(theta_back, theta, rtol=0.0, atol=1e-12)
    np.testing.assert_allclose(psi_back, psi, rtol=0.0, atol=1e-12)


def test_virtual_target_inverts_the_body_axis_errors() -> None:
    """P = eta - R_b^n [s, e, h] recovers targets whose errors were made with eq (6)."""
    rng = np.random.default_rng(5)
    position = rng.normal(scale=20.0, size=(50, 3))
    theta, psi = rng.uniform(-1.2, 1.2, 50), rng.uniform(-7.0, 7.0, 50)
    target = rng.normal(scale=20.0, size=(50, 3))
    errors = np.array([(rot_z(psi[k]) @ rot_y(theta[k])).T @ (position[k] - target[k])
                       for k in range(50)])
    found = virtual_target_position(position, theta, psi, *errors.T)
    np.testing.assert_allclose(found, target, rtol=0, atol=1e-12)
