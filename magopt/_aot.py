"""Ahead-of-time compiled kernels: the numba kernels of a default run, compiled at install time.

A first run used to spend most of its time compiling numba kernels (about 7 s of a 9 s
``magopt run``). The kernels a default closed loop calls from Python (the map evaluation,
the particle filter's move-and-weigh and resample steps, the DP searches, the EER
planner's grid-belief and quadrature kernels) are
therefore compiled once more, ahead of time, when the package is built: ``setup.py``'s
``build_ext`` calls :func:`build`, which compiles a thin wrapper around each with
:mod:`numba.pycc` into the extension module ``magopt._kernels_aot``.

Each such kernel states its argument types where it is defined, with :func:`export`. At
import, :func:`export` hands the compiled function to the kernel's own numba dispatcher
as its implementation for exactly those argument types, so callers keep calling the
dispatcher. A call with any other argument types compiles just in time, as before (and is
cached on disk). The extension is used only if

- it was built (a build failure leaves a working, just-in-time package and a warning),
- its manifest, the SHA-256 of every magopt source file imported to compile it, matches
  the files on disk (an edited kernel is never run from a stale binary), and
- the environment variable ``MAGOPT_AOT`` is not ``0``.

:func:`status` says which of these holds. Building is skipped with ``MAGOPT_AOT_BUILD=0``;
``MAGOPT_AOT_CPU`` names the target CPU (default ``host``: the machine that installs; use
``generic`` for a wheel that other machines will run).
"""

from __future__ import annotations

import functools
import hashlib
import importlib
import os
import sys
from collections.abc import Sequence
from pathlib import Path
from types import ModuleType
from typing import Any

import numba
import numpy as np
from numba.core import types as nbt

__all__ = ["array", "build", "check_manifest", "export", "source_digest", "status"]

#: The extension module :func:`build` writes (inside the ``magopt`` package).
EXTENSION = "_kernels_aot"

#: The modules whose kernels :func:`export` registers; :func:`build` imports them.
KERNEL_MODULES = (
    "magopt.maps._bicubic",
    "magopt.estimation._particle_kernels",
    "magopt.estimation.resample",
    "magopt.guidance.planners.dp.fast",
    "magopt.guidance.planners.eer._grid",
    "magopt.guidance.planners.eer._model",
    "magopt.guidance.planners.eer._kernels",
    "magopt.guidance.planners.eer.quadrature",
    "magopt.guidance.planners.eer._paths",
)

_MANIFEST_VERSION = "magopt-aot-1"
_PACKAGE_DIR = Path(__file__).resolve().parent

#: Registry filled at import by :func:`export`: name -> (dispatcher, argument types).
_EXPORTS: dict[str, tuple[Any, tuple[nbt.Type, ...], tuple[Any, tuple[Any, ...]] | None]] = {}


def array(dtype: str, ndim: int, readonly: bool = False) -> nbt.Array:
    """Return the numba type of a C-contiguous array, for :func:`export` signatures.

    Parameters
    ----------
    dtype : str
        A NumPy dtype name (``"float64"``, ``"int64"``, ``"bool"``).
    ndim : int
        Number of dimensions.
    readonly : bool
        Whether the array is read-only (the frozen arrays of a map's tables are).

    Returns
    -------
    numba.core.types.Array
        The type numba gives such an array.

    Examples
    --------
    >>> array("float64", 2)
    Array(float64, 2, 'C', False, aligned=True)
    """
    return nbt.Array(numba.from_dtype(np.dtype(dtype)), ndim, "C", readonly=readonly)


