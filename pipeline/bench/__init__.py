"""Benchmarks run by ``ohrc bench NAME``: each prints its figures and returns them."""
