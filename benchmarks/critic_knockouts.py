"""The Mosaic GPU critic kernel alone, whole and with parts knocked out, side by side in one run (GPU only).

    python benchmarks/critic_knockouts.py [--cells 400] [--knockouts none nostore nomma nostore+nomma]
        [--kernels installed FILE...] [--tunings ROWS,KC,SLOTS,WGS...] [--repeats 5] [--tag T]

The kernel is critic_split.py's: fused.mgpu_pairs (mgpu.pair_grads) on both batches
of a cell-step, in each tuning (default: critic.MGPU_TUNING). A knock-out patches calls of the
kernel module's `plgpu` while it traces, so any revision of the kernel can be taken apart with no
switches in it:

- nostore: no TMA stores (copy_smem_to_gmem): the pair tensors and the logits stay on chip;
- nomma: no wgmma and no waits on it: the weight ring still streams, the accumulators stay zero;
- nosig: the kernel module's sigmoid `_sig` is the constant 1/2 (no tanh; the SiLUs' other
  multiply-adds stay), so nostore+nosig leaves mostly the matmuls.

A knocked-out kernel's outputs are wrong; each row gives its error against mgpu.reference
(the whole kernel's error says it is right). --kernels times other revisions of
liftjax/lift/critic/mgpu.py beside the installed one ("installed"), each a copy outside the package,
e.g. `git show REV:liftjax/lift/critic/mgpu.py > /tmp/rev.py`.
"""

from __future__ import annotations

import argparse
import dataclasses
import functools
import importlib.util
import inspect
import itertools
import json
import sys
import types
from pathlib import Path

import jax
import jax.numpy as jnp
from jax.experimental.pallas import mosaic_gpu as plgpu

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from benchmarks import common, critic_split  # noqa: E402
from benchmarks.critic_kernel import N_NEG, cell_data, max_rel_error  # noqa: E402
from liftjax.lift.critic import fused, mgpu  # noqa: E402

KNOCKOUTS = {"nostore": ("copy_smem_to_gmem",), "nomma": ("wgmma", "wgmma_wait"), "nosig": ()}  # plgpu names


def sigmoid(spec: str, original):
    """The kernel module's `_sig` under a knock-out spec: the constant 1/2 with nosig, else original
    (None for a revision without `_sig`, which takes no nosig: `sigmoids`)."""
    return (lambda z: jnp.full_like(z, 0.5)) if "nosig" in spec.split("+") else original


def sigmoids(modules: dict, knockouts: list[str]) -> dict:
    """Each kernel module's own `_sig` (None where a revision has none), refusing nosig for those."""
    sigs = {source: getattr(module, "_sig", None) for source, module in modules.items()}
    lacking = [source for source, sig in sigs.items() if sig is None]
    if lacking and any("nosig" in spec.split("+") for spec in knockouts):
        raise SystemExit(f"critic_knockouts: kernel file {lacking[0]} has no _sig for nosig to knock out")
    return sigs


def knocked_out(spec: str) -> types.SimpleNamespace:
    """plgpu with the calls of each knock-out in spec ("none" or "a+b") replaced by no-ops."""
    names = {n: getattr(plgpu, n) for n in dir(plgpu) if not n.startswith("__")}
    for knock in () if spec == "none" else spec.split("+"):
        for name in KNOCKOUTS[knock]:
            names[name] = lambda *args, **kwargs: None
    return types.SimpleNamespace(**names)


