"""What every benchmark script does alike: its entry point and its last line of JSON.

``run(main)``: Ctrl-C (SIGINT) and SIGTERM end the script with one line on stderr and status
130 / 143, as the project's commands do, and take its worker processes with it (a process
pool's workers, left behind, waited on a pipe for good). A benchmark writes its figures only
at its end (a sweep it runs appends each finished trial to its trials.csv first), so stopping
at once loses no result it had written. ``print_json(obj)``: the JSON line, with NaN and
infinities (a metric a run left undefined) written as null, so that it stays JSON.
"""

from __future__ import annotations

import json
import math
import multiprocessing
import os
import signal
import sys
from pathlib import Path


def finite(obj):
    """``obj`` with every non-finite float replaced by None (dicts, lists and tuples walked)."""
    if isinstance(obj, float):
        return obj if math.isfinite(obj) else None
    if isinstance(obj, dict):
        return {k: finite(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [finite(v) for v in obj]
    return obj


def print_json(obj) -> None:
    print(json.dumps(finite(obj), allow_nan=False))


_MAIN_PID = []


def _stop(prog: str, status: int) -> None:
    if os.getpid() not in _MAIN_PID:  # a forked worker inherits the handler: it only leaves
        os._exit(status)
    children = multiprocessing.active_children()
    for child in children:
        child.terminate()
    for child in children:  # reaped here, so none is left even as a zombie
        child.join(timeout=2.0)
    how = "interrupted (Ctrl-C)" if status == 130 else "terminated (SIGTERM)"
    try:
        sys.stderr.write(f"{prog}: {how}; stopped before the end, nothing more was written\n")
        sys.stderr.flush()
    finally:
        os._exit(status)


def run(main) -> None:
    """Run ``main()`` as a script's entry point (see the module docstring); exits with its status."""
    prog = Path(sys.argv[0]).name
    _MAIN_PID[:] = [os.getpid()]
    for signum, status in ((signal.SIGINT, 130), (signal.SIGTERM, 143)):
        if signal.getsignal(signum) is not signal.SIG_IGN:
            signal.signal(signum, lambda *_, status=status: _stop(prog, status))
    try:
        status = main()
    except KeyboardInterrupt as exc:  # raised where a library's own handler was in force (a sweep's)
        from swarmsim.ui.signals import Terminated

        _stop(prog, 143 if isinstance(exc, Terminated) else 130)
    except BrokenPipeError:  # ``... | head``: stop writing, as a Unix tool does
        os._exit(141)
    raise SystemExit(status if isinstance(status, int) else 0)
