"""``python -m swarmsim.scaling``: the entry point of :mod:`swarmsim.ui.scaling`."""

from swarmsim.ui.scaling import main

if __name__ == "__main__":
    raise SystemExit(main())
