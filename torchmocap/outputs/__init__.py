"""Run outputs: the run writer, the one run reader, and the export formats."""
