"""Fast checks of the pipeline's pieces: stream order/gaps, edge screening, the half turn, metrics."""

import numpy as np
import pytest

from vtloc.frontends.core.errors import InputError
from vtloc.frontends.core.measurements import CamPose
from vtloc.frontends.core.poses import inverse, make_pose, pose_distance_m_rad
from vtloc.frontends.core.records import RobotState
from vtloc.frontends.core.rig import load_rig
from vtloc.fusion.eval.metrics import (
    TruthTracker,
    contact_frame_error,
    play_floor,
    pose_error_mm_deg,
    symmetric_rotation_error_deg,
)
from vtloc.fusion.pipeline.screen import EdgeScreen, despeckle_depth, turn_cam_pose
from vtloc.fusion.pipeline.streams import StreamCheck
from vtloc.fusion.pipeline.turns import vertical_flip


def _rz(deg):
    a = np.radians(deg)
    return np.array([[np.cos(a), -np.sin(a), 0], [np.sin(a), np.cos(a), 0], [0, 0, 1.0]])


def test_stream_check_drops_out_of_order_and_counts_gaps():
    check = StreamCheck(load_rig())
    stamps = [0, 8, 16, 12, 24, 80, 88]          # ms: one out of order, one 56 ms gap (~6 missing)
    kept = [check.accept(RobotState(10**9 + s * 10**6, np.eye(4))) for s in stamps]
    assert kept == [True, True, True, False, True, True, True]
    rep = check.report()
    assert rep["out_of_order_dropped"] == {"robot": 1}
    assert rep["gaps"]["robot"]["count"] == 1 and rep["gaps"]["robot"]["missing_records"] == 6
    assert "gelsight" in rep["missing"] and "camera/rgbd" in rep["missing"]


def _cam_pose(T, stamp=1, cost=1.0):
    return CamPose(stamp, "rgbd", T, np.eye(6) * 1e-6, cost, 0.8, True, "improved")


def test_edge_screen_needs_agreement_then_gates():
    screen = EdgeScreen(2, 0.015, 8.0, 0.03, 15.0)
    world_T_cam = make_pose(np.eye(3), [0.5, 0.0, 0.4])       # looking down +z of the camera... any pose
    obj_world = make_pose(_rz(20), [0.5, 0.0, 0.0])
    cam_T_obj = inverse(world_T_cam) @ obj_world
    cam_T_obj[2, 3] = abs(cam_T_obj[2, 3])
    world_T_cam = obj_world @ inverse(cam_T_obj)
    wrong = cam_T_obj.copy()
    wrong[:3, 3] += [0.2, 0.0, 0.0]
    assert screen.screen(_cam_pose(wrong), world_T_cam, 0.4, None) == []       # alone: pending
    assert screen.screen(_cam_pose(cam_T_obj), world_T_cam, 0.4, None) == []   # disagrees with the first
    admitted = screen.screen(_cam_pose(cam_T_obj, 2), world_T_cam, 0.4, None)
    assert len(admitted) == 2 and screen.trusted
    assert screen.screen(_cam_pose(wrong, 3), world_T_cam, 0.4, obj_world) == []  # gated after trust
    assert screen.dropped["far from the estimate"] == 1
    far = cam_T_obj.copy()
    far[2, 3] *= 3                                                               # implausible range
    assert screen.screen(_cam_pose(far, 4), world_T_cam, 0.4, obj_world) == []
    assert screen.dropped["range far from the expected one"] == 1


