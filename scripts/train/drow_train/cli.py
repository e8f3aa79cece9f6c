"""Shared command-line plumbing: one-line errors, no tracebacks for bad input."""

from __future__ import annotations

import sys
from typing import Callable

from . import DrowTrainError


def run(program: str, main: Callable[[], None]) -> None:
    """Runs `main`; a `DrowTrainError` prints `program: error: ...` and exits with status 2."""
    try:
        main()
    except DrowTrainError as err:
        print(f"{program}: error: {err}", file=sys.stderr)
        sys.exit(2)
    except KeyboardInterrupt:
        print(f"{program}: interrupted", file=sys.stderr)
        sys.exit(130)
