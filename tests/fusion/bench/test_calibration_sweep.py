"""``vtloc bench calibration`` runs its seeds as a sweep: the sessions are stood in for here (one takes about
15 minutes to simulate), so what is checked is the plumbing: a trial per seed, the recorded log reused,
the summary over the seeds and the sweep block in the JSON."""

from __future__ import annotations

import json

from vtloc.fusion.bench import calibration
from vtloc.fusion.cli.main import main


def _session(seed: int) -> dict:
    z = [0.5 * (seed + 1)] * 6
    return {"cameras": {"rgbd": {"mm": 0.1 * (seed + 1), "deg": 0.01, "z": z, "closed_forms": {"tsai": (0.3, 0.02)},
                                 "start": "tsai", "views": 12}},
            "latency": {"rgbd": {"error_ms": 0.1 * seed, "z": 0.5, "sigma_ms": 0.2}},
            "gel_mount": {"mm": 0.2, "deg": 0.1, "z": z, "touches": 6}}


def test_seeds_are_a_sweep_and_a_kept_log_is_reused(tmp_path, monkeypatch, capsys):
    recorded, scored = [], []

    def record(path, *, scenario, seed, scenario_overrides=None, progress=True):
        recorded.append(seed)
        path.write_bytes(b"log")
        path.with_suffix(".object.stl").write_bytes(b"mesh")

    def score(path):
        scored.append(path.name)
        return _session(int(path.stem.split("_")[-1]))

    monkeypatch.setattr("vtloc.fusion.session.sim.record_sim_run", record)
    monkeypatch.setattr(calibration, "run_session", score)
    out = tmp_path / "calibration.json"
    args = ["bench", "calibration", "--seeds", "2", "--first-seed", "3", "--keep", str(tmp_path / "logs"),
            "--json", str(out)]
    assert main(args) == 0
    doc = json.loads(out.read_text())
    assert [s["seed"] for s in doc["sessions"]] == [3, 4] and recorded == [3, 4]
    assert doc["summary"]["cameras"]["rgbd"]["worst_mm"] == 0.5
    assert doc["sweep"]["complete"] and [o["key"] for o in doc["sweep"]["outcomes"]] == ["seed3", "seed4"]
    assert "worst of 2 seeds" in capsys.readouterr().out
    out.unlink()
    assert main(args) == 0 and recorded == [3, 4]          # the kept logs are scored again, not re-recorded
    assert scored == ["handeye_3.mcap", "handeye_4.mcap"] * 2
