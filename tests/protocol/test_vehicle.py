"""The jets' wrench (protocol.vehicle.wrench), against force and r x f summed jet by jet."""

import numpy as np
import pytest

from protocol.vehicle import jet_positions, thrust_directions, wrench


def by_hand(thrust, yaw, pitch):
    f = np.asarray(thrust)[..., None] * thrust_directions(yaw, pitch)
    return f.sum(axis=-2), np.cross(jet_positions(), f).sum(axis=-2)


@pytest.mark.parametrize("shape", [(4,), (6, 4), (2, 3, 4)])
def test_the_wrench_is_the_sum_of_each_jets_force_and_moment(shape):
    rng = np.random.default_rng(len(shape))
    thrust = rng.uniform(0.0, 2.0, shape)
    yaw, pitch = rng.uniform(-np.pi, np.pi, shape), rng.uniform(-np.pi / 2, np.pi / 2, shape)
    force, torque = wrench(thrust, yaw, pitch)
    want_force, want_torque = by_hand(thrust, yaw, pitch)
    assert force.shape == torque.shape == (*shape[:-1], 3)
    assert np.allclose(force, want_force, rtol=0, atol=1e-12)
    assert np.allclose(torque, want_torque, rtol=0, atol=1e-12)


def test_one_jet_pushing_ahead_pitches_the_sphere_up_and_turns_it_left():
    """Jet 0 sits ahead-right and below the centre: pushing +x it turns the sphere left
    (negative yaw torque, -y_jet * f) and pitches it nose up (z_jet * f about +y, FRD)."""
    _, y, z = jet_positions()[0]
    assert y > 0.0 and z > 0.0
    force, torque = wrench([1.0, 0.0, 0.0, 0.0], [0.0] * 4, [0.0] * 4)
    assert np.allclose(force, [1.0, 0.0, 0.0])
    assert np.allclose(torque, [0.0, z, -y])
