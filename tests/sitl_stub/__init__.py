"""Tests of the SITL stub: dynamics, battery, autopilot, protocol, camera, and real UDP/Zenoh/MAVSDK."""
