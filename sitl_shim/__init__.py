"""A multi-vehicle kinematic SITL that MAVLink clients take for ArduPlane.

``python -m sitl_shim MISSION``: every vehicle and the target, each its own
MAVLink 2 system on its own UDP port (see README, "SITL shim").
"""
