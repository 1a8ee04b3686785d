"""`bench speed`: the JSON it writes and its arithmetic (no timing is asserted: the machine is shared)."""

import json
import math

import pytest

from vtloc.fusion.bench.speed import _pair_stats, replay_figures
from vtloc.fusion.cli.main import main


def test_real_time_factor_and_breakdown_arithmetic():
    summary = {"log_duration_s": 10.0, "copy_inputs_s": 0.5, "wait_inputs_s": 0.25,
               "diagnostics": {"timings_ms": {
                   "poe": {"n": 4, "median": 100.0, "total": 400.0},
                   "edge_images": {"n": 2, "median": 50.0, "total": 100.0},
                   "edges": {"n": 2, "median": 500.0, "total": 1000.0},
                   "tactile": {"n": 1, "median": 300.0, "total": 300.0},
                   "align": {"n": 1, "median": 200.0, "total": 200.0},        # inside tactile: not summed again
                   "align_paper": {"n": 0, "median": None, "total": 0.0},
                   "update": {"n": 3, "median": 100.0, "total": 300.0}}}}
    r = replay_figures(summary, wall_s=4.0, cpu_s=2.5)
    assert r["real_time_factor"] == pytest.approx(2.5)
    assert r["real_time_factor_cpu"] == pytest.approx(4.0)
    b = r["breakdown_ms"]
    assert b["copy_inputs"] == pytest.approx(500.0)
    assert b["wait_inputs"] == pytest.approx(250.0)
    # the copy runs beside the pipeline (reader thread): waiting for input counts, the copy does not
    assert b["other"] == pytest.approx(4000.0 - (400 + 100 + 1000 + 300 + 300 + 250))
    assert r["breakdown_n"]["poe"] == 4 and r["breakdown_n"]["align_paper"] == 0


def test_pair_ratios_are_improved_over_paper_medians():
    s = _pair_stats([10.0, 30.0, 20.0], [5.0, 6.0, 7.0], [1.0, 2.0, 4.0], [0.5, 0.5, 0.5])
    assert s["paper_median_ms"] == 20.0 and s["improved_median_ms"] == 2.0
    assert s["ratio_improved_over_paper"] == pytest.approx(0.1)
    assert s["ratio_improved_over_paper_cpu"] == pytest.approx(0.5 / 6.0)


def _finite(x) -> bool:
    return isinstance(x, (int, float)) and math.isfinite(x)


def test_poe_and_isam_sections_with_tiny_sizes(tmp_path, capsys):
    out = tmp_path / "speed.json"
    assert main(["bench", "speed", "--only", "poe,isam", "--poe-pairs", "2", "--keyframes", "10", "20",
                 "--json", str(out)]) == 0
    data = json.loads(out.read_text())
    assert "edges" not in data and "replay" not in data
    poe = data["poe"]
    assert poe["pairs"] == 2
    for key in ("paper_median_ms", "improved_median_ms", "paper_median_cpu_ms", "improved_median_cpu_ms"):
        assert _finite(poe[key]) and poe[key] > 0, key
    assert poe["ratio_improved_over_paper"] == pytest.approx(poe["improved_median_ms"] / poe["paper_median_ms"])
    isam = data["isam"]
    for size in ("10", "20"):
        for key in ("median_update_ms", "p95_update_ms", "last100_median_update_ms"):
            assert _finite(isam[size][key]), (size, key)
    assert isam["flat_ratio"] == pytest.approx(isam["20"]["last100_median_update_ms"] / isam["10"]["median_update_ms"])
    assert "| poe (per pair) |" in capsys.readouterr().out


def test_replay_section_on_a_small_log(tmp_path):
    from vtloc.fusion.log.example import write_example_log

    log = write_example_log(tmp_path / "example.mcap", frames=4)
    out = tmp_path / "speed.json"
    # without the sequential mode the paper's tactile aligner is not run (and the test stays fast)
    assert main(["bench", "speed", "--only", "replay", "--log", str(log), "--object", "box_cutter",
                 "--modes", "vision,fused", "--json", str(out)]) == 0
    r = json.loads(out.read_text())["replay"]
    assert r["modes"] == ["fused", "vision"]
    assert r["log_duration_s"] == pytest.approx(3 * 0.033333333, abs=1e-6)   # 4 steps at 30 Hz
    assert r["real_time_factor"] == pytest.approx(r["log_duration_s"] / r["wall_s"])
    assert r["real_time_factor_cpu"] == pytest.approx(r["log_duration_s"] / r["cpu_s"])
    b = r["breakdown_ms"]
    assert {"poe", "edge_images", "edges", "tactile", "update", "copy_inputs", "wait_inputs", "other"} <= set(b)
    assert r["breakdown_n"]["align_paper"] == 0 and b["align_paper"] == 0.0
    accounted = sum(b[k] for k in ("poe", "edge_images", "edges", "tactile", "update", "wait_inputs"))
    assert b["other"] == pytest.approx(max(0.0, 1e3 * r["wall_s"] - accounted))
    # the replay ran in a process of its own: its peak memory and CPU per second of log, also at the top
    data = json.loads(out.read_text())
    assert 50.0 < r["peak_rss_mb"] < 4096.0 and r["cpu_s_per_log_s"] == pytest.approx(r["cpu_s"] / r["log_duration_s"])
    assert data["replay_rtf"] == r["real_time_factor"] and data["replay_peak_rss_mb"] == r["peak_rss_mb"]
    assert data["replay_fused_rtf"] is None and "replay_fused" not in data      # --modes given: that replay only


def test_demo_section_reports_the_child_process_peak_memory():
    import sys

    from vtloc.fusion.bench.speed import bench_demo

    d = bench_demo([sys.executable, "-c", "x = bytearray(200 * 2**20); x[::4096] = b'1' * len(x[::4096])"])
    assert d["peak_rss_mb"] > 200.0 and d["wall_s"] > 0 and d["cpu_s"] >= 0


def test_replay_modes_option_needs_fused():
    from vtloc.fusion.estimator.estimator import parse_modes

    assert parse_modes("vision,fused") == ("vision", "fused")
    for bad in ("vision", "fused,paper", ""):
        with pytest.raises(ValueError, match="including fused"):
            parse_modes(bad)


def test_tactile_section_times_both_aligners_on_the_same_touch(tmp_path, capsys, monkeypatch):
    """The paper's aligner takes about 40 s a touch, so here it is stood in for by the improved one: the
    section's plumbing, its JSON and its table row are what is checked."""
    from vtloc.frontends.tactile import align as improved
    from vtloc.frontends.tactile import paper

    seen = []

    def stand_in(*args, settings=None):
        seen.append((args[4].copy(), settings.levels, settings.max_iterations))
        return improved.align(*args)

    monkeypatch.setattr(paper, "align_paper", stand_in)
    out = tmp_path / "speed.json"
    assert main(["bench", "speed", "--only", "tactile", "--touches", "2", "--json", str(out)]) == 0
    data = json.loads(out.read_text())
    t = data["tactile"]
    assert t["touches"] == 2 and t["paper_valid"] == 2 and t["improved_valid"] == 2
    for key in ("paper_median_ms", "improved_median_ms", "paper_median_cpu_ms", "improved_median_cpu_ms"):
        assert _finite(t[key]) and t[key] > 0, key
    assert data["tactile_ms"] == t["improved_median_ms"] and data["tactile_paper_ms"] == t["paper_median_ms"]
    assert len(seen) == 2 and seen[0][1:] == ((0, 1, 2, 3, 4), 40)        # the pipeline's pyramid and steps
    assert "| tactile (per touch) |" in capsys.readouterr().out
