"""How the command-line tools fail: a user error (a bad file, spec, condition or flag, a run that
does not match its output folder) prints one line and exits with status 2; ``--debug`` (any
position) shows the traceback instead. Anything else is a bug and keeps its traceback."""

from __future__ import annotations

import sys
from collections.abc import Callable


#: Errors that mean "the input is wrong", not "the package is wrong".
USER_ERRORS = (ValueError, FileNotFoundError, FileExistsError, NotADirectoryError, IsADirectoryError, PermissionError)


def guarded(run: Callable[[list[str] | None], object]) -> Callable[[list[str] | None], None]:
    """A console entry point around ``run(argv)`` (see the module docstring)."""

    def main(argv: list[str] | None = None) -> None:
        argv = list(sys.argv[1:] if argv is None else argv)
        debug = "--debug" in argv
        argv = [a for a in argv if a != "--debug"]
        try:
            run(argv)  # console scripts exit with what main returns: nothing means status 0
        except USER_ERRORS as e:
            if debug:
                raise
            msg = str(e)
            print(f"error: {msg.splitlines()[0] if msg else type(e).__name__} (--debug for the traceback)", file=sys.stderr)
            raise SystemExit(2) from None

    main.__doc__ = f"Console entry point of ``{run.__module__}``."
    return main
