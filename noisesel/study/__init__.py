"""What is made of finished runs: the results folder and its report, the figures, and the sweeps
(:mod:`.sweep`, on Dask)."""
