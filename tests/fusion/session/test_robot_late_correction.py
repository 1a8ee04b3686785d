"""The online session's goal corrections (``OnlineSession._correct_goal``), without a robot: the late one
after the paper's windows refines the goal but refuses a jump (the estimate turning)."""

from types import SimpleNamespace

import numpy as np

from vtloc.frontends.core.poses import make_pose
from vtloc.frontends.core.rig import load_rig
from vtloc.fusion.session.robot import OnlineSession, OnlineSettings
from vtloc.fusion.session.servo import LATE_REPLAN_MAX_MOVE_M


class _Pipeline:
    """The one call ``_correct_goal`` makes: the latest fused estimate."""

    def __init__(self, x_m: float):
        self.estimate = SimpleNamespace(constrained=True, cov=np.eye(6) * 1e-8,
                                        world_T_obj=make_pose(np.eye(3), [x_m, 0.0, 0.0]))

    def latest(self, mode):
        return self.estimate


def _session(x_m: float, waypoint: int) -> OnlineSession:
    settings = OnlineSettings(threaded=False)       # no worker: the pipeline is already caught up
    s = OnlineSession(None, None, _Pipeline(x_m), load_rig(), [0.5, 0.0, 0.02], [0.0, 0.0, 0.02], settings=settings)
    s._waypoint = waypoint
    return s


def test_the_schedule_adds_a_late_correction_after_the_papers_windows():
    s = OnlineSettings()
    assert s.corrections_at == (40, 80, 90) and s.late_after == 80


def test_a_correction_in_the_papers_windows_follows_any_move():
    s = _session(0.5 + 0.03, waypoint=80)             # 30 mm: the first corrections fix large errors
    assert s._correct_goal()
    assert np.allclose(s.goal[:2], [0.53, 0.0]) and len(s.goal_history) == 2


def test_a_late_correction_refines_but_refuses_a_jump():
    small = _session(0.5 + 0.5 * LATE_REPLAN_MAX_MOVE_M, waypoint=90)
    assert small._correct_goal()
    assert np.isclose(small.goal[0], 0.5 + 0.5 * LATE_REPLAN_MAX_MOVE_M)
    jump = _session(0.5 + 2 * LATE_REPLAN_MAX_MOVE_M, waypoint=90)
    assert not jump._correct_goal()
    assert np.allclose(jump.goal, [0.5, 0.0, 0.02]) and len(jump.goal_history) == 1
