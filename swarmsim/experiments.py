"""``python -m swarmsim.experiments``: the entry point of :mod:`swarmsim.ui.experiments`."""

from swarmsim.ui import signals

if __name__ == "__main__":
    def _load():
        from swarmsim.ui.experiments import main

        return main

    raise SystemExit(signals.entry("python -m swarmsim.experiments", _load))
else:
    from swarmsim.ui.experiments import main  # noqa: F401
