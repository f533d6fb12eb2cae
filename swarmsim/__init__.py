"""swarmsim: MuJoCo swarms searching for targets (Multi-scale collaborative searching through swarming)."""

import controllers  # noqa: F401  (first: it keys numba's kernel cache to the kernels' sources)

__version__ = "0.1.0"
