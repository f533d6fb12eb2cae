"""``python -m swarmsim.run``: the entry point of :mod:`swarmsim.ui.run`."""

from swarmsim.ui.run import main

if __name__ == "__main__":
    raise SystemExit(main())
