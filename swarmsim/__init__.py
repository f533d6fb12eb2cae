"""swarmsim: MuJoCo swarms searching for targets (Multi-scale collaborative searching through swarming)."""

import sys as _sys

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

__version__ = "0.8.0"
