"""Reproducible experiments whose printed numbers and figures the docs refer to (run with ``python -m``)."""