def export(
    dispatcher: Any, name: str, argtypes: Sequence[nbt.Type], via: tuple[Any, tuple[Any, ...]] | None = None,
) -> None:
    """Register a numba kernel for ahead-of-time compilation, and use the compiled one if present.

    Parameters
    ----------
    dispatcher : numba.core.registry.CPUDispatcher
        The ``@numba.njit`` kernel, called from Python.
    name : str
        Its symbol in the extension module (a C identifier, unique in the package).
    argtypes : sequence of numba types
        The exact argument types of the calls to compile for (see :func:`array`).
    via : (kernel, constants) or None
        When ``dispatcher(*args)`` is by definition ``kernel(*args, *constants)``, compile that
        call instead: kernels that share one body then share its compiled code in the
        extension (one copy instead of one per kernel, which keeps the build short).

    Raises
    ------
    ValueError
        If ``name`` is not an identifier or is registered twice.
    """
    if not name.isidentifier():
        raise ValueError(f"AOT kernel name {name!r} is not an identifier")
    known = _EXPORTS.get(name)
    if known is not None and _qualname(known[0]) != _qualname(dispatcher):  # a module reload registers again
        raise ValueError(f"AOT kernel name {name!r} is registered twice")
    sig = tuple(argtypes)
    _EXPORTS[name] = (dispatcher, sig, via)
    ext, _ = _extension()
    fn = getattr(ext, name, None) if ext is not None else None
    insert = getattr(dispatcher, "_insert", None)  # numba's own hook for loading compiled overloads
    if fn is not None and insert is not None:
        # the dispatcher's C fast path: exactly these argument types -> this entry point
        insert([t._code for t in sig], fn, False)  # type: ignore[attr-defined]


def _qualname(fn: Any) -> str:
    py = getattr(fn, "py_func", fn)
    return f"{getattr(py, '__module__', '')}.{getattr(py, '__qualname__', repr(py))}"


def status() -> str:
    """Whether the ahead-of-time kernels are in use, and if not why.

    Returns
    -------
    str
        ``"loaded: N kernels"`` (the kernels in the extension), or the reason they are not
        used (not built, stale, disabled by ``MAGOPT_AOT=0``).
    """
    ext, reason = _extension()
    if ext is None:
        return reason
    names = [n for n in dir(ext) if not n.startswith("_") and n != "manifest"]
    return f"loaded: {len(names)} kernels"


@functools.cache
def _extension() -> tuple[ModuleType | None, str]:
    # the extension module if it may be used, else None and why (looked up once per process)
    if os.environ.get("MAGOPT_AOT", "1").strip() == "0":
        return None, "disabled (MAGOPT_AOT=0)"
    try:
        ext = importlib.import_module(f"magopt.{EXTENSION}")
    except ImportError:
        return None, "not built (kernels compile on first use)"
    reason = check_manifest(ext.manifest(), _PACKAGE_DIR)
    if reason:
        return None, reason
    return ext, ""


def source_digest(root: Path, relpaths: Sequence[str]) -> str:
    """SHA-256 over source files (their relative paths and bytes), in the given order.

    Parameters
    ----------
    root : pathlib.Path
        The directory the paths are relative to (the ``magopt`` package).
    relpaths : sequence of str
        ``/``-separated relative paths.

    Returns
    -------
    str
        The hex digest.

    Raises
    ------
    FileNotFoundError
        If a file is missing.
    """
    h = hashlib.sha256()
    for rel in relpaths:
        h.update(rel.encode() + b"\0")
        h.update((root / rel).read_bytes() + b"\0")
    return h.hexdigest()


def check_manifest(manifest: str, root: Path) -> str:
    """Why an extension's manifest does not match the sources under ``root`` ("" if it does).

    Parameters
    ----------
    manifest : str
        What the extension's ``manifest()`` returns: a version line, the digest, the target
        CPU (``cpu NAME``), then one relative source path per line.
    root : pathlib.Path
        The ``magopt`` package directory.

    Returns
    -------
    str
        An empty string if the digest of those files matches, else the reason.
    """
    lines = manifest.splitlines()
    if len(lines) < 4 or lines[0] != _MANIFEST_VERSION or not lines[2].startswith("cpu "):
        return "stale (built by another magopt version; reinstall to rebuild)"
    try:
        digest = source_digest(root, lines[3:])
    except OSError:
        return "stale (a source file it was built from is gone; reinstall to rebuild)"
    if digest != lines[1]:
        return "stale (its sources changed since it was built; reinstall to rebuild)"
    return ""


def _wrapper(kernel: Any, nargs: int, constants: tuple[Any, ...] = ()) -> Any:
    # def _w(a0, ..., an): return kernel(a0, ..., an, *constants) -- the kernel keeps its own
    # options (fastmath, inlining) because numba compiles the callee through its dispatcher
    args = ", ".join(f"a{i}" for i in range(nargs))
    call = ", ".join([*(f"a{i}" for i in range(nargs)), *map(repr, constants)])
    ns: dict[str, Any] = {"_kernel": kernel}
    exec(f"def _w({args}):\n    return _kernel({call})\n", ns)  # generated wrapper, no user input
    return ns["_w"]


