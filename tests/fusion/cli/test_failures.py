"""The command line's failures: outputs that would harm an input, write errors, bad numbers, signals.

Every failure is one ``vtloc: error:`` (or ``vtloc: interrupted``) line with the documented exit code, and
the input's sha256 is the same afterwards in every case.
"""

from __future__ import annotations

import dataclasses
import errno
import hashlib
import json
import os
import resource
import signal
import subprocess
import sys
import tempfile
import time

import pytest
import trimesh

from vtloc.fusion.cli.main import main
from vtloc.fusion.estimator.config import EstimatorConfig
from vtloc.fusion.log.reader import LogReader
from vtloc.fusion.log.writer import LogWriter
from vtloc.fusion.pipeline.settings import PipelineSettings

pytestmark = pytest.mark.reliability

VTLOC = [sys.executable, "-m", "vtloc.fusion.cli.main"]


def _write_log(folder, log_kit, frames: int, name: str = "a.mcap"):
    box = trimesh.creation.box((0.04, 0.03, 0.02))
    box.apply_translation((0.0, 0.0, 0.01))
    box.export(folder / "box.stl")
    metadata = {"object": {"name": "box", "path": str(folder / "box.stl")},
                "vtloc_session": {"estimator_config": json.dumps(dataclasses.asdict(EstimatorConfig())),
                                  "pipeline_settings": json.dumps(dataclasses.asdict(PipelineSettings(
                                      touch=False, poe=False, edges=False)))}}
    rig = log_kit.tiny_rig()
    path = folder / name
    with LogWriter(path, rig=rig, metadata=metadata) as writer:
        for record in log_kit.make_records(rig, frames):
            writer.write(record)
    return path


@pytest.fixture(scope="module")
def small_log(tmp_path_factory, log_kit):
    return _write_log(tmp_path_factory.mktemp("small"), log_kit, 6)


@pytest.fixture
def log(small_log, tmp_path):
    """A private copy of the small log in this test's folder, and its sha256."""
    path = tmp_path / "a.mcap"
    path.write_bytes(small_log.read_bytes())
    (tmp_path / "box.stl").write_bytes((small_log.parent / "box.stl").read_bytes())
    return path, _sha(path)


def _sha(path) -> str:
    return hashlib.sha256(open(path, "rb").read()).hexdigest()


def _cli(capsys, *argv) -> tuple[int, str, str]:
    try:
        code = main([str(a) for a in argv])
    except SystemExit as exc:          # argparse: usage errors
        code = exc.code
    out = capsys.readouterr()
    return code, out.out, out.err


def _one_line(err: str, start: str = "vtloc: error: ") -> str:
    lines = [line for line in err.splitlines() if line.strip()]
    assert len(lines) == 1 and lines[0].startswith(start), err
    return lines[0]


def _replay(*extra):
    return ["replay", *extra, "--modes", "fused", "--heading-workers", "1"]


# ------------------------------------------------------------------------------------ same-path outputs
@pytest.mark.parametrize("spelling", ["same", "symlink", "hardlink", "dotdot"])
def test_replay_refuses_an_output_that_is_its_input(spelling, log, capsys):
    path, digest = log
    folder = path.parent
    out = {"same": path, "dotdot": folder / "sub" / ".." / path.name,
           "symlink": folder / "link.mcap", "hardlink": folder / "hard.mcap"}[spelling]
    (folder / "sub").mkdir()
    os.symlink(path, folder / "link.mcap")
    os.link(path, folder / "hard.mcap")
    for force in ([], ["--force"]):              # --force never lets an output replace an input
        code, _, err = _cli(capsys, *_replay(path, "--out", out, *force))
        assert code == 1 and "is the input" in _one_line(err)
    code, _, err = _cli(capsys, *_replay(path, "--out", folder / "o.mcap", "--json", out))
    assert code == 1 and "is the input" in _one_line(err) and not (folder / "o.mcap").exists()
    assert _sha(path) == digest


def test_json_and_out_must_differ_and_existing_outputs_need_force(log, capsys):
    path, digest = log
    out = path.parent / "o.mcap"
    code, _, err = _cli(capsys, *_replay(path, "--out", out, "--json", out))
    assert code == 1 and "two outputs" in _one_line(err) and not out.exists()
    out.write_bytes(b"an older result")
    code, _, err = _cli(capsys, *_replay(path, "--out", out))
    assert code == 1 and "--force" in _one_line(err) and out.read_bytes() == b"an older result"
    code, _, err = _cli(capsys, *_replay(path, "--out", out, "--force", "--json", path.parent / "s.json"))
    assert code == 0, err
    assert LogReader(out).complete and json.loads((path.parent / "s.json").read_text())["out"] == str(out)
    assert _sha(path) == digest


