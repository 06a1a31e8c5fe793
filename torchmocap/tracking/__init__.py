"""The tracker: one step function over composed parts, for one sequence and batched ``[S, N, D]``."""