def build(output_dir: Path, cpu: str = "host") -> Path:
    """Compile every registered kernel into the extension module (used by ``setup.py``).

    Imports :data:`KERNEL_MODULES` (which register their kernels), compiles one wrapper per
    kernel and a ``manifest()`` function with :mod:`numba.pycc`, and writes the extension
    into ``output_dir``. Only NumPy and numba are needed: the caller may import the kernel
    modules without running the package's ``__init__``.

    Parameters
    ----------
    output_dir : pathlib.Path
        Where to write the extension (the ``magopt`` package directory of the build).
    cpu : str
        The LLVM target CPU; ``"host"`` is the building machine's.

    Returns
    -------
    pathlib.Path
        The written extension file.
    """
    import llvmlite.binding as llvm
    from numba.pycc import CC

    for mod in KERNEL_MODULES:
        importlib.import_module(mod)
    cc = CC(EXTENSION, source_module=__name__)
    cc.output_dir = str(output_dir)
    cc.target_cpu = target = llvm.get_host_cpu_name() if cpu == "host" else cpu
    for name, (dispatcher, sig, via) in sorted(_EXPORTS.items()):
        kernel, constants = via if via is not None else (dispatcher, ())
        cc.export(name, sig)(_wrapper(kernel, len(sig), constants))
    # every magopt source the compiled code came from (the import closure of the kernel modules)
    paths = [Path(str(getattr(m, "__file__", ""))).resolve() for n, m in list(sys.modules.items())
             if n == "magopt" or n.startswith("magopt.")]
    files = sorted(p.relative_to(_PACKAGE_DIR).as_posix() for p in paths
                   if p.suffix == ".py" and p.is_relative_to(_PACKAGE_DIR))
    text = "\n".join([_MANIFEST_VERSION, source_digest(_PACKAGE_DIR, files), f"cpu {target}", *files])
    ns: dict[str, Any] = {}
    exec(f"def manifest():\n    return {text!r}\n", ns)  # generated constant function
    cc.export("manifest", "unicode_type()")(ns["manifest"])
    (output_dir / cc.output_file).unlink(missing_ok=True)  # a new file, never one a process has mapped
    cc.compile()
    return output_dir / cc.output_file


def _current_build(out: Path, cpu: str) -> Path | None:
    # an extension already in out that matches the sources and the CPU (a reinstall of an
    # unchanged tree then skips the build), else None
    import importlib.util

    import llvmlite.binding as llvm

    target = llvm.get_host_cpu_name() if cpu == "host" else cpu
    for path in sorted(out.glob(f"{EXTENSION}.*")):
        spec = importlib.util.spec_from_file_location(f"magopt.{EXTENSION}", path)
        if spec is None or spec.loader is None:
            continue
        try:
            ext = importlib.util.module_from_spec(spec)
            spec.loader.exec_module(ext)
            manifest = ext.manifest()
        except (ImportError, AttributeError):
            continue
        lines = manifest.splitlines()
        if not check_manifest(manifest, _PACKAGE_DIR) and lines[2] == f"cpu {target}":
            return path
    return None


def _stub_packages(root: Path) -> None:
    # every magopt package as an empty module with the right __path__: importing a kernel
    # module then runs that module only, not the package __init__ files and their imports
    for init in sorted((root / "magopt").rglob("__init__.py")):
        name = ".".join(init.parent.relative_to(root).parts)
        mod = ModuleType(name)
        mod.__path__ = [str(init.parent)]
        sys.modules[name] = mod


def _main(argv: list[str]) -> int:
    # python magopt/_aot.py build ROOT OUT_DIR CPU | list ROOT  (setup.py and the tests run it)
    sys.path[:] = [p for p in sys.path if Path(p or ".").resolve() != _PACKAGE_DIR]
    cmd, root = argv[0], Path(argv[1])
    _stub_packages(root)
    real = importlib.import_module("magopt._aot")  # the registry the kernel modules fill
    if cmd == "list":
        for mod in real.KERNEL_MODULES:
            importlib.import_module(mod)
        print("\n".join(sorted(real._EXPORTS)))
    else:
        out, cpu = Path(argv[2]), argv[3]
        current = real._current_build(out, cpu)
        print(current if current is not None else real.build(out, cpu))
    return 0


if __name__ == "__main__":
    raise SystemExit(_main(sys.argv[1:]))
