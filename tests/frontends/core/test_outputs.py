"""``outputs``: an output never replaces an input, whatever the path's spelling; files appear complete
or not at all; an existing file needs ``overwrite``; one writer per target."""

from __future__ import annotations

import hashlib
import os

import pytest

from vtloc.frontends.core.errors import OutputError
from vtloc.frontends.core.outputs import AtomicFile, check_outputs, same_file, write_bytes

pytestmark = pytest.mark.reliability


@pytest.fixture
def source(tmp_path):
    path = tmp_path / "a.mcap"
    path.write_bytes(b"the input" * 1000)
    return path


def _digest(path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def _spellings(source):
    """The input under other names: a symlink, a hard link, a path through ``sub/..``."""
    folder = source.parent
    (folder / "sub").mkdir()
    os.symlink(source, folder / "link.mcap")
    os.link(source, folder / "hard.mcap")
    return {"same": source, "symlink": folder / "link.mcap", "hardlink": folder / "hard.mcap",
            "dotdot": folder / "sub" / ".." / source.name}


def test_every_spelling_of_the_input_is_refused_and_the_input_is_unchanged(source):
    before = _digest(source)
    for name, path in _spellings(source).items():
        assert same_file(path, source), name
        with pytest.raises(OutputError, match="is the input"):
            check_outputs([path], [source], force=True)
        with pytest.raises(OutputError, match="is the input"):
            write_bytes(path, b"overwritten", inputs=[source])
        assert _digest(source) == before, name


def test_outputs_must_differ_from_each_other_and_existing_ones_need_force(tmp_path, source):
    out = tmp_path / "out.json"
    with pytest.raises(OutputError, match="two outputs"):
        check_outputs([out, tmp_path / "sub" / ".." / "out.json"], [source])
    check_outputs([out, None, "-"], [source])           # absent, unset and stdout are fine
    out.write_text("old")
    with pytest.raises(OutputError, match="--force"):
        check_outputs([out], [source])
    check_outputs([out], [source], force=True)
    with pytest.raises(OutputError, match="folder"):
        check_outputs([tmp_path], [source], force=True)
    with pytest.raises(OutputError, match="cannot write there"):
        check_outputs([source / "inside.json"], [])     # a folder that cannot exist: found before any work


def test_a_file_appears_complete_or_not_at_all(tmp_path):
    target = tmp_path / "out.bin"
    out = AtomicFile(target)
    out.stream.write(b"half")
    assert not target.exists() and out.tmp.parent == tmp_path     # written beside the target, not at it
    out.abort()
    assert sorted(os.listdir(tmp_path)) == []                      # nothing left: no temporary, no lock
    target.write_bytes(b"old")
    with pytest.raises(RuntimeError), AtomicFile(target) as failing:
        failing.stream.write(b"new but never finished")
        raise RuntimeError("the writer failed")
    assert target.read_bytes() == b"old" and sorted(os.listdir(tmp_path)) == ["out.bin"]
    with AtomicFile(target) as done:
        done.stream.write(b"new")
    assert target.read_bytes() == b"new" and sorted(os.listdir(tmp_path)) == ["out.bin"]
    assert oct(target.stat().st_mode & 0o777) != oct(0o600)       # the umask's mode, not mkstemp's 0600


def test_a_second_writer_of_one_target_is_refused(tmp_path):
    target = tmp_path / "out.mcap"
    first = AtomicFile(target)
    with pytest.raises(OutputError, match="another process is writing it"):
        AtomicFile(target)
    first.stream.write(b"one")
    first.commit()
    with AtomicFile(target) as second:        # the lock is released with the first writer
        second.stream.write(b"two")
    assert target.read_bytes() == b"two"


def test_overwrite_false_refuses_an_existing_file(tmp_path):
    target = tmp_path / "out.json"
    target.write_text("keep")
    with pytest.raises(OutputError, match="--force"):
        AtomicFile(target, overwrite=False)
    assert target.read_text() == "keep"


def test_a_device_is_written_in_place_and_a_full_one_is_one_clear_error():
    write_bytes("/dev/null", b"anything")               # not replaced by a regular file, not refused
    assert not os.path.isfile("/dev/null")
    if not os.path.exists("/dev/full"):
        pytest.skip("no /dev/full here")
    with pytest.raises(OutputError, match=r"/dev/full.*No space left on device"):
        write_bytes("/dev/full", b"x" * 100_000)
