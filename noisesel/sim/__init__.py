"""The simulation: the scenario loop (:mod:`.scenario`), the follower, the native driver, and the diagnostics
printed when a run goes wrong.

``noisesel.simulate`` and the result types are re-exported here.
"""

from noisesel.sim.scenario import LocalGroup, Results, Scenario, SimulationResult, simulate

__all__ = ["LocalGroup", "Results", "Scenario", "SimulationResult", "simulate"]
