"""A sweep's bounds, with no heavy import (the command line's help reads them before JAX loads)."""

MAX_CELLS = 100_000  # cells a sweep may have before it is refused (--max-cells lifts it)
INIT_TIMEOUT_S = 300  # seconds a process waits for the coordinator and the others (--init-timeout)
