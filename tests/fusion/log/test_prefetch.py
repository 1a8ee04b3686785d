"""The replay's read-ahead thread (``fusion.prefetch``) and heading schedule (``fusion.headings_ahead``)."""

import threading

import numpy as np
import pytest

from vtloc.frontends.core.poses import make_pose
from vtloc.frontends.core.records import CameraFrame
from vtloc.fusion.log.prefetch import Prefetch
from vtloc.fusion.pipeline.headings import HeadingSchedule


def test_items_come_in_order_and_all_of_them():
    with Prefetch(range(1000), max_items=4) as p:
        assert list(p) == list(range(1000))


def test_a_source_error_is_raised_in_the_consumer_at_its_place():
    def source():
        yield 1
        yield 2
        raise ValueError("corrupt chunk")

    got = []
    with Prefetch(source(), max_items=2) as p, pytest.raises(ValueError, match="corrupt chunk"):
        for item in p:
            got.append(item)
    assert got == [1, 2]


def test_close_stops_a_source_that_would_run_forever():
    made = []

    def endless():
        k = 0
        while True:
            made.append(k)
            yield k
            k += 1

    p = Prefetch(endless(), max_items=3)
    it = iter(p)
    assert [next(it) for _ in range(5)] == [0, 1, 2, 3, 4]
    p.close()
    assert not any(t.name == "vtloc-prefetch" and t.is_alive() for t in threading.enumerate())
    assert len(made) <= 5 + 3 + 2     # it stopped within the queue's bound, not at memory's end


def test_bad_queue_size_is_refused():
    with pytest.raises(ValueError, match="max_items"):
        Prefetch([], max_items=0)


def _frame(stamp_ns, shape=(48, 64, 3), camera_id="rgbd"):
    return CameraFrame(stamp_ns, camera_id, np.full(shape, 128, np.uint8))


def _at(z):
    return make_pose(np.eye(3), [0.5, 0.0, z])


def test_schedule_pairs_each_frame_with_the_anchor_once_far_enough():
    s = HeadingSchedule(every_m=0.02)
    assert s.offer(_frame(1), _at(0.50)) is None                   # the first frame is the anchor
    assert s.offer(_frame(2), _at(0.49)) is None                   # 1 cm: too close
    prev, prev_T = s.offer(_frame(3), _at(0.479))                  # 2.1 cm: a pair, and a new anchor
    assert prev.stamp_ns == 1 and prev_T[2, 3] == pytest.approx(0.50)
    assert s.offer(_frame(4), _at(0.47)) is None
    assert s.offer(_frame(5, camera_id="wide"), _at(0.40)) is None  # cameras have their own anchors
    assert s.offer(_frame(6, shape=(24, 32, 3)), _at(0.40)) is None  # a size change restarts the anchor
    assert s.offer(_frame(7, shape=(24, 32, 3)), _at(0.37))[0].stamp_ns == 6


def test_heading_workers_bad_count_is_refused(tmp_path, capsys):
    """``vtloc replay --heading-workers 0`` stops at the argument, naming the bad value."""
    from vtloc.fusion.cli.main import main

    with pytest.raises(SystemExit) as exc:
        main(["replay", str(tmp_path / "log.mcap"), "--out", str(tmp_path / "out.mcap"), "--heading-workers", "0"])
    assert exc.value.code == 2
    err = capsys.readouterr().err
    assert "--heading-workers" in err and "got 0" in err


def test_default_heading_workers_one_per_core_at_most_four():
    import os
    from unittest import mock

    from vtloc.fusion.pipeline.headings import default_workers

    with_cores = {}
    for cores in (1, 2, 3, 8, 64):
        with mock.patch.object(os, "cpu_count", return_value=cores):
            with_cores[cores] = default_workers()
    assert with_cores == {1: 1, 2: 2, 3: 3, 8: 4, 64: 4}
