"""``python -m swarmsim.experiments``: the entry point of :mod:`swarmsim.ui.experiments`."""

from swarmsim.ui.experiments import main

if __name__ == "__main__":
    raise SystemExit(main())
