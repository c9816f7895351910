"""Robustness studies: the study file, its execution (in-process or Dask), its report."""
