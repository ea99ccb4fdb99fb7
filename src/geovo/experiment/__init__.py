"""Experiment grids: an experiment file expanded into runs, executed on Dask, resumable."""
