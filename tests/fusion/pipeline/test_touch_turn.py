"""The first touch settles a turn the outline cannot tell: on this seed, vision fits the square circuit
board a quarter turn off (its edge costs cannot tell quarter turns apart), and the touch's alignments from
the estimate and from each turn re-seed it on the right one. One fused session of the demo's profile on
the paper scenario (about 25 s)."""

from __future__ import annotations

import dataclasses

import pytest

pytestmark = pytest.mark.slow


def _session(ratio: float):
    from vtloc.fusion.session.fused import FusedOptions, SimTrial, run_fused_session
    from vtloc.fusion.session.profile import load_session_profile

    profile = load_session_profile("demo")
    settings = dataclasses.replace(profile.pipeline, touch_turn_ratio=ratio)
    trial = SimTrial("circuit_board", "paper", 2, 0, dict(profile.scenario_overrides))
    return run_fused_session(trial, FusedOptions.from_profile(profile, settings=settings))


def test_the_touch_turns_a_square_board_that_vision_fitted_a_quarter_turn_off():
    r = _session(0.5)
    turn = r.diagnostics["touch_turn"]
    assert turn["turned"] and abs(turn["turn_deg"]) == pytest.approx(90.0), turn
    costs = turn["costs"]
    assert min(costs[1:]) < 0.5 * costs[0]
    world = r.scores["modes"]["fused"]["world"]
    assert world["rot_deg"] < 1.0 and world["trans_mm"] < 1.0, world
