"""Sphinx configuration of magopt's API reference (built in .ci/run with warnings as errors).

Build: ``python -m sphinx -W --keep-going -b html docs/api docs/api/_build`` (``pip install -e '.[docs]'``).
"""

project = "magopt"
author = "magopt developers"
extensions = ["sphinx.ext.autodoc", "sphinx.ext.napoleon", "sphinx.ext.viewcode"]
napoleon_google_docstring = False
napoleon_numpy_docstring = True
napoleon_use_rtype = False
napoleon_use_param = False  # "ndarray, shape (N, 2)" stays text (no cross-reference per word)
napoleon_use_ivar = True
autodoc_default_options = {"members": True, "show-inheritance": True}
autodoc_member_order = "bysource"
autodoc_typehints = "description"
autodoc_mock_imports: list[str] = []
exclude_patterns = ["_build"]
html_theme = "alabaster"
# re-exports (magopt.Run is magopt.sim.closed_loop.Run) are documented where they are defined
suppress_warnings = ["autodoc.import_object"]