def test_a_restart_refutes_the_look_alike_vision_was_trusted_on():
    screen = EdgeScreen(2, 0.015, 8.0, 0.03, 15.0)
    obj_world = make_pose(_rz(20), [0.5, 0.0, 0.0])
    world_T_cam = obj_world @ inverse(make_pose(np.eye(3), [0.0, 0.0, 0.4]))
    look_alike = make_pose(np.eye(3), [0.12, -0.05, 0.4])         # cam_T_obj of a box 13 cm away
    assert screen.screen(_cam_pose(look_alike, 1), world_T_cam, 0.4, None) == []
    assert len(screen.screen(_cam_pose(look_alike, 2), world_T_cam, 0.4, None)) == 2 and screen.trusted
    screen.restart()                                             # its fits kept failing the table/depth checks
    assert not screen.trusted and screen.restarts == 1
    for stamp in (3, 4, 5):                                      # the look-alike again: never trusted again
        assert screen.screen(_cam_pose(look_alike, stamp), world_T_cam, 0.4, None) == []
    assert screen.dropped["at a look-alike refuted before"] == 3 and not screen.trusted
    right = make_pose(np.eye(3), [0.0, 0.0, 0.4])               # the object itself is still found
    assert screen.screen(_cam_pose(right, 6), world_T_cam, 0.4, None) == []
    assert len(screen.screen(_cam_pose(right, 7), world_T_cam, 0.4, None)) == 2 and screen.trusted


def test_edge_gate_widens_to_the_estimates_own_uncertainty():
    """Past the fixed 3 cm gate, a solve is still admitted where the estimate itself is unsure (3σ), and
    only there: a small object's estimate that drifted along its weak depth must not lock vision out."""
    screen = EdgeScreen(2, 0.015, 8.0, 0.03, 15.0)
    est = make_pose(_rz(20), [0.5, 0.0, 0.03])                  # the estimate, 3.5 cm above the solve
    solve_world = make_pose(_rz(20), [0.5, 0.0, -0.005])
    sure = np.diag([1e-4] * 3 + [1e-6] * 3)                     # 1 mm σ: the gap is real
    unsure_z = np.diag([1e-4] * 3 + [1e-6, 1e-6, 0.025**2])     # 25 mm σ along z (obj z = world z here)
    assert screen.far_from(solve_world, est, None)
    assert screen.far_from(solve_world, est, sure)
    assert not screen.far_from(solve_world, est, unsure_z)
    sideways = make_pose(_rz(20), [0.5, 0.035, 0.03])          # the same gap across z is still too far
    assert screen.far_from(sideways, est, unsure_z)
    turned = make_pose(_rz(20 + 40), [0.5, 0.0, 0.03])          # 40° turn: beyond 15° and 3σ of 0.6°
    assert screen.far_from(turned, est, unsure_z)
    assert not screen.far_from(make_pose(_rz(25), [0.5, 0.01, 0.03]), est, None)   # inside the fixed gate


def test_turned_cam_pose_is_the_half_turned_object():
    rng = np.random.default_rng(3)
    F = vertical_flip(np.array([0.01, -0.002, 0.007]))
    assert np.allclose(F @ F, np.eye(4))
    T = make_pose(_rz(rng.uniform(0, 360)), rng.normal(0, 0.1, 3) + np.array([0.0, 0.0, 0.4]))
    cov = np.diag(rng.uniform(1e-6, 1e-4, 6))
    turned = turn_cam_pose(_cam_pose(T), F)
    assert pose_distance_m_rad(turned.cam_T_obj, T @ F)[0] < 1e-12
    assert np.allclose(turned.cov, turned.cov.T) and np.all(np.linalg.eigvalsh(turned.cov) > 0)
    # T·exp(ξ)·F = (T·F)·exp(Ad(F⁻¹)ξ): the same perturbation, expressed in the turned frame
    from scipy.linalg import expm

    from vtloc.frontends.core.poses import adjoint, skew

    def hat(xi):
        H = np.zeros((4, 4))
        H[:3, :3], H[:3, 3] = skew(xi[:3]), xi[3:]
        return H

    xi = rng.normal(0, 1e-2, 6)
    lhs = T @ expm(hat(xi)) @ F
    rhs = (T @ F) @ expm(hat(adjoint(inverse(F)) @ xi))
    assert np.allclose(lhs, rhs, atol=1e-12)
    Ad = adjoint(inverse(F))
    assert np.allclose(turn_cam_pose(CamPose(1, "rgbd", T, cov, 1.0, 0.8, True, "improved"), F).cov, Ad @ cov @ Ad.T)