def kernel_module(source: str):
    """The installed critic/mgpu.py, or a revision of it loaded from a file (one older than
    Tuning.store_h0, whose kernel always stores h0, takes store_h0=True as well)."""
    if source == "installed":
        return mgpu
    path = Path(source)
    if not path.is_file():
        raise SystemExit(f"critic_knockouts: no kernel file {source}")
    spec = importlib.util.spec_from_file_location(f"critic_mgpu_{path.stem}", path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    if "store_h0" not in inspect.signature(module.pair_grads).parameters:
        stores_h0 = module.pair_grads

        def pair_grads(*args, store_h0=True, **kwargs):
            if not store_h0:
                raise SystemExit(f"critic_knockouts: kernel file {source} predates store_h0=False")
            return stores_h0(*args, **kwargs)

        module.pair_grads = pair_grads
    return module


def reference_error(module, inputs, pairs) -> float:
    """fused.py's max_rel_error of the kernel's outputs against module.reference's, over both
    batches and the seven outputs (the logits' -inf past the negatives as 0)."""
    want = [jax.vmap(lambda *a: module.reference(*a, N_NEG + 1))(*batch) for batch in inputs]
    finite = lambda t: jnp.where(jnp.isfinite(t), t.astype(jnp.float32), 0.0)  # noqa: E731
    return max_rel_error(jax.tree_util.tree_map(finite, pairs), jax.tree_util.tree_map(finite, want))


def tuning(spec: str) -> fused.Tuning:
    """ROWS,KC,SLOTS,WGS as the Mosaic GPU kernel's tuning."""
    rows, chunk, slots, warpgroups = (int(v) for v in spec.split(","))
    return dataclasses.replace(critic_split.TUNING, rows=rows, chunk=chunk, slots=slots, warpgroups=warpgroups)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__)
    p.add_argument("--cells", type=int, default=400)
    p.add_argument("--knockouts", nargs="+", default=["none", "nostore", "nomma", "nostore+nomma"])
    p.add_argument("--kernels", nargs="+", default=["installed"], help='"installed" or mgpu.py revisions')
    p.add_argument("--tunings", nargs="+", type=tuning, default=[critic_split.TUNING])
    p.add_argument("--repeats", type=int, default=5)
    p.add_argument("--tag", default="")
    args = p.parse_args()
    for spec in args.knockouts:
        if spec != "none" and not set(spec.split("+")) <= set(KNOCKOUTS):
            p.error(f"--knockouts: {spec!r} is not none or a +-joined subset of {sorted(KNOCKOUTS)}")
    try:
        mgpu.require_gpu()
    except ValueError as e:
        raise SystemExit(f"critic_knockouts: {e}") from None
    modules = {source: kernel_module(source) for source in args.kernels}
    sigs = sigmoids(modules, args.knockouts)
    data = jax.vmap(cell_data)(jax.random.split(jax.random.PRNGKey(1), args.cells))
    inputs = jax.block_until_ready(jax.jit(jax.vmap(critic_split.prepared))(*data))
    first_two = lambda tree: jax.tree_util.tree_map(lambda t: t[:2], tree)  # noqa: E731  (checked cells)
    rows = []
    payload = {"cells": args.cells, "knockouts": {k: list(v) for k, v in KNOCKOUTS.items()}, "results": rows}
    try:
        for source, module in modules.items():
            fused.mgpu = module  # fused.mgpu_pairs calls module.pair_grads
            for tune, spec in itertools.product(args.tunings, args.knockouts):
                module.plgpu = knocked_out(spec)
                if sigs[source] is not None:
                    module._sig = sigmoid(spec, sigs[source])
                module._cells.cache_clear()  # the kernel traces again under the patched calls
                fn = jax.jit(jax.vmap(functools.partial(critic_split.kernel, tuning=tune)))
                first, best = common.timed(fn, inputs, repeats=args.repeats)
                row = {
                    "kernel": source,
                    "tuning": dataclasses.asdict(tune),
                    "knockout": spec,
                    "kernel_ms_per_cell_step": best / args.cells * 1e3,
                    "compile_and_first_s": first,
                    "max_rel_error_vs_reference": reference_error(module, first_two(inputs), first_two(fn(inputs))),
                }
                rows.append(row)
                print(json.dumps(row), flush=True)
                common.write("critic_knockouts", payload, args.tag)
    finally:
        fused.mgpu = mgpu
        for source, module in modules.items():
            module.plgpu = plgpu
            if sigs[source] is not None:
                module._sig = sigs[source]
            module._cells.cache_clear()


if __name__ == "__main__":
    main()
