"""The exit statuses of the ``magopt`` command: 2 bad usage or input, 1 runtime failure, 130 interrupted."""

from __future__ import annotations

from magopt.errors import InvalidInputError, MapFileError

__all__ = ["exit_code"]


def exit_code(exc: BaseException) -> int:
    """Return the exit status the ``magopt`` command gives for an exception.

    ``2``: bad usage or input (:class:`~magopt.errors.InvalidInputError` and its
    subclasses, an unreadable input map file); ``1``: a runtime failure (a run or an
    output file that failed, any other error); ``130``: interrupted (Ctrl-C).

    Parameters
    ----------
    exc : BaseException
        What stopped the command.

    Returns
    -------
    int
        ``2``, ``1`` or ``130``.
    """
    if isinstance(exc, KeyboardInterrupt):
        return 130
    if isinstance(exc, (InvalidInputError, MapFileError)):
        return 2
    return 1
