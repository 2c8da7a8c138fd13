"""Benchmarks of the localization package, printed as tables: ``python -m localization.bench``."""
