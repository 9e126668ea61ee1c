"""The sim's parameters: layered once into one typed struct, with errors that name the key (no sim needed)."""

from __future__ import annotations

import pytest

from services.sim.node import build_parser
from services.sim.params import DEFAULTS, FLAG_PARAMS, from_tree, load
from shared.contract import LEADER_MARKER
from shared.params import ParamError, load_params


def params(*argv):
    return load(build_parser().parse_args(list(argv)))


def test_every_flag_sets_a_parameter_the_parser_knows():
    dests = {action.dest for action in build_parser()._actions}
    assert set(FLAG_PARAMS) <= dests


def test_defaults_are_the_yamls_and_the_marker_is_the_contracts():
    p = params()
    assert (p.map, p.seed, p.route, p.clock, p.camera.width, p.camera.encoding) == (
        "ETH_small_intersect", 0, "random:6", "lockstep", 640, "bgr8")
    assert (p.marker.marker_id, p.marker.size_m) == (LEADER_MARKER.id, LEADER_MARKER.size_m)
    assert not p.autopilot.enabled and p.leader.color == "blue"


def test_later_layers_win_defaults_then_params_file_then_set_then_flags(tmp_path):
    file = tmp_path / "p.yaml"
    file.write_text("seed: 1\ngap_m: 0.7\nleader:\n  speed_mps: 0.3\ncamera:\n  width: 320\n")
    p = params("--params", str(file), "--set", "seed=2", "--set", "leader.speed_mps=0.35", "--seed", "3")
    assert (p.seed, p.gap_m, p.leader.speed_mps, p.camera.width, p.camera.height) == (3, 0.7, 0.35, 320, 480)


def test_flags_set_their_parameters_typed():
    p = params("--route", "", "--autopilot", "--autopilot-noise", "1", "--marker-id", "7", "--no-exit-on-done",
               "--rate", "15", "--start=-3,4,0")
    assert p.route == "" and p.autopilot.enabled and p.autopilot.noise == 1.0
    assert p.marker.marker_id == 7 and p.marker.size_m == LEADER_MARKER.size_m
    assert p.exit_on_done is False and p.camera.frame_rate == 15.0 and p.start == "-3,4,0"
    assert isinstance(params("--set", "gap_m=1").gap_m, float)


@pytest.mark.parametrize("argv,message", [
    (("--set", "seed=abc"), "sim parameter 'seed': Expected `int`, got `str`"),
    (("--set", "camera.encoding=png"), "sim parameter 'camera.encoding': Invalid enum value 'png' (one of bgr8, jpeg)"),
    (("--set", "clock=fast"), "sim parameter 'clock': Invalid enum value 'fast' (one of lockstep, realtime)"),
    (("--set", "leader.spede_mps=0.3"), "unknown parameter 'leader.spede_mps'"),
    (("--set", "leader.speed_mps=0.9"), "sim parameter 'leader': leader speed 0.9 m/s"),
    (("--marker-id", "77"), "sim parameter 'marker': marker id 77 is not in DICT_4X4_50"),
])
def test_a_mistyped_key_or_value_is_an_error_naming_it(argv, message):
    with pytest.raises(ParamError) as err:
        params(*argv)
    assert message in str(err.value)


def test_a_key_the_code_does_not_know_is_an_error_even_in_the_defaults():
    tree = load_params(DEFAULTS)
    tree["autopilot"]["lookahed_m"] = 0.3
    with pytest.raises(ParamError, match="unknown sim parameter 'autopilot.lookahed_m'"):
        from_tree(tree)
    tree = load_params(DEFAULTS)
    del tree["camera"]["height"]
    with pytest.raises(ParamError, match="missing sim parameter 'camera.height'"):
        from_tree(tree)
