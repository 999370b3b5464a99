"""Atomic file writes and output-path checks: nothing lost on a full disk or a killed writer.

Every file magopt writes goes through :func:`atomic_path` (for writers that need a
file name: netCDF, ``np.savez``, matplotlib) or :func:`atomic_open` (for writers
that take a file object: JSON, CSV). The data go to a temporary file in the
target's own folder (so the final :func:`os.replace` is a rename on one file
system), are flushed and ``fsync``-ed, and only then replace the target. If
anything fails -- a full disk, a file-size limit, an exception in the writer, a
Ctrl-C -- the temporary file is removed, the old target (if any) is left as it
was, and the error is one :class:`~magopt.errors.OutputFileError` line naming the
path and the cause (``KeyboardInterrupt`` is re-raised unchanged).

The new file gets the permissions a plain ``open(path, "w")`` would give it (the
old file's mode when it replaces one, otherwise ``0o666`` less the umask), never
the ``0o600`` of a bare temporary file.

:func:`check_output` validates an output path *before* any work starts: the
folder exists and is writable, the path is not a folder, and the suffix is one
the writer supports.

Examples
--------
>>> import json, tempfile, pathlib
>>> from magopt._atomic import atomic_open, atomic_path, check_output
>>> d = pathlib.Path(tempfile.mkdtemp())
>>> with atomic_open(d / "a.json", "w") as fh:
...     json.dump({"x": 1}, fh)
>>> (d / "a.json").read_text()
'{"x": 1}'
>>> with atomic_path(d / "b.txt") as tmp:
...     _ = tmp.write_text("hello")
>>> (d / "b.txt").read_text()
'hello'
>>> check_output("--json", d / "c.csv", suffixes=(".json",))
Traceback (most recent call last):
    ...
magopt.errors.InvalidInputError: --json must end in .json, got ...c.csv
"""

from __future__ import annotations

import contextlib
import os
import secrets
import shutil
import stat
from collections.abc import Collection, Iterator
from pathlib import Path
from typing import IO, Any

from magopt.errors import InvalidInputError, MagoptError, OutputFileError

__all__ = ["atomic_open", "atomic_path", "check_output", "write_bytes", "write_text"]


def _umask() -> int:
    try:
        with open("/proc/self/status", encoding="ascii") as fh:
            for line in fh:
                if line.startswith("Umask:"):
                    return int(line.split()[1], 8)
    except (OSError, ValueError, IndexError):
        pass
    old = os.umask(0o022)  # pragma: no cover - non-Linux fallback
    os.umask(old)  # pragma: no cover
    return old  # pragma: no cover


def _target(path: str | os.PathLike[str]) -> Path:
    p = Path(os.fspath(path)).expanduser()
    if p.is_symlink():  # write through a link: replace the file it points to, keep the link
        p = Path(os.path.realpath(p))
    return p


def _temp_name(target: Path) -> Path:
    # keep the suffix: writers (np.savez, matplotlib, xarray) pick the format from it
    suffix = "".join(target.suffixes[-1:])
    return target.with_name(f".{target.name}.{secrets.token_hex(4)}.tmp{suffix}")


def _cause(exc: BaseException) -> str:
    if isinstance(exc, OSError) and exc.strerror:
        return exc.strerror + (f" (errno {exc.errno})" if exc.errno else "")
    text = str(exc).strip().splitlines()
    return f"{type(exc).__name__}: {text[0]}" if text and text[0] else type(exc).__name__


def _diagnose(exc: BaseException, tmp: Path) -> str:
    """Why a writer that reported only its own error (e.g. "NetCDF: HDF error") failed: space or a size limit."""
    if isinstance(exc, OSError) and exc.errno is not None:
        return ""
    notes = []
    try:
        import resource

        soft = resource.getrlimit(resource.RLIMIT_FSIZE)[0]
        if soft != resource.RLIM_INFINITY:  # HDF5 fails before its buffered bytes reach the file: no size test
            notes.append(f"a file-size limit (ulimit -f) of {soft} bytes is set")
    except (ImportError, OSError, ValueError):  # pragma: no cover - not POSIX
        pass
    with contextlib.suppress(OSError):
        free = shutil.disk_usage(tmp.parent).free
        if free < (1 << 20):
            notes.append(f"the disk is full ({free} bytes free)")
    return f" ({'; '.join(notes)})" if notes else ""


