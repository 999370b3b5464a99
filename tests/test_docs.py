"""Every public module has ``__all__``; every public callable documents its parameters (numpydoc)."""

import enum
import importlib
import inspect
import pkgutil
import re

import pytest

import magopt

MODULES = sorted(
    name
    for _, name, _ in pkgutil.walk_packages(magopt.__path__, prefix="magopt.")
    if not name.split(".")[-1].startswith("_")
)


def _documented_params(doc: str) -> set[str]:
    """Names listed in the numpydoc 'Parameters' section."""
    lines = inspect.cleandoc(doc).splitlines()
    names: set[str] = set()
    in_params = False
    for i, line in enumerate(lines):
        underlined = i + 1 < len(lines) and set(lines[i + 1].strip()) == {"-"}
        if line.strip() in ("Parameters", "Other Parameters") and underlined:
            in_params = True
            continue
        if in_params and i + 1 < len(lines) and lines[i + 1].strip() and set(lines[i + 1].strip()) == {"-"}:
            in_params = line.strip() in ("Parameters", "Other Parameters")
            continue
        if in_params and line and not line.startswith(" "):
            head = line.split(":")[0]
            for n in head.split(","):
                names.add(n.strip().lstrip("*"))
    return names


def _public_callables():
    for modname in MODULES:
        mod = importlib.import_module(modname)
        for name in getattr(mod, "__all__", []):
            obj = getattr(mod, name)
            if inspect.isfunction(obj) and obj.__module__ == modname:
                yield f"{modname}.{name}", obj
            elif inspect.isclass(obj) and obj.__module__ == modname:
                yield f"{modname}.{name}", obj
                for attr, member in vars(obj).items():
                    if attr.startswith("_") or not inspect.isfunction(member):
                        continue
                    yield f"{modname}.{name}.{attr}", member
                for attr, member in vars(obj).items():
                    if isinstance(member, classmethod) and not attr.startswith("_"):
                        yield f"{modname}.{name}.{attr}", member.__func__


@pytest.mark.parametrize("modname", MODULES)
def test_module_has_all_and_docstring(modname):
    mod = importlib.import_module(modname)
    assert mod.__doc__ and mod.__doc__.strip(), f"{modname} has no module docstring"
    assert hasattr(mod, "__all__"), f"{modname} has no __all__"
    for name in mod.__all__:
        assert hasattr(mod, name), f"{modname}.__all__ names {name!r}, which does not exist"


def test_every_public_callable_documents_its_parameters():
    problems = []
    for qual, obj in _public_callables():
        doc = inspect.getdoc(obj)
        if not doc:
            problems.append(f"{qual}: no docstring")
            continue
        if inspect.isclass(obj):
            if issubclass(obj, enum.Enum) or getattr(obj, "_is_protocol", False) or issubclass(obj, BaseException):
                continue
            func = obj.__init__
            if func is object.__init__ or not inspect.isfunction(func):
                continue
            if "Parameters" not in doc and not func.__doc__:
                # dataclass / plain class: parameters documented on the class itself
                pass
        else:
            func = obj
        try:
            sig = inspect.signature(func)
        except (TypeError, ValueError):
            continue
        params = [
            p.name for p in sig.parameters.values()
            if p.name not in ("self", "cls") and p.kind not in (p.VAR_POSITIONAL,)
        ]
        if not params:
            continue
        documented = _documented_params(doc)
        for p in sig.parameters.values():
            if p.name in ("self", "cls") or p.kind is p.VAR_POSITIONAL:
                continue
            if p.kind is p.VAR_KEYWORD:
                if not ({p.name, f"**{p.name}"} & documented) and not re.search(rf"\*\*{p.name}", doc):
                    problems.append(f"{qual}: **{p.name} not documented")
                continue
            if p.name not in documented:
                problems.append(f"{qual}: parameter {p.name!r} not documented")
    assert not problems, "undocumented parameters:\n" + "\n".join(problems)


# ------------------------------------------------------------------ README code runs verbatim
def _readme_blocks(lang):
    from pathlib import Path

    text = (Path(__file__).resolve().parents[1] / "README.md").read_text()
    return [m.group(1) for m in re.finditer(rf"^```{lang}\n(.*?)^```", text, flags=re.S | re.M)]


def test_readme_first_block_is_the_two_setup_commands():
    from pathlib import Path

    text = (Path(__file__).resolve().parents[1] / "README.md").read_text()
    first = re.search(r"^```(\w*)\n(.*?)^```", text, flags=re.S | re.M)
    lines = [ln for ln in first.group(2).splitlines() if ln.strip()]
    assert first.group(1) == "bash" and len(lines) == 2
    assert "magopt demo" in lines[0] and "pytest" in lines[1]


@pytest.mark.parametrize("index", range(len(_readme_blocks("python"))))
def test_readme_python_block_runs_on_its_own(index, tmp_path):
    """Each ```python block of the README, verbatim, in a fresh interpreter (cwd with the shipped data)."""
    import os
    import shutil
    import subprocess
    import sys
    from pathlib import Path

    root = Path(__file__).resolve().parents[1]
    shutil.copytree(root / "examples" / "data", tmp_path / "examples" / "data")
    code = _readme_blocks("python")[index]
    env = dict(os.environ, MPLBACKEND="Agg")
    proc = subprocess.run([sys.executable, "-c", code], cwd=tmp_path, env=env, capture_output=True, text=True,
                          timeout=300, check=False)
    assert proc.returncode == 0, f"README python block {index} failed:\n{code}\n--- stderr:\n{proc.stderr[-3000:]}"
