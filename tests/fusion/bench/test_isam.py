"""`vtloc bench isam` runs end to end on a small graph and reports consistent figures (no timing asserts)."""

import argparse
import json

from vtloc.fusion.bench import isam as bench_isam


def test_bench_isam_small(tmp_path, capsys):
    parser = argparse.ArgumentParser()
    bench_isam.add_arguments(parser)
    out = tmp_path / "isam.json"
    assert bench_isam.run(parser.parse_args(["--keyframes", "30", "--json", str(out)])) == 0
    assert "| keyframes |" in capsys.readouterr().out
    (size,) = json.loads(out.read_text())["sizes"]
    assert size["keyframes"] == 30 and size["touch_accepted"]
    assert size["online_vs_batch_mm"] < 0.1 and size["online_vs_batch_deg"] < 0.05
    assert size["median_update_ms"] > 0 and size["p95_update_ms"] >= size["median_update_ms"]
    assert size["error_mm"] < 2.0
