"""Benchmarks (`pmech bench`): figures, never assertions; each with its baseline measured in
the same run."""
