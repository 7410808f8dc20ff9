"""Top layer (ground): Monte-Carlo sweeps; may import everything below. Worlds drawn from a sweep
spec, each flown by the offline simulation on Dask, with a table, a summary and plots (README,
"Monte-Carlo sweeps").

spec (the spec file) -> worlds (scenario files; coverage derives their duration, holdable
names the maxima the holding law cannot circle) -> outcome (one run on a worker) -> table,
plots; run ties them together on Dask; cli is `python -m ground.sweep` and scripts/sweep.py.
"""
