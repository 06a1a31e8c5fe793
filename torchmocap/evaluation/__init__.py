"""Batch evaluation of recorded datasets, and the 1-D cue study."""
