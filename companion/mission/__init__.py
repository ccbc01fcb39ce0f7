"""The mission daemon: configuration, pure mission core, flight, runtime and outputs."""
