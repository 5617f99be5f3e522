"""One root exception so callers (and the CLI) can catch everything theta-sim raises on purpose."""


class ThetaSimError(Exception):
    """Base of every error theta-sim raises deliberately; the CLI prints its message as one line."""


class CommandError(ThetaSimError, ValueError):
    """A joint or servo command that cannot be executed (wrong length, NaN, unknown name, out of range)."""


class GestureFileError(ThetaSimError, ValueError):
    """A malformed gesture CSV; the message names the file, row and column."""


class CalibrationError(ThetaSimError, ValueError):
    """A calibration file or entry that is missing, malformed or physically impossible."""


class BackendError(ThetaSimError):
    """An unknown backend name, or a backend used before connect()."""


class RenderError(ThetaSimError):
    """Off-screen rendering is unavailable (no GL backend) or was asked for something impossible."""


def exit_status(run, *args, prog: str = "error") -> int:
    """Run ``run(*args)`` for a script's ``main``: 0, or 2 after printing a deliberate error as one line (never a
    traceback) on stderr."""
    import sys

    try:
        run(*args)
    except ThetaSimError as error:
        print(f"{prog}: {error}", file=sys.stderr)
        return 2
    return 0
