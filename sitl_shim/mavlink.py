"""The shim speaks the MAVLink of the link layer: one setup, MAVLink 2."""
from mavformation.mav import load_key, mav

__all__ = ["mav", "load_key"]
