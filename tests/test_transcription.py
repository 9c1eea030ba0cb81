"""Direct transcription on the network (control.transcription): seeds that keep the domain at
every step and end in the target, none where the horizon is too short."""

import numpy as np
import pytest

from agents.abstraction.control.transcription import rollout, transcribe
from agents.abstraction.model.network import ReLUNetwork

DT = 0.1


def _double_integrator_with_a_spring():
    """x+ = x + dt v, v+ = v + dt (u - 4 relu(x - 0.3)): a double integrator with a spring
    beyond x = 0.3 (one kink the transcription must get right), as a one-layer ReLU net on
    z = (x, v, u) in the domain |x|, |v| <= 1 (neurons 1-3 are z + 10 > 0 there, neuron 4 is
    relu(x - 0.3))."""
    W1 = np.vstack([np.eye(3), [[1.0, 0.0, 0.0]]])
    b1 = np.array([10.0, 10.0, 10.0, -0.3])
    A = np.array([[1.0, DT], [0.0, 1.0]])
    W2 = np.hstack([A, [[0.0], [DT]], [[0.0], [-4.0 * DT]]])
    b2 = -W2[:, :3] @ b1[:3]
    return ReLUNetwork([W1, W2], [b1, b2], 2, 1, "next_state")


LOW, HIGH = np.array([-1.0, -1.0]), np.array([1.0, 1.0])
T_LOW, T_HIGH = np.array([0.4, -0.05]), np.array([0.5, 0.05])


def test_the_network_is_the_double_integrator_with_its_spring():
    net = _double_integrator_with_a_spring()
    z = np.array([0.5, 0.2, -0.3])
    expected = [0.5 + DT * 0.2, 0.2 + DT * (-0.3 - 4 * 0.2)]
    np.testing.assert_allclose(net.forward(z), expected, atol=1e-12)


def test_a_seed_keeps_the_domain_at_every_step_and_ends_in_the_target():
    """From rest at x = -0.8 to rest in x in [0.4, 0.5] (past the spring's kink): the seed's
    inputs lie in the input box, and their rollout on the exact network stays in the domain and
    ends in the target (reported as rollout_gap <= 0 and first_in_target)."""
    net = _double_integrator_with_a_spring()
    x0 = np.array([-0.8, 0.0])
    seeds = list(transcribe(net, x0, 40, LOW, HIGH, T_LOW, T_HIGH, [-1.0], [1.0], [0.0]))
    found = [s for s in seeds if s.inputs is not None]
    assert found, [s.status for s in seeds]
    s = found[0]
    assert s.inputs.shape == (40, 1) and np.all(np.abs(s.inputs) <= 1.0)
    S = rollout(net, x0, s.inputs)
    assert np.all(S >= LOW - 1e-6) and np.all(S <= HIGH + 1e-6)
    assert np.all(S[-1] >= T_LOW - 1e-3) and np.all(S[-1] <= T_HIGH + 1e-3)
    assert s.rollout_gap <= 1e-6 and s.first_in_target is not None
    assert s.summary()["converged"] is True


def test_no_seed_where_the_horizon_is_too_short():
    """1.25 in x with |u| <= 1 needs over 2 s (20 steps) from rest to rest: in 8 steps no guess
    converges, and nothing is returned as a seed."""
    net = _double_integrator_with_a_spring()
    seeds = list(transcribe(net, np.array([-0.8, 0.0]), 8, LOW, HIGH, T_LOW, T_HIGH, [-1.0],
                            [1.0], [0.0]))
    assert len(seeds) == 2 and all(s.inputs is None for s in seeds)


def test_a_speed_limit_binds_at_every_step():
    """With |v| <= 0.3 the seed's rollout never exceeds it (an unconstrained route would reach
    0.55 at full input)."""
    net = _double_integrator_with_a_spring()
    low, high = np.array([-1.0, -0.3]), np.array([1.0, 0.3])
    seed = next(s for s in transcribe(net, np.array([-0.8, 0.0]), 60, low, high, T_LOW, T_HIGH,
                                      [-1.0], [1.0], [0.0]) if s.inputs is not None)
    S = rollout(net, np.array([-0.8, 0.0]), seed.inputs)
    assert np.max(np.abs(S[:, 1])) <= 0.3 + 1e-6


@pytest.mark.parametrize("kwargs, match", [(dict(horizon=0), "horizon"),
                                           (dict(x0=np.array([2.0, 0.0])), "x0"),
                                           (dict(sharpness=(-1.0,)), "sharpness")])
def test_bad_input_raises(kwargs, match):
    net = _double_integrator_with_a_spring()
    args = dict(x0=np.array([-0.8, 0.0]), horizon=10)
    args.update({k: v for k, v in kwargs.items() if k in args})
    extra = {k: v for k, v in kwargs.items() if k not in args}
    with pytest.raises(ValueError, match=match):
        list(transcribe(net, args["x0"], args["horizon"], LOW, HIGH, T_LOW, T_HIGH, [-1.0], [1.0],
                        [0.0], **extra))