def test_turn_evidence_adds_up_over_checks_and_is_clipped():
    import trimesh

    from vtloc.fusion.pipeline.turns import TurnCheck

    mesh = trimesh.creation.box(extents=[0.038, 0.038, 0.003])
    T = make_pose(_rz(10), [0.0, 0.0, 0.3])

    def solver(turned_cost):
        return lambda prior: CamPose(1, "rgbd", prior, np.eye(6) * 1e-6, turned_cost, 0.8, True, "improved")

    check = TurnCheck(mesh, 0.9, 2)
    # one view where the pose's own solve went bad: clipped, it cannot decide alone
    assert check.vote(_cam_pose(T, cost=10.0), solver(5.0)) is None
    assert check.checks[-1]["evidence"] == pytest.approx(-0.05)
    check = TurnCheck(mesh, 0.9, 2)
    taken = [check.vote(_cam_pose(T, cost=5.0), solver(5.0 * 0.975)) for _ in range(5)]
    assert taken[:4] == [None] * 4 and taken[4] is not None        # 2.5 % better, five views in a row
    assert np.allclose(taken[4].cam_T_obj, T @ vertical_flip(mesh.centroid))
    check = TurnCheck(mesh, 0.9, 2)
    mixed = [check.vote(_cam_pose(T, cost=5.0), solver(5.0 * f)) for f in (0.975, 1.03, 0.975, 1.03, 0.975, 1.03)]
    assert all(m is None for m in mixed)                            # no consistent preference: no turn


def test_pose_error_and_symmetry():
    T = make_pose(_rz(30), [0.5, 0.1, 0.0])
    E = make_pose(_rz(31), [0.501, 0.1, 0.002])
    err = pose_error_mm_deg(E, T)
    assert err.trans_mm == pytest.approx(np.sqrt(5.0), abs=1e-9)
    assert err.rot_deg == pytest.approx(1.0, abs=1e-9)
    flipped = T @ make_pose(_rz(180), [0, 0, 0])
    assert symmetric_rotation_error_deg(flipped[:3, :3], T[:3, :3], "none") == pytest.approx(180.0, abs=1e-6)
    assert symmetric_rotation_error_deg(flipped[:3, :3], T[:3, :3], "c2_z") == pytest.approx(0.0, abs=1e-6)
    spun = T @ make_pose(_rz(77), [0, 0, 0])
    assert symmetric_rotation_error_deg(spun[:3, :3], T[:3, :3], "cinf_z") == pytest.approx(0.0, abs=1e-6)
    with pytest.raises(InputError):
        symmetric_rotation_error_deg(T[:3, :3], T[:3, :3], "c3_q")
    with pytest.raises(InputError):
        pose_error_mm_deg(np.full((4, 4), np.nan), T)


def test_contact_frame_and_play_floor():
    hand_T_gel = make_pose(np.eye(3), [0.0, 0.0, 0.05])
    obj = make_pose(_rz(10), [0.5, 0.0, 0.0])
    hand_true = make_pose(_rz(5), [0.5, 0.0, 0.1])
    # an estimate off by the same rigid motion in world for hand and object: the contact frame is exact
    D = make_pose(_rz(2), [0.003, -0.001, 0.0])
    c = contact_frame_error(D @ obj, D @ hand_true, obj, hand_true, hand_T_gel)
    assert c.trans_mm < 1e-9 and c.rot_deg < 1e-6
    assert pose_error_mm_deg(D @ obj, obj).trans_mm > 1.0
    floor = play_floor(hand_true, hand_true, hand_T_gel)
    assert floor.trans_mm == 0.0 and floor.rot_deg == 0.0


