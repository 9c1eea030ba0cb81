"""SafetyPolicy: which rows the tube tightens and which obstacle faces guard the QPs."""
import sys
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))
from _nets import random_net, unit_domain  # noqa: E402

from agents.abstraction.cells.partition import CellComplex  # noqa: E402
from agents.abstraction.control.safety import SafetyPolicy  # noqa: E402

OBSTACLE = (np.vstack([np.eye(2), -np.eye(2)]), np.array([0.2, 0.2, 0.2, 0.2]))   # |x|, |y| <= 0.2
TARGET = (np.vstack([np.eye(2), -np.eye(2)]), np.array([0.9, 0.9, -0.6, -0.6]))


@pytest.fixture(scope="module")
def complex_and_cells():
    net = random_net(3, (6,), n_state=2, seed=3)        # 2 states, 1 input
    cx = CellComplex(net, *unit_domain(3), regions=[TARGET, OBSTACLE])
    return cx, cx.enumerate()


def _outside_faces(cx, cell):
    group = cx.region_bits[1]
    return [int(b) for b in group if cell.pattern[b]]


def test_guards_are_the_single_face_and_keep_the_cell_out_of_the_obstacle(complex_and_cells):
    cx, cells = complex_and_cells
    policy = SafetyPolicy.for_complex(cx, 2, 1, tighten="safety")
    inside = np.array([0.0, 0.0, 0.0])                  # the obstacle's centre, any input
    kinds = set()
    for cell in cells:
        faces = _outside_faces(cx, cell)
        H, h = policy.guards(cell)
        if len(faces) == 1:
            kinds.add("single")
            assert policy.single_faces(cell) == faces
            assert H.shape == (1, 3)
            assert (H @ cell.centre <= h + 1e-9).all()          # holds on the cell
            assert (H @ inside > h).all()                       # excludes the obstacle
        else:                                   # inside (0 faces) or near a corner (>= 2): none
            kinds.add("corner" if faces else "inside")
            assert policy.single_faces(cell) == [] and H.shape[0] == 0
    assert kinds == {"single", "corner", "inside"}


def test_tightened_rows_per_mode(complex_and_cells):
    cx, cells = complex_and_cells
    safety = SafetyPolicy.for_complex(cx, 2, 1, tighten="safety")
    every = SafetyPolicy.for_complex(cx, 2, 1, tighten="all")
    n_neurons = cx.network.n_neurons
    seen_neuron = seen_input_wall = seen_face = False
    for cell in cells:
        bits = np.asarray(cell.facet_bits)
        A = cell.polytope.A
        ms, ma = safety.tighten_rows(cell), every.tighten_rows(cell)
        neuron = (bits >= 0) & (bits < n_neurons)
        input_wall = (bits < 0) & (np.abs(A[:, :2]).sum(1) == 0)
        state_wall = (bits < 0) & ~input_wall
        on_face = safety.obstacle_face_rows(cell)
        assert not ms[neuron & ~on_face].any() and ma[neuron].all()
        assert not ms[input_wall].any() and ma[input_wall].all()
        assert ms[state_wall].all() and ma[state_wall].all()
        assert ms[on_face].all() and ma[on_face].all()
        # region faces other than the cell's single obstacle faces are never tightened
        other = (bits >= n_neurons) & ~on_face
        assert not ms[other].any() and not ma[other].any()
        seen_neuron |= neuron.any()
        seen_input_wall |= input_wall.any()
        seen_face |= on_face.any()
    assert seen_neuron and seen_input_wall and seen_face
    assert safety.tighten_inputs is False and every.tighten_inputs is True


def test_guard_switch_and_bad_mode(complex_and_cells):
    cx, _ = complex_and_cells
    assert SafetyPolicy.for_complex(cx, 2, 1).guard_fn is not None
    assert SafetyPolicy.for_complex(cx, 2, 1, guard=False).guard_fn is None
    assert SafetyPolicy.for_complex(cx, 2, 0).guard_fn is None       # no obstacle bits
    with pytest.raises(ValueError, match="tighten 'bogus'"):
        SafetyPolicy.for_complex(cx, 2, 1, tighten="bogus")
