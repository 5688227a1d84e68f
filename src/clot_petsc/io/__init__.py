"""Output: HDF5 fields, rank-aware console messages."""