def test_touch_point_is_where_on_the_object_the_gel_landed():
    """An estimate turned about the touch point lands the touch at the same place on the object (0 mm),
    while the contact frame's translation, the origin seen from the gel, moves by turn × lever; a shift
    of the object along its own x moves the touch point by that shift; symmetric objects compare the
    nearest equivalent point."""
    from vtloc.fusion.eval.metrics import touch_point_error_mm

    gel_m = 0.025
    hand_T_gel = make_pose(np.eye(3), [0.0, 0.0, -0.025])
    hand = make_pose(np.diag([1.0, -1.0, -1.0]), [0.55, 0.0, 0.08])     # looking down at the table
    tip = (hand @ hand_T_gel @ np.array([0.0, 0.0, gel_m, 1.0]))[:3]   # the gel surface's centre, in world
    obj = make_pose(_rz(10), [0.5, 0.0, 0.0])                          # its origin 50 mm from the touch
    turn = make_pose(_rz(1.0), tip - _rz(1.0) @ tip)                    # 1° about z through the touch point
    assert touch_point_error_mm(turn @ obj, turn @ hand, obj, hand, hand_T_gel, gel_m) < 1e-9
    lever_mm = 1e3 * np.linalg.norm((tip - obj[:3, 3])[:2])
    c = contact_frame_error(turn @ obj, hand, obj, hand, hand_T_gel)
    assert np.isclose(c.trans_mm, lever_mm * np.radians(1.0), rtol=0.01) and np.isclose(c.rot_deg, 1.0)
    shifted = obj @ make_pose(np.eye(3), [0.002, 0.0, 0.0])
    assert np.isclose(touch_point_error_mm(shifted, hand, obj, hand, hand_T_gel, gel_m), 2.0)
    # symmetry about the object's z axis: half turned (c2) or any turn (cinf) is the same touch
    half = obj @ make_pose(_rz(180), [0.0, 0.0, 0.0])
    assert touch_point_error_mm(half, hand, obj, hand, hand_T_gel, gel_m) > 10.0
    assert touch_point_error_mm(half, hand, obj, hand, hand_T_gel, gel_m, "c2_z") < 1e-9
    spun = obj @ make_pose(_rz(37), [0.0, 0.0, 0.001])
    assert np.isclose(touch_point_error_mm(spun, hand, obj, hand, hand_T_gel, gel_m, "cinf_z"), 1.0)
    with pytest.raises(InputError):
        touch_point_error_mm(obj, hand, obj, hand, hand_T_gel, gel_m, "c1_z")


def test_fk_near_interpolates_and_holds_the_end_states_within_the_gap():
    truth = TruthTracker()
    for ms, x in ((0, 0.0), (8, 0.008), (16, 0.016)):
        truth(RobotState(10**9 + ms * 10**6, make_pose(t=(x, 0.0, 0.5))))
    assert truth.fk_near(10**9 + 4 * 10**6)[0, 3] == pytest.approx(0.004)
    # the settled press's truth comes a few ms after the last state: that state, not "no FK"
    assert truth.fk_near(10**9 + 20 * 10**6)[0, 3] == pytest.approx(0.016)
    assert truth.fk_near(10**9 - 5 * 10**6)[0, 3] == pytest.approx(0.0)
    assert truth.fk_near(10**9 + 40 * 10**6) is None      # beyond the 20 ms gap


def test_despeckle_removes_isolated_returns_and_keeps_holes():
    rng = np.random.default_rng(0)
    d = np.full((40, 40), 0.35)
    d[10:30, 10:30] = 0.33
    d[rng.integers(0, 40, 30), rng.integers(0, 40, 30)] = 0.2     # speckle
    d[0:3, 0:3] = np.nan
    out = despeckle_depth(d, 5)
    assert np.isnan(out[0:2, 0:2]).all()
    inner = out[12:28, 12:28]
    assert np.nanmax(np.abs(inner - 0.33)) < 1e-6
    assert despeckle_depth(d, 0) is d and despeckle_depth(None, 5) is None


