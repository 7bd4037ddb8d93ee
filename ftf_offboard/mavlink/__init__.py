"""MAVLink at the edge: PX4's mode encoding, connection URLs and the UDP transport."""
