"""A MAVLink quadrotor (PX4 or ArduPilot flavoured) with a simulated downward camera over Zenoh."""
