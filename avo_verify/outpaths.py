"""The output-path rule of every writing verb, and the lock file of a store's writer.

One rule (``docs/limits-and-safety.md``):

- an empty path is refused;
- ``--out`` must be a new path; an existing one is accepted only when it is a result of the
  same kind (it holds the ``marker`` file) and the command line says ``--resume`` (continue
  it) or ``--force`` (clear it first); a file where a folder is expected, or a folder where a
  file is expected, is refused;
- no verb writes over one of its own inputs (compared by :func:`os.path.samefile` and by
  resolved path, so a symlink or ``./x`` is caught);
- the place written to is checked writable (a probe file is created and removed) before any
  long work;
- files are written to a temporary name in the same folder and renamed
  (:func:`atomic_write_text`); the temporary file is removed when the write fails.

Every refusal is an :class:`~avo_verify.errors.InputError` naming the option, the path and
the reason (exit 2 on the command line).
"""

from __future__ import annotations

import contextlib
import os
import shutil
import socket
import tempfile
from collections.abc import Iterable, Iterator
from pathlib import Path
from typing import IO

from .errors import InputError

__all__ = [
    "LOCK_NAME",
    "OutputLocked",
    "WriterLock",
    "atomic_write_bytes",
    "atomic_write_text",
    "atomic_writer",
    "check_new_file",
    "check_out_dir",
    "check_writable",
]

LOCK_NAME = ".avo-verify.lock"
"""The lock file a store's writer holds in its folder (it names the holder)."""


class OutputLocked(InputError):
    """Another process holds the output folder's lock file."""


def _nonempty(path: str | os.PathLike[str] | None, option: str) -> Path:
    if path is None or str(path).strip() == "":
        raise InputError(option, "", "an empty path is refused (name a file or folder)")
    return Path(path)


def _same(a: Path, b: Path) -> bool:
    try:
        if a.exists() and b.exists() and os.path.samefile(a, b):
            return True
    except OSError:
        pass
    return a.resolve() == b.resolve()


def _refuse_inputs(path: Path, option: str, inputs: Iterable[str | os.PathLike[str]]) -> None:
    for inp in inputs:
        if inp is None or str(inp) == "":
            continue
        ip = Path(inp)
        if _same(path, ip):
            raise InputError(
                option, str(path), "is an input of this command: refusing to overwrite it"
            )
        inside = False
        with contextlib.suppress(OSError):  # an input inside the folder to clear
            inside = path.is_dir() and ip.resolve().is_relative_to(path.resolve())
        if inside:
            raise InputError(option, str(path), f"holds an input of this command ({inp})")


def check_writable(folder: Path, option: str) -> None:
    """Refuse a ``folder`` (that exists) where no file can be created: a probe file is
    created and removed, so permissions, read-only mounts and a full inode table are all
    seen before any long work."""
    try:
        fd, probe = tempfile.mkstemp(prefix=".avo-verify-probe-", dir=folder)
    except OSError as exc:
        raise InputError(option, str(folder), f"cannot write here ({exc.strerror})") from None
    os.close(fd)
    os.unlink(probe)


def _existing_parent(path: Path) -> Path:
    parent = path.absolute().parent
    while not parent.exists():
        parent = parent.parent
    return parent


def check_new_file(
    path: str | os.PathLike[str] | None,
    option: str,
    *,
    inputs: Iterable[str | os.PathLike[str]] = (),
    force: bool = False,
) -> Path:
    """Check that ``path`` may be written as a new file (the rule of the module docstring),
    and create the folders it goes in when they are missing.

    Parameters
    ----------
    path : path
        The file to write.
    option : str
        The option that named it (``"--out"``, ``"--json"``), used in errors.
    inputs : paths
        The command's inputs: ``path`` must be none of them.
    force : bool
        Accept an existing regular file (it is replaced when the write succeeds).

    Returns
    -------
    Path

    Raises
    ------
    InputError
        Empty path, a folder, an input, an existing file without ``force``, or a nearest
        existing folder that is not one or cannot be written (missing folders below it are
        created with the file, as ``--junit results/junit.xml`` in CI expects).
    """
    p = _nonempty(path, option)
    if p.is_dir():
        raise InputError(option, str(p), "is a folder; a file is expected here")
    _refuse_inputs(p, option, inputs)
    if p.exists() or p.is_symlink():
        if not force:
            raise InputError(option, str(p), "already exists (choose a new file, or --force)")
        if not p.is_file():
            raise InputError(option, str(p), "is not a regular file")
    base = _existing_parent(p)
    if not base.is_dir():
        raise InputError(option, str(p), f"{base} is not a folder")
    check_writable(base, option)
    p.absolute().parent.mkdir(parents=True, exist_ok=True)  # the folders the file goes in
    return p


