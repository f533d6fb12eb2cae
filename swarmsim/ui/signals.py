"""Ctrl-C and SIGTERM as exceptions, so the command lines clean up and answer in one line.

Exit statuses (both CLIs): 130 after Ctrl-C (SIGINT), 143 after SIGTERM, as a shell reports a
process killed by those signals. This module imports nothing heavy, so the entry points
install it before they import MuJoCo or numba: a signal during start-up is handled too.
"""

from __future__ import annotations

import atexit
import os
import signal
import sys
import threading
from contextlib import contextmanager

INTERRUPTED = 130
TERMINATED = 143


class Terminated(KeyboardInterrupt):
    """SIGTERM, raised in the main thread like Ctrl-C's KeyboardInterrupt."""


_state = {"raised": None, "acknowledged": False}
#: Seconds after which a signal whose exception nobody has acknowledged is raised again.
REDELIVER_AFTER = 1.0


def _handler(signum, frame):
    # Once our code has caught the exception (acknowledge()), further signals are ignored: a
    # second Ctrl-C would otherwise interrupt the clean-up (removing partial files, stopping
    # workers) that the first one started.
    if _state["acknowledged"]:
        return
    _state["raised"] = signum
    # An exception raised where Python calls back from C can be swallowed there (ctypes prints
    # "Exception ignored on calling ctypes callback function", e.g. inside numba's compiler),
    # and the program would run on: until it is acknowledged, the signal is sent again.
    timer = threading.Timer(REDELIVER_AFTER, _redeliver, args=(signum,))
    timer.daemon = True
    timer.start()
    raise Terminated() if signum == signal.SIGTERM else KeyboardInterrupt()


def _redeliver(signum: int) -> None:
    if not _state["acknowledged"] and signal.getsignal(signum) is _handler:
        os.kill(os.getpid(), signum)


def acknowledge() -> None:
    """The interruption's exception has reached code that handles it: stop re-sending it, and
    ignore further signals while that code cleans up."""
    if _state["raised"] is not None:
        _state["acknowledged"] = True


def interrupted() -> int | None:
    """The signal (SIGINT or SIGTERM) that has been raised as an exception, if any."""
    return _state["raised"]


def _unraisable(info) -> None:
    """sys.unraisablehook: once interrupted, what a finalizer or C callback cannot raise is not
    reported (our own interruption swallowed in a callback is sent again, see _handler; other
    errors there are its collateral, e.g. a library object torn down half-built); before that,
    everything goes to the previous hook."""
    if _state["raised"] is not None:
        return
    _previous_unraisable(info)


_previous_unraisable = sys.unraisablehook


def install() -> None:
    """SIGINT and SIGTERM raise KeyboardInterrupt / :class:`Terminated` (main thread only)."""
    global _previous_unraisable
    if sys.unraisablehook is not _unraisable:
        _previous_unraisable = sys.unraisablehook
        sys.unraisablehook = _unraisable
    _state["raised"], _state["acknowledged"] = None, False
    for sig in (signal.SIGINT, signal.SIGTERM):
        if signal.getsignal(sig) is not signal.SIG_IGN:  # nohup & co. stay ignored
            signal.signal(sig, _handler)


@contextmanager
def handled():
    """SIGINT/SIGTERM raise while the block runs; the previous handlers are restored after it."""
    try:
        previous = {sig: signal.getsignal(sig) for sig in (signal.SIGINT, signal.SIGTERM)}
        install()
    except ValueError:  # not the main thread: leave the signals alone
        yield
        return
    try:
        yield
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)


def exit_status(exc: BaseException) -> int:
    """130 for Ctrl-C, 143 for SIGTERM (the exception, or the signal it was raised for);
    acknowledges the interruption."""
    acknowledge()
    if isinstance(exc, Terminated) or _state["raised"] == signal.SIGTERM:
        return TERMINATED
    return INTERRUPTED


def describe(status: int) -> str:
    """How the one-line messages name an interruption: by its signal."""
    return "terminated (SIGTERM)" if status == TERMINATED else "interrupted (Ctrl-C)"


def _ignore_signals() -> None:
    for sig in (signal.SIGINT, signal.SIGTERM):
        try:
            signal.signal(sig, signal.SIG_IGN)
        except ValueError:
            pass


