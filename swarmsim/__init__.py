"""swarmsim: MuJoCo swarms searching for targets (Multi-scale collaborative searching through swarming)."""

import sys as _sys


def _reopen_closed_standard_streams() -> None:
    """A command started with stdin, stdout or stderr closed (``2>&-``) gets /dev/null there:
    Python leaves ``sys.stderr`` None then (the progress bar's ``isatty`` failed on it), and the
    next file opened would take the closed descriptor, so that a C library's or MuJoCo's
    message to fd 2 would land in an output file."""
    import os

    for fd in (0, 1, 2):
        try:
            os.fstat(fd)
        except OSError:
            null = os.open(os.devnull, os.O_RDWR)
            if null != fd:
                os.dup2(null, fd)
                os.close(null)
    if _sys.stdout is None:
        _sys.stdout = open(1, "w", closefd=False)  # noqa: SIM115 - the process's own stream
    if _sys.stderr is None:
        _sys.stderr = open(2, "w", closefd=False, errors="backslashreplace")  # noqa: SIM115


_reopen_closed_standard_streams()

#: The command lines whose Ctrl-C / SIGTERM handling (swarmsim.ui.signals) starts here.
_CLI_MODULES = ("swarmsim.run", "swarmsim.experiments")

_orig = getattr(_sys, "orig_argv", [])
_command = next((b for a, b in zip(_orig, _orig[1:]) if a == "-m" and b in _CLI_MODULES), None)
if _sys.argv[:1] == ["-m"] and _command is not None:
    # python -m swarmsim.run / .experiments, while Python imports this package for it: Ctrl-C or
    # SIGTERM during the slow imports below (numba) answer in one line, too.
    from swarmsim.ui import signals as _signals

    _signals.install()
    try:
        import controllers  # noqa: F401  (first: it keys numba's kernel cache to the kernels' sources)
    except (KeyboardInterrupt, ImportError) as _exc:
        if _signals.interrupted() is None:
            raise
        raise SystemExit(_signals.startup_interrupted(f"python -m {_command}", _exc)) from None
else:
    import controllers  # noqa: F401  (first: it keys numba's kernel cache to the kernels' sources)

__version__ = "0.8.1"
