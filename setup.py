"""Build hook of magopt: compile the hot numba kernels ahead of time (see ``magopt/_aot.py``).

Everything else about the package is in ``pyproject.toml``. ``build_ext`` runs
``magopt/_aot.py`` in a child interpreter that imports the kernel modules without the
package's ``__init__`` (so only NumPy and numba, the build requirements, are needed) and
writes the extension ``magopt/_kernels_aot`` into the build (into the source tree for an
editable install). If that fails, the install goes on without it and the kernels compile
on first use, as they would without this hook. ``MAGOPT_AOT_BUILD=0`` skips it;
``MAGOPT_AOT_CPU`` sets the target CPU (default ``host``).
"""

from __future__ import annotations

import os
import subprocess
import sys
import tempfile
from pathlib import Path

from setuptools import setup
from setuptools.command.build_ext import build_ext
from setuptools.dist import Distribution

ROOT = Path(__file__).resolve().parent


class _Distribution(Distribution):
    def has_ext_modules(self) -> bool:  # the wheel holds a compiled extension
        return True


class BuildKernels(build_ext):
    """``build_ext`` that also compiles magopt's ahead-of-time kernels."""

    def run(self) -> None:
        """Build any declared extensions, then the kernels (a failure only warns)."""
        super().run()
        self._outputs: list[str] = []
        if os.environ.get("MAGOPT_AOT_BUILD", "1").strip() == "0":
            print("magopt: MAGOPT_AOT_BUILD=0, the kernels will compile on first use")
            return
        in_tree = self.inplace or getattr(self, "editable_mode", False)
        out = ROOT / "magopt" if in_tree else Path(self.build_lib) / "magopt"
        out.mkdir(parents=True, exist_ok=True)
        cpu = os.environ.get("MAGOPT_AOT_CPU", "host")
        with tempfile.TemporaryDirectory(prefix="magopt-aot-") as cache:
            env = dict(os.environ, NUMBA_CACHE_DIR=cache, MAGOPT_AOT="0")  # never load an old build
            proc = subprocess.run([sys.executable, str(ROOT / "magopt" / "_aot.py"), "build", str(ROOT), str(out), cpu],
                                  env=env, capture_output=True, text=True, check=False)
        if proc.returncode != 0:
            tail = "\n".join(proc.stderr.strip().splitlines()[-15:])
            print(f"magopt: WARNING: the ahead-of-time kernels did not build; they will compile on first "
                  f"use instead.\n{tail}", file=sys.stderr)
            return
        built = proc.stdout.strip().splitlines()[-1]
        print(f"magopt: ahead-of-time kernels built: {built}")
        if not in_tree:
            self._outputs.append(built)

    def get_outputs(self) -> list[str]:
        """Return the built files, the kernels' extension among them (so the wheel holds it)."""
        return [*super().get_outputs(), *getattr(self, "_outputs", [])]


setup(distclass=_Distribution, cmdclass={"build_ext": BuildKernels})
