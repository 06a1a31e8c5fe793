"""Batch evaluation of recorded datasets, and the 1-D cue study.

``suite``: :func:`~torchmocap.evaluation.suite.evaluate`; ``jobs``: the runs (sequences x
seeds), tracked serially or batched; ``report``: each run measured, the aggregates, tables and
plots; ``cue_study``: the paper's Section 3.2. Nothing is imported here, so the cue study does
not load the tracker.
"""
