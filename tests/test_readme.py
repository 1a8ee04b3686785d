"""The README's "Use from Python" example runs as written and gives a constrained, accurate estimate."""

import re
from pathlib import Path

import numpy as np

README = Path(__file__).resolve().parents[1] / "README.md"


def _python_blocks(section: str) -> list[str]:
    text = README.read_text()
    start = text.index(f"## {section}")
    end = text.find("\n## ", start + 1)
    return re.findall(r"```python\n(.*?)```", text[start:end if end > 0 else None], flags=re.S)


def test_use_from_python_example_runs(tmp_path, monkeypatch, capsys):
    blocks = _python_blocks("Use from Python")
    assert len(blocks) == 1
    monkeypatch.chdir(tmp_path)
    namespace: dict = {}
    exec(compile(blocks[0], "README.md", "exec"), namespace)
    fused = namespace["fused"]
    assert fused.constrained and fused.cov.shape == (6, 6)
    assert np.all(np.sqrt(np.diag(fused.cov)[3:]) < 5e-3)      # the exact scenario localizes to mm
    out = capsys.readouterr().out
    assert "world_T_obj" in out and "1-sigma of the position (mm)" in out
    assert (tmp_path / "approach.mcap").stat().st_size > 0
