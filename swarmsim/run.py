"""``python -m swarmsim.run``: the entry point of :mod:`swarmsim.ui.run`."""

from swarmsim.ui import signals

if __name__ == "__main__":
    def _load():
        from swarmsim.ui.run import main

        return main

    raise SystemExit(signals.entry("python -m swarmsim.run", _load))
else:
    from swarmsim.ui.run import main  # noqa: F401
