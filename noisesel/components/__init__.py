"""The pluggable components: their contract (:mod:`.base`), the registry of kinds (built-ins and entry-point
plugins), the built-in estimators, selection policies, controllers and leaders, and :mod:`.testing`, the
conformance check that a plugin author runs over their own kind.

A component is a frozen pydantic config section that validates its own fields and builds its runtime object
from a :class:`~noisesel.components.base.BuildContext`.  Components import only the numerical model
(:mod:`noisesel.model`) and the leaves.
"""