def check_out_dir(
    path: str | os.PathLike[str] | None,
    option: str,
    *,
    marker: str,
    kind: str,
    inputs: Iterable[str | os.PathLike[str]] = (),
    resume: bool = False,
    force: bool = False,
) -> Path:
    """Check (and with ``force`` clear) an output folder (the rule of the module docstring).

    Parameters
    ----------
    path : path
        The folder to write.
    option : str
        The option that named it, used in errors.
    marker : str
        A file every result of this ``kind`` holds (``campaign.sqlite``, ``metrics.json``);
        ``""``: the folder must be new or empty (neither ``resume`` nor ``force`` applies).
    kind : str
        What the verb writes (``"campaign"``, ``"run"``), used in errors.
    inputs : paths
        The command's inputs: the folder must not be, nor hold, one of them.
    resume : bool
        Accept an existing result of this kind to continue it.
    force : bool
        Accept an existing result of this kind and remove it first.

    Returns
    -------
    Path

    Raises
    ------
    InputError
        Empty path, a file, a folder that is not empty and not a result of this kind (or
        is one, without ``resume`` or ``force``), an input, a folder that cannot be written.
    """
    p = _nonempty(path, option)
    _refuse_inputs(p, option, inputs)
    if p.exists() and not p.is_dir():
        raise InputError(option, str(p), "is a file; a folder is expected here")
    if p.is_dir() and any(c.name != LOCK_NAME for c in p.iterdir()):
        if not marker:
            raise InputError(option, str(p), "is not empty: choose a new or an empty folder")
        if not (p / marker).is_file():
            raise InputError(
                option, str(p), f"is not empty and holds no {kind} ({marker}): choose a new folder"
            )
        if force and not resume:
            check_writable(p, option)
            with WriterLock(p, kind):  # never clear a folder another process is writing
                _clear(p)
        elif not resume:
            raise InputError(
                option,
                str(p),
                f"already exists and holds a {kind}: choose a new folder, or --force to replace it"
                + (" (or --resume to continue it)" if kind in ("campaign", "study") else ""),
            )
    elif resume:
        raise InputError(option, str(p), f"--resume, but there is no {marker} to resume")
    check_writable(p if p.is_dir() else _existing_parent(p), option)
    return p


def _clear(folder: Path) -> None:
    """Remove everything inside ``folder`` (not the folder: its permissions stay)."""
    for child in folder.iterdir():
        if child.is_dir() and not child.is_symlink():
            shutil.rmtree(child)
        else:
            child.unlink()


def _atomic_write(path: str | os.PathLike[str], data: bytes) -> None:
    path = Path(path)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "wb") as fh:
            fh.write(data)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        raise


@contextlib.contextmanager
def atomic_writer(path: str | os.PathLike[str]) -> Iterator[IO[str]]:
    """A text file (UTF-8, newlines as written) that becomes ``path`` when the block ends
    without an error: written through a unique temporary file in the same folder, fsync'd and
    renamed; removed if anything fails. For files too large to build in memory first."""
    path = Path(path)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "w", encoding="utf-8", newline="") as fh:
            yield fh
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        raise


def atomic_write_bytes(path: str | os.PathLike[str], data: bytes) -> None:
    """Write ``data`` to ``path`` through a unique temporary file in the same folder,
    fsync'd and renamed over it; the temporary file is removed if anything fails (a full
    disk, an interrupt), so no ``.tmp`` is left behind."""
    _atomic_write(path, data)


def atomic_write_text(path: str | os.PathLike[str], text: str) -> None:
    """:func:`atomic_write_bytes` of ``text`` in UTF-8 (newlines as given)."""
    _atomic_write(path, text.encode("utf-8"))


class WriterLock:
    """Hold ``folder/.avo-verify.lock`` while writing a store there (:meth:`release`, or use
    it as a context manager).

    The lock is an exclusive ``fcntl.flock`` on the file (released by the kernel when the
    holder dies, so a ``kill -9`` never leaves a stale lock); the file names the holder
    (host and pid) for the error a second writer gets. The file itself stays (removing it
    would let two writers lock two different files).

    Raises
    ------
    OutputLocked
        Another live process holds the lock.
    """

    def __init__(self, folder: str | os.PathLike[str], what: str) -> None:
        import fcntl  # POSIX only; imported here so the module imports everywhere

        self.path = Path(folder) / LOCK_NAME
        self._fd: int | None = os.open(self.path, os.O_RDWR | os.O_CREAT, 0o644)
        try:
            fcntl.flock(self._fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            raw = os.pread(self._fd, 200, 0).decode("utf-8", "replace").strip()
            self.release()
            raise OutputLocked(
                str(folder),
                "",
                f"the {what} here is being written by {raw or 'another process'} "
                "(wait for it to finish, or stop it)",
            ) from None
        os.ftruncate(self._fd, 0)
        os.pwrite(self._fd, f"pid {os.getpid()} on {socket.gethostname()}\n".encode(), 0)

    def release(self) -> None:
        """Release the lock (idempotent)."""
        if self._fd is not None:
            os.close(self._fd)
            self._fd = None

    def __enter__(self) -> WriterLock:
        return self

    def __exit__(self, *exc: object) -> None:
        self.release()
