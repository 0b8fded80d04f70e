"""Runs: sweeps of missions on local processes or Dask (:mod:`.sweep`), their worker start-up
(:mod:`.workers`, standard library only) and the result files (:mod:`.results_io`).
Importing this package imports nothing.
"""
