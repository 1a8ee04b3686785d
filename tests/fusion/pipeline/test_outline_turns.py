"""The turns an outline cannot tell, and the touch's choice among them."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh

from vtloc.fusion.pipeline.turns import clearly_best_turn, outline_turns, vertical_flip, vertical_turn


def _angles_deg(turns):
    return sorted(round(float(np.degrees(np.arctan2(T[1, 0], T[0, 0])))) for T in turns)


def test_a_square_has_three_turns_a_long_box_one_and_an_l_none():
    square = trimesh.creation.box([0.038, 0.038, 0.003])
    assert _angles_deg(outline_turns(square)) == [-90, 90, 180]
    assert _angles_deg(outline_turns(trimesh.creation.box([0.06, 0.02, 0.01]))) == [180]
    ell = trimesh.util.concatenate([trimesh.creation.box([0.04, 0.01, 0.01]),
                                    trimesh.creation.box([0.01, 0.04, 0.01]).apply_translation([-0.015, 0.015, 0])])
    assert outline_turns(ell) == []


def test_a_turn_keeps_the_centroid_and_two_quarters_are_the_half_turn():
    c = np.array([0.01, -0.02, 0.003])
    for k in range(4):
        T = vertical_turn(c, k)
        assert np.allclose(T[:3, :3] @ T[:3, :3].T, np.eye(3))
        assert np.allclose((T @ np.r_[c[:2], 0.0, 1.0])[:3], [c[0], c[1], 0.0])
    assert np.allclose(vertical_turn(c, 1) @ vertical_turn(c, 1), vertical_flip(c))
    assert np.allclose(vertical_turn(c, 0), np.eye(4))


@pytest.mark.parametrize("costs, expected", [
    ([6.4e-4, 1.9e-4, 6.5e-4, 1.8e-4], 3),     # the circuit board's touch: both quarter turns beat the estimate
    ([1.8e-4, 6.4e-4, 1.9e-4, 6.5e-4], None),  # the estimate fits best
    ([2.0e-4, 1.5e-4], None),                  # better, not clearly
    ([np.inf, 1.0e-4], None),                  # the estimate's alignment failed: no evidence against it
    ([2.0e-4, np.inf, np.nan], None),
    ([2.0e-4], None),
])
def test_the_touch_turns_only_when_a_turn_fits_clearly_better(costs, expected):
    assert clearly_best_turn(costs, 0.5) == expected


def test_touch_turn_asks_for_costs_only_where_the_outline_is_ambiguous():
    from vtloc.fusion.pipeline.turns import TouchTurn

    asked = []

    def costs(turns):
        asked.append(len(turns))
        return [6.4e-4, 1.9e-4, 6.5e-4, 1.8e-4][:1 + len(turns)]

    square = trimesh.creation.box([0.038, 0.038, 0.003])
    chosen = TouchTurn(square, 0.5).decide(costs)
    assert asked == [3] and np.allclose(chosen, vertical_turn(square.centroid, 3))
    ell = trimesh.util.concatenate([trimesh.creation.box([0.04, 0.01, 0.01]),
                                    trimesh.creation.box([0.01, 0.04, 0.01]).apply_translation([-0.015, 0.015, 0])])
    off, none = TouchTurn(square, 0.0), TouchTurn(ell, 0.5)
    long = TouchTurn(trimesh.creation.box([0.06, 0.02, 0.01]), 0.5)    # its half turn is vision's to settle
    assert off.decide(costs) is None and none.decide(costs) is None and long.decide(costs) is None
    assert asked == [3]
    assert off.record is None and none.record is None
    kept = TouchTurn(square, 0.5)
    assert kept.decide(lambda turns: [1.0e-4] * (1 + len(turns))) is None
    assert kept.record == {"costs": [1.0e-4] * 4, "turned": False}


def test_touch_turn_skips_the_turns_the_object_is_symmetric_under():
    from vtloc.frontends.objects.symmetry import SymmetryGroup
    from vtloc.fusion.pipeline.turns import TouchTurn

    asked = []

    def costs(turns):
        asked.append(len(turns))
        return [1.0] + [0.1] * len(turns)

    square = trimesh.creation.box([0.038, 0.038, 0.003])
    can = trimesh.creation.cylinder(radius=0.03, height=0.1)
    assert TouchTurn(square, 0.5, SymmetryGroup.from_name("c4_z")).decide(costs) is None
    assert TouchTurn(can, 0.5, SymmetryGroup.from_name("cinf_z")).decide(costs) is None
    assert asked == []
    # a half turn that is a symmetry leaves the two quarter turns to try
    assert TouchTurn(square, 0.5, SymmetryGroup.from_name("c2_z")).decide(costs) is not None and asked == [2]
