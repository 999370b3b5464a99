"""Durable storage of sweep results: part files, atomic writes, output and compatibility checks.

While a sweep runs, finished records (:mod:`magopt.experiments.records`) are
written in chunks to ``<out>.parts/part-NNNNNN.nc``; every file is written
under a temporary name and renamed into place (``os.replace`` is atomic on
POSIX and Windows), so a part on disk is always complete. The final file is the
gridded Dataset with dims ``(map, planner, ratio, run, time)``, written the
same way; the parts are removed only after it is in place.

Used by :func:`magopt.experiments.runner.sweep`.
"""

from __future__ import annotations

import json
import os
import shutil
import socket
import tempfile
from collections.abc import Mapping
from pathlib import Path
from typing import TYPE_CHECKING, Any

from magopt._atomic import atomic_path
from magopt.errors import ExperimentError, OutputFileError

if TYPE_CHECKING:
    import xarray

__all__ = ["PartStore", "check_compatible", "check_output", "write_atomic"]


def _encoding(ds: xarray.Dataset) -> dict[str, dict[str, Any]]:
    enc: dict[str, dict[str, Any]] = {}
    for name, var in ds.variables.items():
        if var.dtype.kind in "fiu" and var.ndim >= 2:
            enc[str(name)] = {"zlib": True, "complevel": 1}
    return enc


def write_atomic(ds: xarray.Dataset, path: Path) -> None:
    """Write a Dataset to netCDF atomically (:func:`magopt._atomic.atomic_path`).

    Parameters
    ----------
    ds : xarray.Dataset
        What to write.
    path : Path
        Final file; it appears only once complete, with the permissions a plain
        ``open`` would give it.

    Raises
    ------
    ExperimentError
        The file could not be written (disk full, permissions); the old file at
        ``path`` (if any) is untouched and no partial file is left.
    """
    path = Path(path)
    try:
        with atomic_path(path) as tmp:
            ds.to_netcdf(tmp, engine="netcdf4", encoding=_encoding(ds))
    except OutputFileError as exc:
        raise ExperimentError(str(exc)) from exc


def check_output(out: Path, needed_bytes: int) -> None:
    """Check before a sweep that its output folder is writable and has room.

    Parameters
    ----------
    out : Path
        Final results file (its folder is created when missing).
    needed_bytes : int
        Estimated bytes the sweep will write (parts and final file).

    Raises
    ------
    ExperimentError
        The folder cannot be created or written, ``out`` is a folder, or the
        free space is below the estimate.
    """
    out = Path(out)
    if out.is_dir():
        raise ExperimentError(f"output {out} is a folder; give a file name such as {out / 'results.nc'}")
    folder = out.parent
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise ExperimentError(f"cannot create the output folder {folder}: {exc.strerror or exc}") from exc
    try:
        fd, probe = tempfile.mkstemp(prefix=".magopt-probe-", dir=folder)
        os.close(fd)
        os.unlink(probe)
    except OSError as exc:
        raise ExperimentError(f"the output folder {folder} is not writable: {exc.strerror or exc}") from exc
    free = shutil.disk_usage(folder).free
    if free < needed_bytes:
        raise ExperimentError(
            f"the sweep needs about {needed_bytes / 1e6:.1f} MB in {folder} but only {free / 1e6:.1f} MB "
            "are free; free some space or write elsewhere"
        )


