"""Writing output files without ever harming an input.

Every file vtloc writes goes through ``AtomicFile``:

- an output that is the same file as an input (the same path, a symlink, a hard link, ``sub/../in``) is
  refused: files are compared by device and inode, so no spelling of a path gets past it;
- the content goes to a temporary file beside the target (``.NAME.XXXX.partial``, on the same file system)
  and is renamed into place only when complete, so a crash, a full disk or a kill never leaves a
  half-written file at the target; a process killed outright leaves only that temporary file;
- an existing regular file is replaced only with ``overwrite`` (the command line's ``--force``);
- one process at a time writes a target: a lock beside it (``.NAME.lock``, ``flock``) refuses a second
  writer, and is released by the kernel when its holder dies.

A target that exists and is not a regular file (``/dev/null``, a FIFO, a terminal) is written in place,
since it cannot be replaced; a folder is refused. ``check_outputs`` runs the same checks on a command's
outputs before it starts work, so a long replay is not lost to a name clash at its end.
"""

from __future__ import annotations

import errno
import fcntl
import os
import stat
import tempfile
from collections.abc import Iterable
from pathlib import Path

from vtloc.frontends.core.errors import OutputError

PathLike = str | os.PathLike


def _stat(path: PathLike) -> os.stat_result | None:
    try:
        return os.stat(path)
    except (OSError, ValueError):
        return None


def same_file(a: PathLike, b: PathLike) -> bool:
    """Whether two paths name one existing file (device and inode: links and ``..`` included)."""
    sa, sb = _stat(a), _stat(b)
    return sa is not None and sb is not None and (sa.st_dev, sa.st_ino) == (sb.st_dev, sb.st_ino)


def os_error_text(exc: OSError) -> str:
    """``strerror`` of an OS error ("No space left on device"), or its text when it has none."""
    return exc.strerror or str(exc) or type(exc).__name__


def refuse_inputs(out: PathLike, inputs: Iterable[PathLike | None], what: str = "output") -> None:
    """Raise ``OutputError`` when ``out`` is the same file as any of ``inputs``."""
    for source in inputs:
        if source is not None and str(source) != "-" and same_file(out, source):
            raise OutputError(f"{out}: the {what} is the input {source} (the same file); "
                              f"refusing to overwrite an input, choose another {what} path")


def check_outputs(outputs: Iterable[PathLike | None], inputs: Iterable[PathLike | None] = (),
                  force: bool = False) -> None:
    """A command's outputs before any work: none is an input or another output, none is a folder, and an
    existing regular file needs ``force``. ``None`` and ``-`` (stdout) entries are skipped."""
    inputs = [p for p in inputs if p is not None and str(p) != "-"]
    seen: list[PathLike] = []
    for out in outputs:
        if out is None or str(out) == "-":
            continue
        refuse_inputs(out, inputs)
        for other in seen:
            if same_file(out, other) or os.path.abspath(out) == os.path.abspath(other):
                raise OutputError(f"{out}: given as two outputs ({other} too); each output needs its own path")
        seen.append(out)
        st = _stat(out)
        if st is not None and stat.S_ISDIR(st.st_mode):
            raise OutputError(f"{out}: is a folder, not a file")
        if st is not None and stat.S_ISREG(st.st_mode) and not force:
            raise OutputError(f"{out}: exists; give --force to overwrite it")
        if st is None or stat.S_ISREG(st.st_mode):
            _probe_folder(Path(out))


def _probe_folder(target: Path) -> None:
    """Create and remove a file where ``target`` will be written, so that a read-only or unwritable folder
    is found before the work rather than after it."""
    folder = target.parent
    while not folder.exists() and folder != folder.parent:
        folder = folder.parent
    try:
        fd, tmp = tempfile.mkstemp(dir=folder, prefix=f".{target.name}.", suffix=".probe")
    except OSError as exc:
        raise OutputError(f"{target}: cannot write there: {os_error_text(exc)}") from exc
    os.close(fd)
    os.unlink(tmp)


class OutputLock:
    """An exclusive, non-blocking ``flock`` on ``.NAME.lock`` beside ``target``; ``OutputError`` when another
    process holds it."""

    def __init__(self, target: Path):
        self.path = target.with_name(f".{target.name}.lock")
        self._fd: int | None = None
        for _ in range(8):    # the lock file may be unlinked by its last holder between our open and flock
            fd = os.open(self.path, os.O_RDWR | os.O_CREAT | os.O_CLOEXEC, 0o644)
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except OSError as exc:
                os.close(fd)
                if exc.errno in (errno.EWOULDBLOCK, errno.EAGAIN):
                    raise OutputError(f"{target}: another process is writing it (lock {self.path} is held); "
                                      f"wait for it, or choose another output") from None
                raise
            held, now = os.fstat(fd), _stat(self.path)
            if now is not None and (now.st_dev, now.st_ino) == (held.st_dev, held.st_ino):
                self._fd = fd
                return
            os.close(fd)
        raise OutputError(f"{target}: could not take the lock {self.path}")

    def release(self) -> None:
        if self._fd is None:
            return
        try:
            os.unlink(self.path)      # before unlocking: a waiter then finds a fresh file (see __init__)
        except OSError:
            pass
        os.close(self._fd)
        self._fd = None


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


