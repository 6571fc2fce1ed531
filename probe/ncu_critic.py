"""Temporary device probe: one cell-step of each named variant at CELLS cells, for ncu's per-kernel table.

    ncu --clock-control none --csv --metrics ... python3 probe/ncu_critic.py CELLS VARIANT [VARIANT ...]
"""
import sys
from pathlib import Path

import jax

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from benchmarks.critic_kernel import VARIANTS, cell_data, loss_fn, make_run  # noqa: E402

cells = int(sys.argv[1])
data = jax.block_until_ready(jax.vmap(cell_data)(jax.random.split(jax.random.PRNGKey(1), cells)))
for name in sys.argv[2:]:
    f = make_run(loss_fn(*VARIANTS[name]), 1).lower(*data).compile()
    print("variant", name, "starts", flush=True)
    jax.block_until_ready(f(*data))
