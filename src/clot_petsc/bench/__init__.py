"""Measurements that write tables into docs/benchmarks (``python -m clot_petsc bench NAME``)."""