class AtomicFile:
    """An output file written beside its target and renamed into place by ``commit()``.

    ``stream`` is the open binary (or, with ``text``, text) file to write. ``commit()`` flushes, syncs and
    renames it onto the target; ``abort()`` removes it and leaves the target as it was. Errors are
    ``OutputError`` naming the target and the cause (``No space left on device``, ...), with the
    ``OSError`` kept as ``__cause__``.
    """

    def __init__(self, path: PathLike, *, inputs: Iterable[PathLike | None] = (), overwrite: bool = True,
                 text: bool = False):
        self.target = Path(path)
        self.tmp: Path | None = None
        self._lock: OutputLock | None = None
        self._done = False
        refuse_inputs(self.target, inputs)
        st = _stat(self.target)
        mode = "w" if text else "wb"
        try:
            if st is not None and stat.S_ISDIR(st.st_mode):
                raise OutputError(f"{self.target}: is a folder, not a file")
            if st is not None and not stat.S_ISREG(st.st_mode):
                # a device or a pipe cannot be replaced: write it in place
                self.stream = open(self.target, mode)   # closed by commit() or abort()
                return
            if st is not None and not overwrite:
                raise OutputError(f"{self.target}: exists; give --force to overwrite it")
            folder = self.target.parent
            if not folder.is_dir():
                folder.mkdir(parents=True, exist_ok=True)
            self._lock = OutputLock(self.target)
            fd, tmp = tempfile.mkstemp(dir=folder, prefix=f".{self.target.name}.", suffix=".partial")
            self.tmp = Path(tmp)
            self.stream = os.fdopen(fd, mode)
        except OSError as exc:
            self._release()
            raise OutputError(f"{self.target}: cannot create the output: {os_error_text(exc)}") from exc
        except BaseException:
            self._release()
            raise

    @property
    def in_place(self) -> bool:
        """Written straight to a device or pipe (no temporary file, no rename)."""
        return self.tmp is None

    def commit(self) -> None:
        """Finish: the complete file replaces the target. Raises ``OutputError``; then nothing is renamed."""
        if self._done:
            return
        self._done = True
        try:
            self.stream.flush()
            if self.tmp is not None:
                os.fsync(self.stream.fileno())
            self.stream.close()
            if self.tmp is not None:
                os.chmod(self.tmp, 0o666 & ~_umask())
                os.replace(self.tmp, self.target)
                self.tmp = None
                _sync_folder(self.target.parent)
        except (OSError, ValueError) as exc:
            self._discard()
            text = os_error_text(exc) if isinstance(exc, OSError) else str(exc)
            raise OutputError(f"{self.target}: could not write the output: {text}") from exc
        finally:
            self._release()

    def abort(self) -> None:
        """Give up: remove the temporary file; the target is left as it was. Never raises."""
        if self._done:
            return
        self._done = True
        self._discard()
        self._release()

    def _discard(self) -> None:
        try:
            self.stream.close()
        except Exception:  # closing a stream whose disk is full fails again: nothing more to do
            pass
        if self.tmp is not None:
            try:
                os.unlink(self.tmp)
            except OSError:
                pass
            self.tmp = None

    def _release(self) -> None:
        if self._lock is not None:
            self._lock.release()
            self._lock = None

    def __enter__(self) -> AtomicFile:
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        if exc_type is None:
            self.commit()
        else:
            self.abort()


def _sync_folder(folder: Path) -> None:
    """Make the rename durable (best effort: some file systems refuse to open a folder)."""
    try:
        fd = os.open(folder, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)


def write_bytes(path: PathLike, data: bytes | str, *, inputs: Iterable[PathLike | None] = (),
                overwrite: bool = True, what: str = "the output") -> None:
    """``data`` (bytes, or text) into ``path`` through an ``AtomicFile``; a failure names ``what``."""
    out = AtomicFile(path, inputs=inputs, overwrite=overwrite, text=isinstance(data, str))
    try:
        out.stream.write(data)
    except OSError as exc:
        out.abort()
        raise OutputError(f"{path}: could not write {what}: {os_error_text(exc)}") from exc
    except BaseException:
        out.abort()
        raise
    out.commit()
