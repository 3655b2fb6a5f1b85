"""The numerical model: the robot and its dynamics (Pinocchio), the plant, the graph, the integrators, the
unscented filter, the inverse-Wishart noise posterior and the array kernels.

Everything here works on arrays and robot models; nothing reads a config.  Above it sit the components
(:mod:`noisesel.components`), which turn config sections into these objects.
"""