def test_touch_uses_the_deepest_press_not_the_lift_off():
    from vtloc.frontends.core.records import GelSightFrame
    from vtloc.frontends.objects.library import load_object
    from vtloc.fusion.estimator.config import load_estimator_config
    from vtloc.fusion.pipeline.pipeline import Pipeline
    from vtloc.fusion.pipeline.settings import PipelineSettings

    pipe = Pipeline(load_rig(), load_object("box_cutter"), load_estimator_config(),
                    settings=PipelineSettings(poe=False, edges=False))
    processed = []
    pipe._process_touch = processed.append
    background = np.full((480, 640, 3), 100, np.uint8)

    def frame(stamp, press_dn):
        img = background.copy()
        img[200:280, 280:360] += np.uint8(press_dn)
        return GelSightFrame(stamp, img)

    frames = [GelSightFrame(0, background), frame(1, 20), frame(2, 60), frame(3, 60), frame(4, 30), frame(5, 10),
              GelSightFrame(6, background)]
    for f in frames:
        pipe.consume(f)
    assert [f.stamp_ns for f in processed] == [3]  # the deepest press; on a tie the later, settled frame


def test_a_calibration_that_does_not_fit_the_gelsight_fails_at_start():
    """The calibration loads when the pipeline is built (not at the first contact), so a rig whose
    GelSight is not the calibration's size is refused before any record, naming both sizes."""
    import dataclasses

    from vtloc.frontends.objects.library import load_object
    from vtloc.fusion.estimator.config import load_estimator_config
    from vtloc.fusion.pipeline.pipeline import Pipeline
    from vtloc.fusion.pipeline.settings import PipelineSettings

    rig = load_rig()
    small = dataclasses.replace(rig, gelsight=dataclasses.replace(rig.gelsight, width=320, height=240))
    with pytest.raises(InputError, match=r"640x480.*320x240"):
        Pipeline(small, load_object("box_cutter"), load_estimator_config(), settings=PipelineSettings(poe=False))
    # without touch the pipeline needs no calibration
    Pipeline(small, load_object("box_cutter"), load_estimator_config(),
             settings=PipelineSettings(poe=False, touch=False))


def test_every_mode_is_scored_at_the_press():
    """A mode whose last keyframe is the press gives its own hand estimate; one whose keyframes end
    higher up (vision) is scored with the FK hand at the press; without FK, the latest estimate."""
    from types import SimpleNamespace

    from vtloc.fusion.eval.metrics import hand_at_contact

    press = make_pose(np.eye(3), [0.5, 0.0, 0.05])
    estimate = make_pose(_rz(0.2), [0.5003, 0.0, 0.05])

    def estimator(last_fk):
        return SimpleNamespace(last_keyframe_fk=lambda: last_fk, hand_estimate=lambda i=-1: estimate.copy())

    np.testing.assert_array_equal(hand_at_contact(estimator(press.copy()), press), estimate)
    above = make_pose(np.eye(3), [0.5, 0.0, 0.058])
    np.testing.assert_array_equal(hand_at_contact(estimator(above), press), press)
    np.testing.assert_array_equal(hand_at_contact(estimator(above), None), estimate)
    assert hand_at_contact(estimator(None), None) is None


def test_a_frame_that_fails_to_decode_skips_its_edge_pose_and_is_counted():
    """A replayed color frame is decoded at its first use; one that cannot be is counted and skipped."""
    from vtloc.frontends.core.records import CameraFrame, EncodedRGB
    from vtloc.frontends.objects.library import load_object
    from vtloc.fusion.estimator.config import load_estimator_config
    from vtloc.fusion.pipeline.pipeline import Pipeline
    from vtloc.fusion.pipeline.settings import PipelineSettings

    rig = load_rig()
    cam = rig.cameras[0]
    pipeline = Pipeline(rig, load_object("box_cutter"), load_estimator_config(),
                        settings=PipelineSettings(poe=False, touch=False))
    down = make_pose(np.diag([1.0, -1.0, -1.0]), [0.5, 0.0, 0.3])       # 30 cm above the table, looking down
    pipeline.consume(RobotState(1_000, down))
    broken = EncodedRGB(b"\xff\xd8\xff\xd9", (cam.height, cam.width), f"camera {cam.name} color at 2000")
    pipeline.consume(CameraFrame(2_000, cam.name, broken))
    assert pipeline.counts["undecodable_frames"] == 1
    assert pipeline.cam_poses == []