def startup_interrupted(prog: str, exc: BaseException) -> int:
    """The one line and exit status of a signal that came while the program was starting."""
    sys.stderr.write(f"{prog}: {describe(exit_status(exc))} while starting; nothing was written\n")
    return exit_status(exc)


def _flush() -> None:
    for stream in (sys.stdout, sys.stderr):
        try:
            stream.flush()
        except (OSError, ValueError):
            pass


#: Exit status when stdout's reader has gone: 128 + SIGPIPE, what a tool killed by it returns.
EXIT_BROKEN_PIPE = 128 + 13


class StdoutError(OSError):
    """A write to standard output failed (a full disk, /dev/full); BrokenPipeError stays itself."""


class _TaggedStdout:
    """``sys.stdout`` whose failed writes raise :class:`StdoutError`, so that the entry point tells
    them from any other OSError of the command."""

    def __init__(self, stream):
        self._stream = stream
        self.failure: StdoutError | None = None  # kept: argparse swallows the OSError of its --help

    def _guard(self, call, *args):
        try:
            return call(*args)
        except BrokenPipeError:
            raise
        except OSError as exc:
            self.failure = StdoutError(exc.errno, exc.strerror)
            raise self.failure from None

    def write(self, text):
        return self._guard(self._stream.write, text)

    def flush(self):
        return self._guard(self._stream.flush)

    def __getattr__(self, name):
        return getattr(self._stream, name)


def _stdout_written() -> None:
    """Flush stdout now, while a failure can still be reported (at exit it would be lost)."""
    sys.stdout.flush()
    failure = getattr(sys.stdout, "failure", None)
    if failure is not None:
        raise failure


def _quiet_stdout() -> None:
    """Point stdout at /dev/null, so that flushing what is left of it at exit raises nothing."""
    try:
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
        os.close(devnull)
    except (OSError, ValueError):
        pass


def _leave(code: int) -> None:
    """Exit with ``code`` after an interruption that was handled. A KeyboardInterrupt raised
    inside code that an extension ran through PyRun_String (a library import cut short, at
    start-up or later) leaves CPython's "unhandled Ctrl-C" flag set even though it was handled
    here, and the interpreter would then kill itself with SIGINT at exit (status -2 instead of
    130). Run the exit handlers and leave with our status instead."""
    _flush()
    atexit._run_exitfuncs()
    os._exit(code)


def entry(prog: str, load_main) -> int:
    """Run ``load_main()()`` (an entry point whose import is heavy) with the signals handled:
    an interruption during the import is one line and 130 / 143 as well. Once ``main`` has
    returned its status, a signal during the interpreter's shutdown ends the process with that
    status at once (the work is done and its outputs are complete) instead of a traceback."""
    install()
    if sys.stdout is not None and not isinstance(sys.stdout, _TaggedStdout):
        sys.stdout = _TaggedStdout(sys.stdout)
    # Exit handlers run last-registered first, so this one runs after those registered later
    # (the libraries'): from then on a signal is ignored instead of killing the interpreter in
    # its finalization, which resets Python-level handlers to the default action.
    atexit.register(_ignore_signals)
    try:
        main = load_main()
    except KeyboardInterrupt as exc:
        _leave(startup_interrupted(prog, exc))
    except ImportError:
        if interrupted() is None:
            raise
        # pybind11 modules (MuJoCo's) turn a KeyboardInterrupt during their set-up into
        # "ImportError: initialization failed".
        _leave(startup_interrupted(prog, KeyboardInterrupt()))
    try:
        try:
            status = main()
        except SystemExit:  # --help, or a one-line refusal: its output must reach stdout too
            _stdout_written()
            raise
        _stdout_written()
    except BrokenPipeError:  # stdout's reader left (``... | head``): stop writing, as a Unix tool does
        _quiet_stdout()
        _leave(EXIT_BROKEN_PIPE)
    except StdoutError as exc:
        _quiet_stdout()  # stdout on a full disk (or /dev/full): one line, as for any output
        sys.stderr.write(f"{prog}: error: cannot write to standard output ({exc.strerror or type(exc).__name__})\n")
        _leave(1)
    code = status if isinstance(status, int) else 1
    if interrupted() is not None:
        _leave(code)
    _flush()

    def finished(signum, frame):
        os._exit(code)

    for sig in (signal.SIGINT, signal.SIGTERM):
        if signal.getsignal(sig) is not signal.SIG_IGN:
            signal.signal(sig, finished)
    return status
