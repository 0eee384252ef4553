"""How the command-line tools fail: a user error (a bad file, spec, condition or flag, a run that
does not match its output folder) prints one line and exits with status 2; ``--debug`` (any
position, every command; not in ``--help``, which is tyro's) shows the traceback instead. Anything
else is a bug and keeps its traceback. Ctrl-C prints one line saying what was kept and how to go
on, and exits with status 130."""

from __future__ import annotations

import sys
from collections.abc import Callable


#: Errors that mean "the input is wrong", not "the package is wrong".
USER_ERRORS = (ValueError, FileNotFoundError, FileExistsError, NotADirectoryError, IsADirectoryError, PermissionError)


def guarded(run: Callable[[list[str] | None], object], kept: str = "what was written so far is kept",
            resume: str = "run the same command again to go on") -> Callable[[list[str] | None], None]:
    """A console entry point around ``run(argv)`` (see the module docstring). Ctrl-C (or an
    interruption a stage reports as :class:`KeyboardInterrupt`) ends it with one line: the
    interruption's own message or ``kept``, then ``resume``, and status 130."""

    def main(argv: list[str] | None = None) -> None:
        argv = list(sys.argv[1:] if argv is None else argv)
        debug = "--debug" in argv
        argv = [a for a in argv if a != "--debug"]
        try:
            run(argv)  # console scripts exit with what main returns: nothing means status 0
        except SystemExit as e:  # tyro's --help: add the flag it does not know of
            if e.code in (0, None) and ("-h" in argv or "--help" in argv):
                print("  --debug  (any position) show the traceback of an error instead of one line")
            raise
        except KeyboardInterrupt as e:
            if debug:
                raise
            said = str(e) or kept
            print(f"\ninterrupted: {said}; {resume}", file=sys.stderr)
            raise SystemExit(130) from None
        except USER_ERRORS as e:
            if debug:
                raise
            msg = str(e)
            print(f"error: {msg.splitlines()[0] if msg else type(e).__name__} (--debug for the traceback)", file=sys.stderr)
            raise SystemExit(2) from None

    main.__doc__ = f"Console entry point of ``{run.__module__}``."
    return main
