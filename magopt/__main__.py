"""``python -m magopt``: the same as the ``magopt`` command."""

import sys

from magopt.cli.app import main

__all__: list[str] = []

sys.exit(main())
