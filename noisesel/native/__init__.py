"""The compiled core (``_native``), built from ``core.cpp`` by scikit-build-core; see ``engine.py``."""
