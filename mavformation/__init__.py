"""mavformation: concentric formations of fixed-wing UAVs around a moving target."""
__version__ = "0.1.0"
