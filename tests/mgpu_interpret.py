"""Mosaic GPU's interpret mode for tests: its parameters with the shared-memory race detector on,
and whether the last interpreted kernel raced (jax keeps both private, under jax._src)."""

from jax._src.pallas.mosaic_gpu.interpret import gpu_callbacks
from jax._src.pallas.mosaic_gpu.interpret.params import InterpretGPUParams

PARAMS = InterpretGPUParams(detect_races=True)


def races_found() -> bool:
    return gpu_callbacks._races is not None and gpu_callbacks._races.races_found
