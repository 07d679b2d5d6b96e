"""What every ``agri-spray`` command shares: exit statuses and the user-facing error."""

from __future__ import annotations

import argparse
from collections.abc import Iterable

__all__ = ["EXIT_BAD_INPUT", "EXIT_INTERRUPTED", "EXIT_NO_TOUR", "CliError", "given_flags"]

EXIT_BAD_INPUT = 2
EXIT_NO_TOUR = 1
EXIT_INTERRUPTED = 130


class CliError(Exception):
    """A user-facing error: printed on stderr, exit status attached."""

    def __init__(self, message: str, status: int = EXIT_BAD_INPUT) -> None:
        super().__init__(message)
        self.status = status


def given_flags(args: argparse.Namespace, extra: Iterable[tuple[str, object]] = ()) -> list[str]:
    """The bench options a single-process suite ignores that were given (to refuse by name).

    The fields suite's ``--motion``, ``--update-readme``, ``--executor ray`` and ``--workers``,
    then ``extra`` as ``(flag, given)`` pairs.
    """
    common = (
        ("--motion", args.motion),
        ("--update-readme", args.update_readme),
        ("--executor ray", args.executor == "ray"),
        ("--workers", args.workers > 1),
    )
    return [flag for flag, given in (*common, *extra) if given]
