"""The NLP's functions compiled to native code once, kept in a disk cache (``IpoptOptions(jit=True)``).

CasADi generates the C code of the functions IPOPT calls (objective,
constraints, their derivatives, the Hessian of the Lagrangian), the same code
as ``Function.generate_dependencies`` but written into a temporary folder
(not the working folder); the system C compiler turns it into a
shared library named after a hash of the source, the flags, the compiler and
the CasADi version, in a user-writable cache folder; ``casadi.nlpsol(name,
"ipopt", library, options)`` loads it. A second planner with the same NLP
(same horizon, metric, weights, windows, backend; any map, any start) loads
the library in milliseconds instead of compiling again. The library is
written atomically (:mod:`magopt._atomic`), so planners in parallel processes
may share the folder.

The folder is :attr:`IpoptOptions.jit_cache` when given, else
``$MAGOPT_CACHE_DIR/nlp``, else ``$XDG_CACHE_HOME/magopt/nlp``, else
``~/.cache/magopt/nlp``. Deleting it is always safe.

Examples
--------
>>> import os
>>> default_cache_dir().name
'nlp'
"""

from __future__ import annotations

import hashlib
import os
import shutil
import subprocess
import tempfile
from pathlib import Path
from typing import TYPE_CHECKING, Any

from magopt._atomic import atomic_path
from magopt.errors import SolverError

if TYPE_CHECKING:
    import casadi

__all__ = ["compiled_library", "compiler", "default_cache_dir"]



def default_cache_dir() -> Path:
    """Return the default folder of compiled NLP libraries (see the module notes).

    Returns
    -------
    pathlib.Path
        ``$MAGOPT_CACHE_DIR/nlp``, ``$XDG_CACHE_HOME/magopt/nlp`` or ``~/.cache/magopt/nlp``.
    """
    root = os.environ.get("MAGOPT_CACHE_DIR")
    if root:
        return Path(root) / "nlp"
    xdg = os.environ.get("XDG_CACHE_HOME")
    base = Path(xdg) if xdg else Path.home() / ".cache"
    return base / "magopt" / "nlp"


def compiler() -> str | None:
    """Return the C compiler on ``PATH`` (``$CC``, else ``gcc``, else ``cc``), or ``None``.

    Returns
    -------
    str or None
        Path of the compiler.
    """
    for name in (os.environ.get("CC"), "gcc", "cc"):
        if name:
            found = shutil.which(name)
            if found:
                return found
    return None


def compiled_library(
    solver: casadi.Function, flags: tuple[str, ...], cache_dir: str | os.PathLike[str] | None = None
) -> tuple[Path, bool]:
    """Return the shared library of ``solver``'s NLP functions, compiling it unless the cache has it.

    Parameters
    ----------
    solver : casadi.Function
        An ``nlpsol`` solver (built without ``jit``).
    flags : tuple of str
        C compiler flags (e.g. ``("-O1",)``).
    cache_dir : str or path-like, optional
        Folder of the libraries; default :func:`default_cache_dir`.

    Returns
    -------
    pathlib.Path
        The library (``nlp_<hash>.so``).
    bool
        Whether it was compiled now (``False``: found in the cache).

    Raises
    ------
    SolverError
        If no C compiler is on ``PATH``, the cache folder cannot be made or
        the compile fails (the compiler's message is included).
    OutputFileError
        If the library cannot be written into the cache folder.
    """
    import casadi as ca

    cc = compiler()
    if cc is None:
        raise SolverError("IpoptOptions(jit=True) needs a C compiler on PATH ($CC, gcc or cc); none was found")
    folder = Path(cache_dir) if cache_dir is not None else default_cache_dir()
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise SolverError(f"cannot create the NLP compile cache folder {str(folder)!r}: {exc}") from exc
    with tempfile.TemporaryDirectory(prefix="magopt-nlp-") as tmp:
        src = Path(tmp) / "nlp.c"
        # what solver.generate_dependencies writes (the oracle and the functions IPOPT calls), byte for
        # byte, but into the temporary folder: generate_dependencies itself writes into the working folder
        gen = ca.CodeGenerator("nlp", {"with_header": False})
        gen.add(solver.oracle())
        for name in solver.get_function():
            gen.add(solver.get_function(name))
        gen.generate(tmp + os.sep)
        code = src.read_bytes()
        key = hashlib.sha256()
        version = str(getattr(ca, "__version__", ""))
        for part in (code, "\0".join(flags).encode(), os.path.basename(cc).encode(), version.encode()):
            key.update(part)
            key.update(b"\0")
        lib = folder / f"nlp_{key.hexdigest()[:20]}.so"
        if lib.exists():
            return lib, False
        built = Path(tmp) / "nlp.so"
        _compile(cc, src, built, flags)
        with atomic_path(lib) as out:  # parallel planners may share the folder: whole files only
            shutil.copyfile(built, out)
    return lib, True


def _compile(cc: str, src: Path, out: Path, flags: tuple[str, ...]) -> None:
    """Compile ``src`` into the shared library ``out``."""
    cmd: list[Any] = [cc, "-shared", "-fPIC", *flags, "-o", str(out), str(src), "-lm"]
    res = subprocess.run(cmd, capture_output=True, text=True, check=False)
    if res.returncode != 0:
        raise SolverError(f"compiling the NLP failed ({' '.join(map(str, cmd))}): {res.stderr.strip()[-2000:]}")