def test_inspect_example_and_json_do_not_overwrite_without_force(tmp_path, capsys):
    example = tmp_path / "ex.mcap"
    example.write_bytes(b"someone's file")
    code, _, err = _cli(capsys, "inspect", "--example", example)
    assert code == 1 and "--force" in _one_line(err) and example.read_bytes() == b"someone's file"
    code, _, _ = _cli(capsys, "inspect", "--example", example, "--force")
    assert code == 0 and LogReader(example).complete
    report = tmp_path / "r.json"
    report.write_text("keep")
    code, _, err = _cli(capsys, "inspect", example, "--json", report)
    assert code == 1 and report.read_text() == "keep"
    code, _, err = _cli(capsys, "inspect", example, "--json", example, "--force")
    assert code == 1 and "is the input" in _one_line(err) and LogReader(example).complete


def test_a_second_writer_of_one_output_is_refused(log, capsys):
    from vtloc.frontends.core.outputs import AtomicFile

    path, digest = log
    out = path.parent / "o.mcap"
    holder = AtomicFile(out)                     # another replay writing this output right now
    try:
        code, _, err = _cli(capsys, *_replay(path, "--out", out))
        assert code == 1 and "another process is writing it" in _one_line(err)
    finally:
        holder.abort()
    assert not out.exists() and _sha(path) == digest


# ------------------------------------------------------------------------------------------ write errors
def _limit_file_size(max_bytes: int):
    def limit():
        signal.signal(signal.SIGXFSZ, signal.SIG_IGN)      # a write past the limit fails with EFBIG
        resource.setrlimit(resource.RLIMIT_FSIZE, (max_bytes, max_bytes))
    return limit


