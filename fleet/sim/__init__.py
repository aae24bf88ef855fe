"""A PX4-like fleet simulator: MAVLink vehicles on UDP (pymavlink) over vectorised 6-DOF dynamics."""
