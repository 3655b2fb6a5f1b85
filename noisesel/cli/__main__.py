"""``python -m noisesel.cli``: the console script."""

from noisesel.cli import main

main()
