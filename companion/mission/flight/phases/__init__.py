"""The flight's phases, one object each, given what they use (``context.FlightContext`` and their own
collaborators): ``takeoff`` (preflight, geofence, arm, climb), ``offboard`` (the setpoint stream and
the offboard mode), ``search`` (transit, the planning loop with its deadline and fallback),
``return_home``, ``landing`` and ``recovery`` (after a link loss or the vehicle leaving our mode)."""
