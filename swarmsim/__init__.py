"""swarmsim: MuJoCo swarms searching for targets (Multi-scale collaborative searching through swarming)."""

__version__ = "0.1.0"
