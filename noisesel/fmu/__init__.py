"""The Python side of co-simulation: FMU export (the native FMU, or a pythonfmu one for plugin kinds), the
fmpy master that runs exported FMUs as the in-process engine does, and the SSP system.

The FMUs' own C++ entry points live in the top-level ``fmu/`` folder; the numerics they run are the compiled
core's (``noisesel/native``).
"""