def test_a_full_disk_during_a_replay_is_one_line_and_leaves_nothing(log):
    path, digest = log
    out = path.parent / "o.mcap"
    r = subprocess.run([*VTLOC, *_replay(path, "--out", out)], capture_output=True, text=True, timeout=300,
                       preexec_fn=_limit_file_size(path.stat().st_size // 3))
    assert r.returncode == 1, r.stderr
    line = _one_line(r.stderr)
    assert str(out) in line and "File too large" in line
    assert not out.exists() and sorted(p.name for p in path.parent.iterdir() if p.name.startswith(".")) == []
    assert _sha(path) == digest


@pytest.mark.skipif(not os.path.exists("/dev/full"), reason="needs /dev/full")
def test_dev_full_as_output_json_or_stdout_is_one_line(log):
    path, digest = log
    for argv in (_replay(path, "--out", "/dev/full"),
                 _replay(path, "--out", path.parent / "o.mcap", "--json", "/dev/full")):
        r = subprocess.run([*VTLOC, *argv], capture_output=True, text=True, timeout=300)
        assert r.returncode == 1 and "No space left on device" in _one_line(r.stderr), r.stderr
    with open("/dev/full", "w") as full:
        r = subprocess.run([*VTLOC, "inspect", str(path)], stdout=full, stderr=subprocess.PIPE, text=True,
                           timeout=300)
    assert r.returncode == 1 and "No space left on device" in _one_line(r.stderr), r.stderr
    assert _sha(path) == digest


def test_a_closed_stdout_for_json_is_one_line(log):
    path, _ = log
    r = subprocess.run([*VTLOC, "inspect", str(path), "--json", "-"], capture_output=False, stdout=None,
                       stderr=subprocess.PIPE, text=True, timeout=300, preexec_fn=lambda: os.close(1))
    assert r.returncode == 1 and "stdout is closed" in _one_line(r.stderr), r.stderr


@pytest.mark.parametrize("code, text", [(errno.EROFS, "Read-only file system"), (errno.EACCES, "Permission denied")])
def test_read_only_or_unwritable_folders_are_one_line_naming_the_file(code, text, log, capsys, monkeypatch):
    path, digest = log

    def refuse(*_args, **_kwargs):
        raise OSError(code, text)

    monkeypatch.setattr(tempfile, "mkstemp", refuse)
    out = path.parent / "o.mcap"
    code_, _, err = _cli(capsys, *_replay(path, "--out", out))
    line = _one_line(err)
    assert code_ == 1 and str(out) in line and text in line
    code_, _, err = _cli(capsys, "-vv", *_replay(path, "--out", out))
    assert code_ == 1 and "Traceback" in err and f"[Errno {code}] {text}" in err     # -vv keeps the cause
    assert not out.exists() and _sha(path) == digest


def test_an_unwritable_json_path_is_found_before_the_replay(log, capsys):
    path, digest = log
    out = path.parent / "o.mcap"
    code, _, err = _cli(capsys, *_replay(path, "--out", out, "--json", path / "summary.json"))
    assert code == 1 and "summary.json" in _one_line(err)
    assert not out.exists() and not (path.parent / "summary.json").exists() and _sha(path) == digest


# ------------------------------------------------------------------------------------------ numbers
@pytest.mark.parametrize("argv, option", [
    (["run", "--robot", "127.0.0.9", "--out", "x.mcap", "--goal", "a,b,c"], "--goal"),
    (["run", "--robot", "127.0.0.9", "--out", "x.mcap", "--goal", "0.1,0.2"], "--goal"),
    (["run", "--robot", "127.0.0.9", "--out", "x.mcap", "--speed", "nan"], "--speed"),
    (["run", "--robot", "127.0.0.9", "--out", "x.mcap", "--waypoints", "0"], "--waypoints"),
    (["sim-controller", "--start", "1,2,3"], "--start"),
    (["sim-controller", "--address", "::1"], "--address"),
    (["sim-controller", "--play-deg", "inf"], "--play-deg"),
    (["replay", "a.mcap", "--out", "b.mcap", "--heading-workers", "0"], "--heading-workers"),
    (["tactile", "a.png", "--out", "o", "--pixmm", "-1"], "--pixmm"),
    (["calibrate-gelsight", "p.npz", "--ball-radius-mm", "x", "--pixmm", "0.03", "--out", "c.npz"],
     "--ball-radius-mm"),
])
def test_bad_numeric_options_are_usage_errors_naming_the_option(argv, option, capsys):
    t0 = time.monotonic()
    code, _, err = _cli(capsys, *argv)
    assert code == 2 and f"argument {option}" in err and "Traceback" not in err, err
    assert time.monotonic() - t0 < 10.0          # refused by the parser, not after a 30 s wait for a server


# ------------------------------------------------------------------------------------------ signals
@pytest.fixture(scope="module")
def long_log(tmp_path_factory, log_kit):
    """A log that takes a replay several seconds, so that a signal lands in the middle of it."""
    return _write_log(tmp_path_factory.mktemp("long"), log_kit, 2500)


def _start_replay(path, out):
    proc = subprocess.Popen([*VTLOC, *_replay(path, "--out", out)], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline and proc.poll() is None:
        if any(p.name.startswith(f".{out.name}.") and p.name.endswith(".partial") for p in out.parent.iterdir()):
            time.sleep(0.5)                  # the output is being written: the replay is under way
            return proc
        time.sleep(0.05)
    proc.kill()
    pytest.fail(f"the replay never started writing: {proc.communicate()[1][-2000:]}")


@pytest.mark.parametrize("sig, code", [(signal.SIGINT, 130), (signal.SIGTERM, 143)])
def test_a_signal_to_replay_leaves_an_output_marked_partial(sig, code, long_log, tmp_path, capsys):
    digest = _sha(long_log)
    out = tmp_path / "o.mcap"
    proc = _start_replay(long_log, out)
    proc.send_signal(sig)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == code, err
    line = _one_line(err, f"vtloc: interrupted by {sig.name}")
    assert "marked partial" in line and str(out) in line
    written = LogReader(out)
    assert written.complete and sig.name in written.partial["reason"]
    assert 0 < float(written.partial["input_covered_s"]) < float(written.partial["input_duration_s"])
    rc, text, _ = _cli(capsys, "inspect", out, "--no-decode")
    assert rc == 0 and "PARTIAL" in text and "partial:" in text
    assert _sha(long_log) == digest


def test_sigkill_of_replay_leaves_nothing_at_the_output_path(long_log, tmp_path):
    digest = _sha(long_log)
    out = tmp_path / "o.mcap"
    proc = _start_replay(long_log, out)
    proc.kill()
    proc.communicate(timeout=60)
    assert not out.exists()                     # only the hidden, readable .o.mcap.*.partial remains
    left = [p for p in tmp_path.iterdir() if p.name.endswith(".partial")]
    assert len(left) == 1 and LogReader(left[0]).message_count >= 0
    assert _sha(long_log) == digest


def test_replay_draws_no_progress_bar_on_a_non_terminal(log, capsys):
    path, _ = log
    code, _, err = _cli(capsys, *_replay(path, "--out", path.parent / "o.mcap"))
    assert code == 0 and "rec/s" not in err and "replay:" not in err, err


def test_an_internal_error_is_one_line_too(capsys, monkeypatch):
    from vtloc.fusion.cli import inspect as inspect_command

    def broken(*_args, **_kwargs):
        raise TypeError("a bug")

    monkeypatch.setattr(inspect_command, "inspect_log", broken)
    code, _, err = _cli(capsys, "inspect", "x.mcap")
    assert code == 1 and "internal error: TypeError: a bug" in _one_line(err)
