"""``bench accuracy``'s figures from its trials: medians, the play floor and the worst excesses."""

import pytest

from vtloc.fusion.bench.accuracy import summarize


def _trial(kind, vision, sequential, fused, paper_vision=None, floor=0.5):
    def mode(mm):
        return {"world": {"trans_mm": mm, "rot_deg": mm / 10, "per_axis_mm": [mm, 0.0, 0.0]},
                "contact": {"trans_mm": mm / 2, "rot_deg": mm / 20}, "touch_point_mm": mm / 4}

    scores = {"modes": {"vision": mode(vision), "sequential": mode(sequential), "fused": mode(fused)},
              "play_floor": {"trans_mm": floor, "rot_deg": floor / 2}}
    if paper_vision is not None:
        scores["paper_vision"] = {"trans_mm": paper_vision, "rot_deg": 1.0}
    return {"object": "o", "placement": 0, "seed": 0, "contact": "c", "kind": kind, "scores": scores}


def test_excesses_are_taken_over_featureless_touches_only():
    trials = [
        _trial("textured", vision=0.4, sequential=30.0, fused=5.0, paper_vision=2.0),   # not featureless
        _trial("flat", vision=0.5, sequential=9.0, fused=0.7, paper_vision=8.0),
        _trial("repetitive", vision=0.3, sequential=2.0, fused=0.2),                  # paper's vision failed
        {"object": "o", "placement": 0, "seed": 1, "error": "boom", "scores": {}, "contact": None, "kind": None},
    ]
    out = summarize(trials)
    assert out["fused"]["trials"] == 3                       # the failed trial is left out
    assert out["worst_excess_over_vision_mm"] == pytest.approx(0.2)
    assert out["sequential_worst_excess_over_vision_mm"] == pytest.approx(8.5)
    assert out["sequential_worst_excess_over_paper_vision_mm"] == pytest.approx(1.0)   # only where it exists
    assert out["paper_vision_median_trans_mm"] == pytest.approx(5.0) and out["paper_vision_trials"] == 2
    assert out["fused"]["median_trans_mm"] == pytest.approx(0.7)
    assert out["sequential"]["worst_trans_mm"] == pytest.approx(30.0)
    assert out["play_floor_trans_mm"] == pytest.approx(0.5)


def test_without_featureless_touches_or_paper_vision_the_figures_are_none():
    out = summarize([_trial("textured", 0.4, 1.0, 0.3)])
    assert out["worst_excess_over_vision_mm"] is None
    assert out["sequential_worst_excess_over_vision_mm"] is None
    assert out["paper_vision_median_trans_mm"] is None


def test_the_matrix_holds_each_frontend_choice_by_mode_with_todays_keys():
    improved = [_trial("flat", vision=0.5, sequential=0.9, fused=0.4), _trial("textured", 0.6, 0.7, 0.3)]
    paper = [_trial("flat", vision=15.0, sequential=30.0, fused=14.0, paper_vision=16.0),
             _trial("textured", 12.0, 20.0, 11.0, paper_vision=13.0)]
    trials = []
    for i, p in zip(improved, paper):
        cell = {"nees": {"fused": 3.0}, "touch_measured": True, "touch_accepted": True, "wrong_rejected": {},
                "calibration_errors": {}}
        trials.append({**i, "cell": cell, "frontends": {"improved": {"scores": i["scores"], "cell": cell},
                                                         "paper": {"scores": p["scores"], "cell": cell}}})
    out = summarize(trials)
    assert list(out["frontends"]) == ["improved", "paper"] and out["driving_frontends"] == "improved"
    for name in ("improved", "paper"):
        for mode in ("vision", "sequential", "fused"):
            assert out["frontends"][name][mode]["trials"] == 2
            assert {"median_trans_mm", "p95_trans_mm", "worst_trans_mm", "contact_median_trans_mm",
                    "contact_median_rot_deg", "touch_point_median_mm"} <= set(out["frontends"][name][mode])
    assert out["frontends"]["paper"]["fused"]["median_trans_mm"] == pytest.approx(12.5)
    assert out["frontends"]["paper"]["sequential"]["worst_trans_mm"] == pytest.approx(30.0)
    assert out["frontends"]["paper"]["worst_excess_over_vision_mm"] == pytest.approx(-1.0)
    assert out["frontends"]["paper"]["paper_vision_trials"] == 2
    assert out["fused"]["median_trans_mm"] == out["frontends"]["improved"]["fused"]["median_trans_mm"]