def _fsync_file(path: Path) -> None:
    fd = os.open(path, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def _fsync_dir(folder: Path) -> None:
    with contextlib.suppress(OSError):  # not every file system allows it; the rename is done
        fd = os.open(folder, os.O_RDONLY)
        try:
            os.fsync(fd)
        finally:
            os.close(fd)


def _remove(path: Path) -> None:
    with contextlib.suppress(FileNotFoundError):
        if path.is_dir():
            shutil.rmtree(path, ignore_errors=True)
        else:
            path.unlink()


def _mode_for(target: Path) -> int:
    try:
        return stat.S_IMODE(target.stat().st_mode)
    except FileNotFoundError:
        return 0o666 & ~_umask()


@contextlib.contextmanager
def atomic_path(path: str | os.PathLike[str]) -> Iterator[Path]:
    """Yield a temporary path beside ``path``; on success it atomically replaces ``path``.

    Parameters
    ----------
    path
        The file to write. Its folder must exist.

    Yields
    ------
    pathlib.Path
        A fresh, not yet existing path in the same folder, ending in the same suffix.
        Write the whole file there (any writer that takes a file name).

    Raises
    ------
    OutputFileError
        The write, the flush or the rename failed (full disk, file-size limit,
        permissions, an exception of the writer); the message names ``path`` and the
        cause. The old file at ``path`` is untouched and no partial file is left.
    """
    target = _target(path)
    if target.is_dir():
        raise OutputFileError(f"cannot write {target}: it is a folder")
    if not target.parent.is_dir():
        raise OutputFileError(f"cannot write {target}: folder {target.parent} does not exist")
    tmp = _temp_name(target)
    try:
        yield tmp
        if not tmp.exists():
            raise OutputFileError(f"cannot write {target}: the writer produced no file")
        os.chmod(tmp, _mode_for(target))
        _fsync_file(tmp)
        os.replace(tmp, target)
    except KeyboardInterrupt:
        _remove(tmp)
        raise
    except MagoptError as exc:
        why = _diagnose(exc, tmp)
        _remove(tmp)
        if isinstance(exc, OutputFileError) or str(target) in str(exc):
            raise
        raise OutputFileError(f"cannot write {target}: {_cause(exc)}{why}") from exc
    except BaseException as exc:
        if not isinstance(exc, Exception):
            _remove(tmp)
            raise
        why = _diagnose(exc, tmp)
        _remove(tmp)
        raise OutputFileError(f"cannot write {target}: {_cause(exc)}{why}") from exc
    _fsync_dir(target.parent)


@contextlib.contextmanager
def atomic_open(path: str | os.PathLike[str], mode: str = "w", *, encoding: str | None = None,
                newline: str | None = None) -> Iterator[IO[Any]]:
    """Open a temporary file beside ``path`` for writing; on success it replaces ``path``.

    Parameters
    ----------
    path
        The file to write.
    mode
        ``"w"`` (text, default) or ``"wb"`` (binary).
    encoding, newline
        As for :func:`open` (text mode; ``encoding`` defaults to UTF-8).

    Yields
    ------
    file object
        Write everything to it; it is flushed, ``fsync``-ed and renamed over ``path``
        when the block ends without an exception.

    Raises
    ------
    OutputFileError
        As :func:`atomic_path`.
    """
    if mode not in ("w", "wb"):
        raise InvalidInputError(f"mode must be 'w' or 'wb', got {mode!r}")
    if mode == "w" and encoding is None:
        encoding = "utf-8"
    with atomic_path(path) as tmp:
        fh: IO[Any] = open(tmp, mode, encoding=encoding, newline=newline)
        try:
            yield fh
            fh.flush()
        finally:
            fh.close()


def write_text(path: str | os.PathLike[str], text: str, *, encoding: str = "utf-8") -> Path:
    """Write ``text`` to ``path`` atomically (see :func:`atomic_path`); return the path."""
    with atomic_open(path, "w", encoding=encoding) as fh:
        fh.write(text)
    return _target(path)


def write_bytes(path: str | os.PathLike[str], data: bytes) -> Path:
    """Write ``data`` to ``path`` atomically (see :func:`atomic_path`); return the path."""
    with atomic_open(path, "wb") as fh:
        fh.write(data)
    return _target(path)


def check_output(name: str, path: str | os.PathLike[str], *, suffixes: Collection[str] | None = None,
                 make_folder: bool = False) -> Path:
    """Check an output path before any work starts.

    Parameters
    ----------
    name
        What the path is called for the user (e.g. ``"--json"``).
    path
        The file to be written later.
    suffixes
        The suffixes the writer supports (lower case, with the dot), or ``None`` for any.
    make_folder
        The writer creates a missing folder: then the nearest existing ancestor must be a
        writable folder instead.

    Returns
    -------
    pathlib.Path
        The path, expanded.

    Raises
    ------
    InvalidInputError
        The suffix is not supported, the folder does not exist or is not writable, or
        the path is a folder.
    """
    p = Path(os.fspath(path)).expanduser()
    if suffixes is not None:
        allowed = tuple(s.lower() for s in suffixes)
        if p.suffix.lower() not in allowed:
            raise InvalidInputError(f"{name} must end in {' or '.join(allowed)}, got {p}")
    if p.is_dir():
        raise InvalidInputError(f"{name} {p} is a folder, not a file")
    folder = _target(p).parent if p.exists() else p.parent
    if make_folder:
        while not folder.exists() and folder != folder.parent:
            folder = folder.parent
    if not folder.is_dir():
        raise InvalidInputError(f"{name} {p}: folder {folder} does not exist")
    if not os.access(folder, os.W_OK | os.X_OK):
        raise InvalidInputError(f"{name} {p}: folder {folder} is not writable")
    if p.exists() and not os.access(p, os.W_OK) and not os.access(folder, os.W_OK):
        raise InvalidInputError(f"{name} {p} is not writable")
    return p
