"""Reports: figures and tables of results (:mod:`.plots`) and mission videos (:mod:`.video`).
Importing this package imports nothing.
"""
