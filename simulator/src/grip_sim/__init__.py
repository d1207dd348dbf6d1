"""grip-sim: the MuJoCo plant of grip (skid-steer robots on terrain patches)."""

__version__ = "0.1.0"
