"""toc: batch solver for time-optimal control with bounded controls."""

__version__ = "0.25.0"
