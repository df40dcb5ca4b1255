"""Training: the curriculum loop over a model family (`loop.train`), its config, the per-stage
steps, the optimiser with frozen subtrees, data parallelism over several devices.
"""
