"""The package version, in a leaf that every layer may import (the package root imports the layers)."""

__version__ = "0.1.0"