class PartStore:
    """The ``<out>.parts/`` folder of an unfinished sweep.

    Parameters
    ----------
    out : Path
        Final results file; parts live in ``out`` + ``".parts"``.
    attrs : mapping
        Attributes written into every part; ``fingerprint`` and
        ``magopt_version`` must match for a part to be resumed.
    """

    def __init__(self, out: Path, attrs: Mapping[str, Any]) -> None:
        self.out = Path(out)
        self.folder = Path(str(self.out) + ".parts")
        self.attrs = dict(attrs)
        self._next = 0
        self._locked = False

    # ------------------------------------------------------------------ folder
    def part_files(self) -> list[Path]:
        """Complete part files present, in order.

        Returns
        -------
        list of Path
            ``part-*.nc`` files (temporary files are not listed).
        """
        if not self.folder.is_dir():
            return []
        return sorted(self.folder.glob("part-*.nc"))

    def open(self) -> None:
        """Create the folder, take its lock, and clear temporary files left by a killed sweep."""
        try:
            self.folder.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise ExperimentError(f"cannot create {self.folder}: {exc.strerror or exc}") from exc
        self._lock()
        for pattern in (".part-*.tmp", ".part-*.tmp.nc"):  # temporary files of a killed writer
            for tmp in self.folder.glob(pattern):
                tmp.unlink(missing_ok=True)
        files = self.part_files()
        self._next = 1 + max((int(f.stem.split("-")[1]) for f in files), default=-1)

    def _lock(self) -> None:
        lock = self.folder / "LOCK"
        me = f"{socket.gethostname()} {os.getpid()}"
        for _ in range(2):
            try:
                fd = os.open(lock, os.O_CREAT | os.O_EXCL | os.O_WRONLY)
            except FileExistsError:
                owner = lock.read_text().strip() if lock.exists() else ""
                host, _, pid = owner.partition(" ")
                alive = True
                if host == socket.gethostname() and pid.isdigit():
                    try:
                        os.kill(int(pid), 0)
                    except ProcessLookupError:
                        alive = False
                    except PermissionError:
                        alive = True
                if alive and owner != me:
                    raise ExperimentError(
                        f"another sweep ({owner or 'unknown process'}) is writing {self.folder}; wait for it, or "
                        f"delete {lock} if it is no longer running"
                    ) from None
                lock.unlink(missing_ok=True)
                continue
            with os.fdopen(fd, "w") as fh:
                fh.write(me)
            self._locked = True
            return
        raise ExperimentError(f"could not take the lock {lock}")

    def release(self) -> None:
        """Drop the lock (the folder and its parts stay)."""
        if self._locked:
            (self.folder / "LOCK").unlink(missing_ok=True)
            self._locked = False

    def release_if_empty(self) -> None:
        """Drop the lock and remove the folder if no part was written (nothing to resume)."""
        self.release()
        if self.folder.is_dir() and not self.part_files():
            for tmp in self.folder.glob(".part-*"):
                tmp.unlink(missing_ok=True)
            try:
                self.folder.rmdir()
            except OSError:
                pass  # something else is in it: leave it

    def remove(self) -> None:
        """Delete the folder and every part (after the final file is in place)."""
        self.release()
        shutil.rmtree(self.folder, ignore_errors=True)

    # ------------------------------------------------------------------ parts
    def load(self) -> list[xarray.Dataset]:
        """Read every part, checking it belongs to this sweep.

        Returns
        -------
        list of xarray.Dataset
            Record Datasets, loaded in memory.

        Raises
        ------
        ExperimentError
            A part is unreadable, or was written by a sweep with other shared
            settings or another magopt version.
        """
        import xarray as xr

        out = []
        for f in self.part_files():
            try:
                with xr.open_dataset(f, engine="netcdf4") as ds:
                    part = ds.load()
            except Exception as exc:
                raise ExperimentError(f"part file {f} is unreadable ({exc}); delete it and resume") from exc
            check_compatible(part.attrs, self.attrs, f)
            out.append(part)
        return out

    def write(self, records: xarray.Dataset) -> Path:
        """Write one chunk of records as the next part file (atomically).

        Parameters
        ----------
        records : xarray.Dataset
            Records to keep.

        Returns
        -------
        Path
            The part file.
        """
        path = self.folder / f"part-{self._next:06d}.nc"
        self._next += 1
        ds = records.assign_attrs(self.attrs)
        try:
            with atomic_path(path) as tmp:
                ds.to_netcdf(tmp, engine="netcdf4", encoding=_encoding(ds))
        except OutputFileError as exc:
            raise ExperimentError(f"could not write a part file: {exc}") from exc
        return path


def check_compatible(found: Mapping[str, Any], expected: Mapping[str, Any], source: Path) -> None:
    """Refuse results written by a different sweep configuration or magopt version.

    Parameters
    ----------
    found : mapping
        Attributes of the file on disk.
    expected : mapping
        Attributes of this sweep (``fingerprint``, ``magopt_version``, ``shared_config``,
        ``map_digests``).
    source : Path
        The file, for the message.

    Raises
    ------
    ExperimentError
        A mismatch, naming the differing settings.
    """
    if found.get("fingerprint") != expected.get("fingerprint"):
        diff = _config_diff(str(found.get("shared_config", "{}")), str(expected.get("shared_config", "{}")))
        raise ExperimentError(
            f"{source} was written by a sweep with other settings ({diff}); use the same settings to resume, "
            "or write to another file"
        )
    try:
        mine = json.loads(str(expected.get("map_digests", "{}")))
        theirs = json.loads(str(found.get("map_digests", "{}")))
    except json.JSONDecodeError:
        mine, theirs = {}, {}
    changed = sorted(k for k in set(mine) & set(theirs) if mine[k] != theirs[k])
    if changed:
        raise ExperimentError(
            f"{source} was made with other contents of the map file(s) {changed}; results of different maps are "
            "not mixed: write to another file"
        )
    if found.get("magopt_version") != expected.get("magopt_version"):
        raise ExperimentError(
            f"{source} was written by magopt {found.get('magopt_version')}, this is {expected.get('magopt_version')};"
            " results of different versions are not mixed: write to another file"
        )


def _config_diff(a: str, b: str) -> str:
    try:
        da, db = json.loads(a), json.loads(b)
    except json.JSONDecodeError:
        return "unreadable configuration"
    keys = sorted(k for k in set(da) | set(db) if da.get(k) != db.get(k))
    return ", ".join(f"{k}: {da.get(k)!r} on disk vs {db.get(k)!r} now" for k in keys) or "fingerprint differs"