@pytest.mark.parametrize("edges", [False, True])
def test_an_undecodable_frame_is_counted_once_whichever_frontend_reads_it(edges):
    """The heading reads the frame first (and comes back invalid); with edges on, the edge pose then fails
    on the same frame, which still counts once."""
    from vtloc.frontends.core.records import CameraFrame, EncodedRGB
    from vtloc.frontends.objects.library import load_object
    from vtloc.fusion.estimator.config import load_estimator_config
    from vtloc.fusion.pipeline.pipeline import Pipeline
    from vtloc.fusion.pipeline.settings import PipelineSettings

    rig = load_rig()
    cam = rig.cameras[0]
    pipeline = Pipeline(rig, load_object("box_cutter"), load_estimator_config(),
                        settings=PipelineSettings(touch=False, edges=edges))
    look_down = np.diag([1.0, -1.0, -1.0])
    pipeline.consume(RobotState(1_000, make_pose(look_down, [0.5, 0.0, 0.33])))
    blank = np.full((cam.height, cam.width, 3), 128, np.uint8)          # no edges, no texture: both skip it
    pipeline.consume(CameraFrame(2_000, cam.name, blank))
    pipeline.consume(RobotState(3_000, make_pose(look_down, [0.5, 0.0, 0.30])))   # 3 cm on: a heading is due
    broken = EncodedRGB(b"\xff\xd8\xff\xd9", (cam.height, cam.width), f"camera {cam.name} color at 4000")
    pipeline.consume(CameraFrame(4_000, cam.name, broken))
    assert len(pipeline.headings) == 1 and "undecodable" in pipeline.headings[0].reason
    assert pipeline.counts["undecodable_frames"] == 1


def test_a_turned_solve_that_runs_off_neither_replaces_nor_votes():
    """Turned retries are held to the screen: once one ran off to 196 m (tiny cost, nothing compared) and
    replaced the agreed pose at first trust."""
    from vtloc.frontends.objects.library import load_object
    from vtloc.fusion.pipeline.turns import TurnCheck, screened

    world_T_cam = make_pose(np.diag([1.0, -1.0, -1.0]), [0.5, 0.0, 0.4])   # 40 cm above, looking down
    agreed = CamPose(1, "rgbd", make_pose(np.eye(3), [0.0, 0.0, 0.4]), np.eye(6) * 1e-6, 1.0, 0.9, True, "improved")

    def solve_to(t_cam, cost):
        return lambda start: CamPose(1, "rgbd", make_pose(start[:3, :3], t_cam), np.eye(6) * 1e-6, cost, 0.9,
                                     True, "improved")

    screen = EdgeScreen(2, 0.015, 8.0, 0.03, 15.0)    # counts what the turned retries drop
    check = TurnCheck(load_object("box_cutter").mesh, 0.9, votes=1)
    ran_off = screened(solve_to([11.8, -13.6, 196.0], 0.01), world_T_cam, 0.4, 0.03, 15.0, screen.drop)
    turned, record = check.best_turned(agreed, ran_off)
    assert turned is None and not record["turned"]
    assert check.vote(agreed, ran_off) is None and check.evidence == 0.0       # no vote either
    # plausible in range and on the table, but 5 cm from where it started: also refused
    slid = screened(solve_to([0.05, 0.0, 0.4], 0.01), world_T_cam, 0.4, 0.03, 15.0, screen.drop)
    assert check.best_turned(agreed, slid)[0] is None
    assert screen.dropped == {"turned solve implausible": 2, "turned solve left its start": 1}
    # a turned solve that stays where it started and fits clearly better is still taken
    stays = screened(lambda start: CamPose(1, "rgbd", start, np.eye(6) * 1e-6, 0.5, 0.9, True, "improved"),
                     world_T_cam, 0.4, 0.03, 15.0, screen.drop)
    assert check.best_turned(agreed, stays)[0] is not None


