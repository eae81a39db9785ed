"""Simulation engines (Taichi kernels). Nothing here imports analysis, the sweep or dask."""
