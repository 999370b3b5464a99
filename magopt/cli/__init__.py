"""The ``magopt`` command: argparse front ends that call the library. Nothing in the library imports it."""

from magopt.cli.app import main

__all__ = ["main"]
