"""slopemap: SwRI's ground-slope mapping method as a standalone Zenoh service."""

__version__ = "0.1.0"
