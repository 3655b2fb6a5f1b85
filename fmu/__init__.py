"""FMU sources (pythonfmu slave scripts) shipped with noisesel; see docs/fmu.md."""
