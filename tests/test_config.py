"""AgentConfig: sections, the JSON round trip, old flat files, overrides and bad keys."""
import json

import pytest

from agents.abstraction.config import FLAT_NAMES, PRESETS, AgentConfig, ControlConfig, preset

# A config file as written before the sections existed (the vehicle's default preset then).
OLD_FLAT_VEHICLE = {
    "samples": 1500, "data": "uniform", "validation_fraction": 0.2, "hidden": [25],
    "target": "delta", "train_preset": "default", "train_options": {"epochs": 400, "batch_size": 64},
    "error_bound": "heldout_max", "safety_factor": 1.5, "refine_regions": True, "planner": "exact",
    "n_max": 1, "edge_cost": "geometric", "max_expansions": 20000, "horizon": 20,
    "q_weights": [1.0, 1.0, 0.01], "r_weights": [], "terminal_factor": 10.0, "gain_q": [],
    "gain_r": [], "alpha": 0.9, "gamma": None, "tracking": "waypoints", "trajectory_horizon": 0,
    "trajectory_input_margin": 0.1, "trajectory_terminal_factor": 10000.0,
    "trajectory_iterations": 30, "trajectory_tube": "stagewise", "trajectory_samples": 0,
    "trajectory_pieces": 5, "trajectory_keep": 4, "trajectory_restart": False,
    "reinit": "always", "tighten": "safety", "guard_obstacles": True}


def test_round_trip_is_nested_and_exact():
    for bench, presets in PRESETS.items():
        for name, cfg in presets.items():
            d = json.loads(cfg.to_json())
            assert set(d) == {"data", "model", "error_bound", "cells", "planning", "control",
                              "trajectory"}
            assert AgentConfig.from_dict(d) == cfg, (bench, name)


def test_old_flat_file_loads_into_the_sections():
    cfg = AgentConfig.from_dict(OLD_FLAT_VEHICLE)
    # the preset of then, with the vehicle's control (the sound tube), planning (the input slice
    # with the geodesic heuristic, the BCO plans beside A*) and error bound (refined on the
    # closed loop) changed since
    assert cfg == preset("vehicle", "default", horizon=20, tighten="safety", gain_r=(),
                         slice="joint", heuristic="box", compare=False,
                         error_bound={"closed_loop_rounds": 0, "closed_loop_episodes": 4})
    assert cfg.data.source == "uniform" and cfg.error_bound.kind == "heldout_max"
    assert cfg.control.horizon == 20 and cfg.trajectory.horizon == 0
    assert cfg.model.hidden == (25,) and isinstance(cfg.control.q_weights, tuple)


def test_flat_and_section_overrides_agree():
    a = preset("vehicle", "default", horizon=7, trajectory_horizon=5, data="chirp")
    b = preset("vehicle", "default", control={"horizon": 7}, trajectory={"horizon": 5},
               data={"source": "chirp"})
    c = preset("vehicle", "default", control=ControlConfig(**{**a.control.__dict__}))
    assert a == b and a.control.horizon == 7 and a.trajectory.horizon == 5
    assert a.data.source == "chirp" and c.control == a.control
    # the preset itself is unchanged
    assert PRESETS["vehicle"]["default"].control.horizon == 15


def test_every_flat_name_reaches_a_field():
    cfg = AgentConfig()
    for name, (section, field) in FLAT_NAMES.items():
        assert hasattr(getattr(cfg, section), field), name


@pytest.mark.parametrize("bad, match", [({"nonsense": 1}, "nonsense"),
                                        ({"control": {"horizn": 3}}, "horizn"),
                                        ({"trajectory": {"horizon": 3, "bogus": 1}}, "bogus")])
def test_unknown_keys_are_named(bad, match):
    with pytest.raises(ValueError, match=match):
        AgentConfig.from_dict(bad)


def test_unknown_benchmark_or_preset_raise():
    with pytest.raises(ValueError, match="bogus"):
        preset("bogus")
    with pytest.raises(ValueError, match="huge"):
        preset("pendulum", "huge")