def test_look_alikes_count_failed_fits_in_a_row_and_borrow_recent_depth_only():
    from vtloc.frontends.edges.improved import DEPTH_DISAGREES, OFF_TABLE
    from vtloc.fusion.pipeline.look_alikes import DEPTH_BORROW_NS, LookAlikes
    from vtloc.fusion.pipeline.settings import PipelineSettings

    checks = LookAlikes(PipelineSettings(edge_reacquire_after=3), table_z_m=0.0)
    failed = CamPose(1, "rgbd", np.eye(4), np.eye(6), float("inf"), 0.0, False, "improved", DEPTH_DISAGREES)
    other = CamPose(1, "rgbd", np.eye(4), np.eye(6), float("inf"), 0.0, False, "improved", OFF_TABLE)
    good = _cam_pose(make_pose(np.eye(3), [0.0, 0.0, 0.4]))
    prior = np.eye(4)
    assert [checks.failed_again(failed, prior) for _ in range(2)] == [False, False]
    assert not checks.failed_again(other, prior)            # off the table (maybe range): neither counts nor resets
    assert checks.failed_again(failed, prior)               # the third in a row
    assert not checks.failed_again(failed, prior)           # counted afresh after a restart
    assert not checks.failed_again(good, prior) and not checks.failed_again(failed, prior)
    assert not checks.failed_again(failed, None)            # from the coarse step: not vision's estimate
    # a colour-only camera borrows the latest depth frame while it is recent
    K = np.array([[450.0, 0.0, 320.0], [0.0, 450.0, 240.0], [0.0, 0.0, 1.0]])
    world_T_depth = make_pose(np.diag([1.0, -1.0, -1.0]), [0.4, 0.0, 0.5])     # looking straight down
    checks.remember_depth(10**9, world_T_depth, K, np.full((480, 640), 0.5))
    world_T_wide = make_pose(np.diag([1.0, -1.0, -1.0]), [0.45, 0.0, 0.5])
    borrowed = checks.depth_check(K, None, 10**9 + DEPTH_BORROW_NS, world_T_wide)
    assert borrowed is not None and borrowed.scale == pytest.approx(1.0)
    assert np.allclose(borrowed.depth_cam_T_cam[:3, 3], [0.05, 0.0, 0.0])
    assert checks.depth_check(K, None, 10**9 + DEPTH_BORROW_NS + 1, world_T_wide) is None
    assert LookAlikes(PipelineSettings(edge_depth_check=False), 0.0).depth_check(
        K, np.full((480, 640), 0.5), 1, world_T_depth) is None
    # the table judges with or without depth, its tolerance grown with range and by the fit's own σ
    table, depth = checks.checks(K, np.full((480, 640), 0.5), 2 * 10**9, world_T_depth, 0.5)
    assert table is not None and depth is not None and table.sigmas == pytest.approx(3.0)
    table, depth = checks.checks(K, None, 5 * 10**9, world_T_wide, 0.5)        # no recent depth frame
    assert depth is None and table is not None and table.tolerance_m == pytest.approx(0.01 + 0.04 * 0.5)
    table, _ = LookAlikes(PipelineSettings(edge_rests_on_table=False), 0.0).checks(K, None, 1, world_T_wide, 0.5)
    assert table is None


def test_the_edge_model_samples_the_objects_edge_mesh_where_it_has_one():
    import dataclasses

    import trimesh

    from vtloc.frontends.objects.library import load_object
    from vtloc.fusion.estimator.config import load_estimator_config
    from vtloc.fusion.pipeline.pipeline import Pipeline
    from vtloc.fusion.pipeline.settings import PipelineSettings

    obj = load_object("box_cutter")
    settings = PipelineSettings(poe=False)
    assert Pipeline(load_rig(), obj, load_estimator_config(), settings=settings).edge_model.mesh is obj.visual_mesh
    coarse = trimesh.creation.box(extents=obj.visual_mesh.extents)      # a simplified scan stands in
    with_edges = dataclasses.replace(obj, edge_mesh=coarse)
    assert Pipeline(load_rig(), with_edges, load_estimator_config(), settings=settings).edge_model.mesh is coarse
