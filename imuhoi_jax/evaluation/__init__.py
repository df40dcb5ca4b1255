"""Evaluation: metrics, `evaluate` over a dataset, plausibility of predicted motion, analysis
of the fusion (programs, arrays, figures) and rendering.
"""
