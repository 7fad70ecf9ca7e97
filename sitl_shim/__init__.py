"""Multi-vehicle kinematic SITL speaking MAVLink (issue 3; not built yet)."""
