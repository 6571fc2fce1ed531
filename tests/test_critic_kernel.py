"""The fused InfoNCE critic kernel (Pallas, interpret mode on the CPU) against the XLA path."""

import dataclasses
import functools
from pathlib import Path

import jax
import jax.numpy as jnp
import mgpu_interpret
import numpy as np
import pytest
from jax import lax
from jax.experimental import pallas as pl
from jax.experimental.pallas import mosaic_gpu as plgpu

from liftjax import emg
from liftjax.emg import pretraining_set
from liftjax.errors import UserError
from liftjax.lift import critic, losses
from liftjax.lift.critic import fused, mgpu
from liftjax.lift.losses import LossConfig
from liftjax.lift.networks import build, critic_pair_logits, init_params
from liftjax.sweep import programs, schema

MAD = Path(__file__).resolve().parents[1].parent / "shared" / "data" / "MyoArmbandDataset"
RTOL = 1e-3


def _close(got, want, what, rtol=RTOL):
    """Relative to the largest magnitude of the reference (per array)."""
    for (path, w), g in zip(jax.tree_util.tree_leaves_with_path(want), jax.tree_util.tree_leaves(got)):
        scale = max(float(jnp.max(jnp.abs(w))), 1e-6)
        err = float(jnp.max(jnp.abs(jnp.asarray(g, jnp.float32) - jnp.asarray(w, jnp.float32)))) / scale
        assert err <= rtol, f"{what}{jax.tree_util.keystr(path)}: relative error {err:.2e}"


@functools.lru_cache(maxsize=None)
def _pretraining_set():
    """The pre-training set without augmentation (the Myo Armband Dataset where it is beside the
    project, else the synthetic stand-in), built once for the tests that take real batches."""
    data = emg.load(MAD if MAD.is_dir() else None)
    return pretraining_set.build(jax.random.PRNGKey(0), data, pretraining_set.default_split(data), n_augment=0)


def _inputs(seed, b, n):
    rng = np.random.default_rng(seed)
    return [
        jnp.asarray(v, jnp.float32)
        for v in (rng.normal(size=(b, 8)), rng.uniform(-1, 1, (b, 3)), rng.normal(size=(n, 8)))
    ]


@pytest.mark.parametrize(
    "hidden,batch,n_neg,tuning",
    [
        ((32, 32, 32), 8, 7, fused.Tuning(rows=4, block=16)),  # JP = 16, two programs
        ((16, 16), 6, 20, fused.Tuning(rows=8, block=16)),  # JP = 32 with padding, rows = 2
    ],
)
@pytest.mark.slow
def test_logits_loss_and_gradients_match_xla(hidden, batch, n_neg, tuning):
    params = init_params(jax.random.PRNGKey(0), LossConfig(hidden=hidden, n_negatives=n_neg))["critic"]
    x, a, xn = _inputs(1, batch, n_neg)
    _close(
        fused.critic_pair_logits(params, hidden, x, a, xn, tuning=tuning),
        critic_pair_logits(params, hidden, x, a, xn),
        "logits",
    )

    def xla(p, x, a, xn):
        return -jnp.mean(jax.nn.log_softmax(critic_pair_logits(p, hidden, x, a, xn), -1)[:, 0])

    def fused_loss(p, x, a, xn):
        return fused.infonce(p, hidden, x, a, xn, tuning=tuning)

    want = jax.value_and_grad(xla, argnums=(0, 1, 2, 3))(params, x, a, xn)
    got = jax.value_and_grad(fused_loss, argnums=(0, 1, 2, 3))(params, x, a, xn)
    _close(got[0], want[0], "loss")
    # the output bias cancels in the softmax: its true gradient is 0 (XLA leaves rounding noise)
    want_g = jax.tree_util.tree_map(lambda v: v, want[1])
    want_g[0]["params"]["mlp"]["out"]["bias"] = jnp.zeros_like(want_g[0]["params"]["mlp"]["out"]["bias"])
    _close(got[1], want_g, "grad")
    assert float(jnp.max(jnp.abs(want[1][0]["params"]["mlp"]["out"]["bias"]))) < 1e-5


@pytest.mark.slow
def test_vmap_over_cells_equals_separate_calls():
    hidden, cfg = (16, 16, 16), LossConfig(hidden=(16, 16, 16), n_negatives=9)
    params = jax.vmap(lambda k: init_params(k, cfg)["critic"])(jax.random.split(jax.random.PRNGKey(2), 3))
    xs = [jnp.stack(v) for v in zip(*[_inputs(s, 4, 9) for s in range(3)])]
    grad = jax.value_and_grad(lambda p, x, a, xn: fused.infonce(p, hidden, x, a, xn), argnums=(0, 2))
    batched = jax.jit(jax.vmap(grad))(params, *xs)
    for i in range(3):
        one = jax.jit(grad)(jax.tree_util.tree_map(lambda v: v[i], params), *(v[i] for v in xs))
        _close(jax.tree_util.tree_map(lambda v: v[i], batched), one, f"cell {i}")


@pytest.mark.slow
def test_real_batch_pretraining_gradients_match_xla():
    """A labelled batch of the pre-training set (the Myo Armband Dataset where it is beside the
    project, else the synthetic stand-in) through the whole pre-training loss."""
    ps = _pretraining_set()
    x, y = ps.normalizer(ps.train_x[:64]), ps.train_y[:64]
    xn = ps.normalizer(ps.train_x[100:150])
    cfg = LossConfig(hidden=(32, 32, 32), n_negatives=50)
    params = init_params(jax.random.PRNGKey(3), cfg)
    decoder, _ = build(cfg)

    def grads(c):
        loss = lambda p: losses.pretrain_loss(p, decoder, c, x, y, xn, jax.random.PRNGKey(4))[0]  # noqa: E731
        return jax.value_and_grad(loss)(params)

    want = grads(cfg)
    want[1]["critic"]["params"]["mlp"]["out"]["bias"] *= 0
    _close(grads(dataclasses.replace(cfg, critic_kernel="fused")), want, "pretrain")


@pytest.mark.slow
def test_bfloat16_matmuls_stay_close():
    hidden = (32, 32, 32)
    params = init_params(jax.random.PRNGKey(5), LossConfig(hidden=hidden, n_negatives=15))["critic"]
    x, a, xn = _inputs(6, 8, 15)
    f32 = fused.infonce(params, hidden, x, a, xn)
    xla16 = -jnp.mean(jax.nn.log_softmax(critic_pair_logits(params, hidden, x, a, xn, jnp.bfloat16), -1)[:, 0])
    fused16 = fused.infonce(params, hidden, x, a, xn, jnp.bfloat16)
    assert abs(float(fused16) - float(f32)) < 1e-2 and abs(float(fused16) - float(xla16)) < 1e-2


def test_config_switch_and_shape_errors():
    cell = schema.resolve({"critic_kernel": "fused"})
    assert schema.loss_config(cell).critic_kernel == "fused"
    with pytest.raises(UserError, match="power-of-two"):
        schema.loss_config(schema.resolve({"critic_kernel": "fused", "hidden": [64, 32]}))
    with pytest.raises(UserError, match="critic_kernel"):
        schema.resolve({"critic_kernel": "triton"})


def test_config_mgpu_refused_with_reasons():
    """critic_kernel: mgpu names what it needs: bfloat16 (and the 3 x 256 critic), then a GPU."""
    with pytest.raises(UserError, match="bfloat16 matmuls; got .* float32"):
        schema.loss_config(schema.resolve({"critic_kernel": "mgpu"}))
    with pytest.raises(UserError, match="GPU only"):  # this CPU
        schema.loss_config(schema.resolve({"critic_kernel": "mgpu", "matmul_dtype": "bfloat16"}))


def test_mgpu_pretrains_with_xla():
    """critic_kernel: mgpu pre-trains with XLA (one model does not fill the GPU) and shares XLA's
    pre-training cache."""
    cells = {
        k: schema.resolve({"critic_kernel": k, "matmul_dtype": "bfloat16", "hidden": [256] * 3})
        for k in ("xla", "mgpu", "fused")
    }
    assert schema.pretrain_config(cells["mgpu"]).loss.critic_kernel == "xla"
    assert programs.pretrain_hash(cells["mgpu"]) == programs.pretrain_hash(cells["xla"])
    assert programs.pretrain_hash(cells["fused"]) != programs.pretrain_hash(cells["xla"])


@pytest.mark.slow
@pytest.mark.parametrize("n_valid,wgs,store_h0", [(51, 2, True), (21, 1, False)])  # 21: the smoke grid's 20 negatives
def test_mgpu_kernel_matches_its_contract_in_interpret_mode(n_valid, wgs, store_h0):
    """The Mosaic GPU kernel itself, in Mosaic GPU's interpret mode on the CPU (simulated SMEM,
    TMA, barriers and warpgroups; two programs of 8 rows), against mgpu.reference: every
    output within two bfloat16 steps of its largest value, the -inf padding where it belongs, and
    no shared-memory race between the warpgroups. Without store_h0, h0 is None and first_layer
    gives it."""
    rng = np.random.default_rng(n_valid)
    h, jp = mgpu.H, mgpu.JP
    normal = lambda *shape, scale=0.5: jnp.asarray(rng.normal(size=shape) * scale, jnp.float32)  # noqa: E731
    hxn = normal(jp, h).at[0].set(0.0).at[n_valid:].set(0.0)
    w1, w2 = (normal(h, h, scale=1 / 16).astype(jnp.bfloat16) for _ in range(2))
    args = (normal(16, h), normal(16, h), hxn, jnp.stack([w1, w2, w2.T, w1.T]), normal(3, h, scale=0.1))
    got = mgpu.pair_grads(*args, n_valid, wgs=wgs, interpret=mgpu_interpret.PARAMS, store_h0=store_h0)
    assert not mgpu_interpret.races_found()
    want = mgpu.reference(*args, n_valid)
    if not store_h0:
        assert got[1] is None
        got = (got[0], mgpu.first_layer(*args[:3]), *got[2:])
    assert bool(jnp.all(jnp.isfinite(got[0]) == jnp.isfinite(want[0])))
    mask = lambda o: jnp.where(jnp.isfinite(want[0]), o, 0.0)  # noqa: E731
    _close([mask(got[0]), *got[1:]], [mask(want[0]), *want[1:]], "pair_grads", rtol=2**-7)


@pytest.mark.parametrize("synchronised", [False, True])
def test_interpret_mode_race_detector_sees_an_unsynchronised_write(synchronised):
    """What `not mgpu_interpret.races_found()` above is worth: in Mosaic GPU's interpret mode, one
    warpgroup writing shared memory that the other reads is a race without a barrier between
    them, and none with one."""

    def body(x_ref, o_ref, smem, bar):
        w = lax.axis_index("wg")

        @pl.when(w == 0)
        def _():
            smem[...] = x_ref[...] * 2.0
            plgpu.commit_smem()
            if synchronised:
                plgpu.barrier_arrive(bar.at[0])

        @pl.when(w == 1)
        def _():
            if synchronised:
                plgpu.barrier_wait(bar.at[0])
            o_ref[...] = smem[...] + 1.0

    kernel = plgpu.kernel(
        body,
        out_type=jax.ShapeDtypeStruct((128,), jnp.float32),
        scratch_types=[plgpu.SMEM((128,), jnp.float32), plgpu.Barrier(num_barriers=1)],
        num_threads=2,
        thread_name="wg",
        interpret=mgpu_interpret.PARAMS,
    )
    out = kernel(jnp.arange(128.0))
    assert mgpu_interpret.races_found() != synchronised
    if synchronised:
        np.testing.assert_array_equal(out, 2.0 * np.arange(128.0) + 1.0)


@pytest.mark.parametrize(
    "n_neg,tuning,batch",
    [  # 20: fewer candidates than the kernel's tile (the smoke grid's)
        (50, critic.MGPU_TUNING, "random"),
        (20, dataclasses.replace(critic.MGPU_TUNING, store_h0=False), "random"),
        (50, critic.MGPU_TUNING, "real"),
    ],
)
@pytest.mark.slow
def test_mgpu_path_matches_xla_in_interpret_mode(monkeypatch, n_neg, tuning, batch):
    """critic_kernel: mgpu end to end (the kernel in interpret mode at the sweeps' tuning, and
    XLA's reductions of its pair tensors; h0 also recomputed by XLA), on random inputs and on 16
    labelled rows of the pre-training set (the Myo Armband Dataset where it is beside the project,
    else the synthetic stand-in): loss and gradients as XLA's float32 ones, to bf16 rounding."""
    monkeypatch.setattr(mgpu, "pair_grads", functools.partial(mgpu.pair_grads, interpret=mgpu_interpret.PARAMS))
    hidden = (256, 256, 256)
    params = init_params(jax.random.PRNGKey(7), LossConfig(hidden=hidden, n_negatives=n_neg))["critic"]
    if batch == "real":
        ps = _pretraining_set()
        x, a, xn = ps.normalizer(ps.train_x[:16]), ps.train_y[:16], ps.normalizer(ps.train_x[100 : 100 + n_neg])
    else:
        x, a, xn = _inputs(8, 16, n_neg)
    got = jax.value_and_grad(lambda p: fused.infonce(p, hidden, x, a, xn, jnp.bfloat16, tuning))(params)
    want = jax.value_and_grad(
        lambda p: -jnp.mean(jax.nn.log_softmax(critic_pair_logits(p, hidden, x, a, xn), -1)[:, 0])
    )(params)
    _close(got[0], want[0], "loss")
    want[1]["params"]["mlp"]["out"]["bias"] *= 0
    _close(got[1], want[1], "grad", rtol=2e-2)


def test_mgpu_refuses_what_it_does_not_handle():
    params = init_params(jax.random.PRNGKey(9), LossConfig(hidden=(32, 32, 32), n_negatives=7))["critic"]
    x, a, xn = _inputs(10, 8, 7)
    tuning = fused.Tuning(backend="mgpu")
    with pytest.raises(ValueError, match="hidden \\[256, 256, 256\\]"):
        fused.infonce(params, (32, 32, 32), x, a, xn, jnp.bfloat16, tuning)
    with pytest.raises(ValueError, match="GPU only"):
        mgpu.pair_grads(
            jnp.zeros((8, 256)),
            jnp.zeros((8, 256)),
            jnp.zeros((64, 256)),
            jnp.zeros((4, 256, 256), jnp.bfloat16),
            jnp.zeros((3, 256)),
            n_valid=8,
        )


@pytest.mark.parametrize(
    "tuning",
    [
        (8, 64, 2, 1),
        (8, 64, 2, 2),
        (8, 32, 4, 2),  # rows, kc, slots, wgs
        (8, 64, 2, 2, None, False),
    ],
)  # ..., interpret (None: for the GPU), store_h0
def test_mgpu_kernel_lowers_for_the_gpu(tuning):
    """The Mosaic GPU kernel, vmapped over cells (mgpu._cells: pair_grads without its
    GPU check), lowers for CUDA on this CPU: its layouts, transfers and shared-memory budget (an
    over-budget kernel is refused here as on the device)."""
    _lower_mgpu(tuning)


def _lower_mgpu(tuning, cells: int = 3, wrap=None) -> str:
    """The kernel vmapped over `cells` cells (optionally wrapped, e.g. in a shard_map), lowered for
    CUDA on this CPU: its text."""
    f32 = jnp.float32
    shapes = (
        ((cells, 1, 256, 256), f32),
        ((cells, 1, 256, 256), f32),
        ((1, 64, 256), jnp.bfloat16),
        ((cells, 1, 4, 256, 256), jnp.bfloat16),
        ((cells, 1, 3, 256), f32),
    )
    fn = jax.vmap(mgpu._cells(51, *tuning), in_axes=(0, 0, None, 0, 0))
    fn = wrap(fn) if wrap is not None else fn
    traced = jax.jit(fn).trace(*(jax.ShapeDtypeStruct(s, d) for s, d in shapes))
    return traced.lower(lowering_platforms=("cuda",)).as_text()


def test_knockouts_patch_the_kernel_and_it_still_lowers(monkeypatch, tmp_path):
    """benchmarks/critic_knockouts.py: a knock-out's calls are no-ops and every other plgpu name is
    plgpu's, and nosig makes the sigmoid 1/2; the kernel traced under them lowers for CUDA on this
    CPU; a kernel revision loads from a file (one older than store_h0 takes store_h0=True; one
    without `_sig` refuses nosig), and a missing one is named."""
    from benchmarks import critic_knockouts

    patched = critic_knockouts.knocked_out("nostore+nomma")
    assert patched.copy_smem_to_gmem(None, None) is None and patched.wgmma(None, None, None) is None
    assert patched.copy_gmem_to_smem is plgpu.copy_gmem_to_smem
    assert critic_knockouts.knocked_out("none").wgmma is plgpu.wgmma
    assert critic_knockouts.sigmoid("nostore", mgpu._sig) is mgpu._sig
    half = critic_knockouts.sigmoid("nostore+nosig", mgpu._sig)
    np.testing.assert_array_equal(half(jnp.arange(3.0)), 0.5)
    monkeypatch.setattr(mgpu, "plgpu", patched)
    monkeypatch.setattr(mgpu, "_sig", half)
    mgpu._cells.cache_clear()
    try:
        _lower_mgpu((8, 64, 2, 2))
    finally:
        mgpu._cells.cache_clear()
    revision = critic_knockouts.kernel_module(mgpu.__file__)
    assert revision is not mgpu and revision.JP == mgpu.JP
    with pytest.raises(SystemExit, match="no kernel file"):
        critic_knockouts.kernel_module(str(tmp_path / "absent.py"))
    older = tmp_path / "older.py"  # a revision whose pair_grads predates store_h0
    older.write_text("def pair_grads(x, n_valid, rows=8):\n    return x, n_valid, rows\n")
    revision = critic_knockouts.kernel_module(str(older))
    assert revision.pair_grads(1, 2, rows=4, store_h0=True) == (1, 2, 4)
    with pytest.raises(SystemExit, match="predates store_h0"):
        revision.pair_grads(1, 2, store_h0=False)
    assert critic_knockouts.sigmoids({"older": revision}, ["none", "nostore"]) == {"older": None}
    with pytest.raises(SystemExit, match="older has no _sig"):
        critic_knockouts.sigmoids({"older": revision}, ["nostore+nosig"])


@pytest.mark.slow
def test_engine_program_with_the_mgpu_kernel_lowers_for_cuda(monkeypatch):
    """A sweep program as the engine compiles it for a GPU run (critic_kernel: mgpu, bf16, 3 x 256,
    shard_map over the cells axis) lowers for CUDA on this CPU: what a GPU session runs first."""
    from liftjax.sweep import compiling, sweepfile

    monkeypatch.setattr(mgpu, "require_gpu", lambda: None)
    overrides = ["hidden=[256,256,256]", "matmul_dtype=bfloat16", "critic_kernel=mgpu", "n_negatives=50"]
    sweep = sweepfile.load(Path(__file__).resolve().parents[1] / "sweeps" / "smoke.yaml", overrides)
    prepared = programs.prepare(sweep.programs[0], sweep.cells)
    shapes = compiling.input_shapes(prepared, 4)
    lowered = compiling.sharded(prepared.batched, compiling.shardings(False)).trace(*shapes)
    text = lowered.lower(lowering_platforms=("cuda",)).as_text()
    assert "mosaic_gpu" in text.lower() and "nvshmem" not in text  # no device id read inside the kernel


def test_auto_picks_the_devices_fastest_correct_path():
    """matmul_dtype and critic_kernel default to auto: on the CPU float32 and XLA (what runs there),
    on a GPU bfloat16 and the Mosaic GPU kernel where its shapes allow, else XLA; given values win."""
    cell = schema.resolve({})
    assert (cell["matmul_dtype"], cell["critic_kernel"]) == ("float32", "xla")  # this CPU
    auto = {**cell, "matmul_dtype": "auto", "critic_kernel": "auto"}
    pick = lambda **kw: schema.device_defaults({**auto, **kw}, "gpu")  # noqa: E731
    assert (pick()["matmul_dtype"], pick()["critic_kernel"]) == ("bfloat16", "mgpu")
    assert pick(hidden=[64, 64])["critic_kernel"] == "xla" and pick(n_negatives=80)["critic_kernel"] == "xla"
    assert pick(matmul_dtype="float32")["critic_kernel"] == "xla"
    assert pick(critic_kernel="xla")["matmul_dtype"] == "bfloat16"
    assert schema.device_defaults(auto, "cpu")["critic_kernel"] == "xla"


def test_mgpu_kernel_inside_the_engines_shard_map_reads_no_device_id():
    """The kernel's grid axes are its own, never a mesh axis: under the engine's shard_map over
    "cells", a kernel axis of that name lowered to the device id (NVSHMEM's my_pe, which XLA refuses
    to compile: `UNIMPLEMENTED: NVSHMEM is not supported in XLA`). Lowered for CUDA on this CPU."""
    from jax.sharding import PartitionSpec

    from liftjax.sweep import compiling

    mesh = compiling.shardings(False)[0].mesh
    assert not {mgpu.CELLS, mgpu.PROGRAMS, mgpu.WG} & set(mesh.axis_names)
    cell = PartitionSpec("cells")
    in_specs = (cell, cell, PartitionSpec(), cell, cell)
    text = _lower_mgpu(
        (8, 64, 2, 2),
        cells=1,
        wrap=lambda fn: jax.shard_map(fn, mesh=mesh, in_specs=in_specs, out_specs=cell, check_vma=False),
    )
    assert "mosaic_gpu" in text and "nvshmem" not in text


def _tiny_sweep(tmp_path, named_kernel: bool, overrides=()):
    """TINY's cells as a GPU resolves them under critic_kernel: auto (the Mosaic GPU kernel
    picked), or with critic_kernel: mgpu named by the sweep."""
    from conftest import TINY

    from liftjax.sweep import sweepfile

    (tmp_path / "tiny.yaml").write_text(TINY)
    overrides = ["hidden=[256,256,256]", *(["critic_kernel=mgpu"] if named_kernel else []), *overrides]
    sweep = sweepfile.load(tmp_path / "tiny.yaml", overrides, backend="gpu")  # the kernel's sizes
    assert all(c["critic_kernel"] in ("mgpu", "xla") for c in sweep.cells)
    return sweep


def _failing_mgpu_compile(monkeypatch):
    from liftjax.sweep import compiling

    monkeypatch.setattr(mgpu, "require_gpu", lambda: None)  # validation passes as on a GPU
    real = compiling.compile_program

    def compile_(prepared, size, shardings):
        if prepared.program.static["critic_kernel"] == "mgpu":
            raise RuntimeError("UNIMPLEMENTED: NVSHMEM is not supported in XLA\nmore lines")
        return real(prepared, size, shardings)

    monkeypatch.setattr(compiling, "compile_program", compile_)


@pytest.mark.slow
def test_a_kernel_that_auto_picked_and_that_fails_to_compile_runs_on_xla(tmp_path, monkeypatch):
    """critic_kernel: auto never leaves a traceback: the program says so in one line, runs on XLA
    (the same numbers as a sweep run on XLA from the start) and run.json records the fallback."""
    import json

    import pandas as pd

    from liftjax.sweep import engine

    _failing_mgpu_compile(monkeypatch)
    lines = []
    info = engine.run(_tiny_sweep(tmp_path, False), tmp_path / "out", echo=lines.append)
    fell = [m for m in lines if "failed to compile" in m]
    assert len(fell) == 1 and "NVSHMEM" in fell[0] and "running it on xla" in fell[0]
    (prog,) = json.loads((tmp_path / "out" / "run.json").read_text())["timings"]["programs"]
    assert prog["critic_fallback"]["from"] == "mgpu" and prog["critic_fallback"]["to"] == "xla"
    assert info["programs"][0]["critic_kernel"] == "xla"
    xla = _tiny_sweep(tmp_path, False, ["critic_kernel=xla"])
    engine.run(xla, tmp_path / "xla", echo=lambda m: None)
    got, want = (pd.read_csv(tmp_path / d / "results.csv") for d in ("out", "xla"))
    pd.testing.assert_frame_equal(got, want.drop(columns="critic_kernel"))


def test_a_named_kernel_that_fails_to_compile_is_a_user_error(tmp_path, monkeypatch):
    """critic_kernel: mgpu named by the sweep and failing to compile: a UserError (exit 2) with the
    reason, and no results written."""
    from liftjax.sweep import engine

    _failing_mgpu_compile(monkeypatch)
    monkeypatch.setattr(engine, "_pretrained_start", lambda *a: (None, None))  # the error comes before any chunk runs
    with pytest.raises(UserError, match="critic_kernel: mgpu.*failed to compile.*NVSHMEM is not supported"):
        engine.run(_tiny_sweep(tmp_path, True), tmp_path / "out", echo=lambda m: None)
    assert not (tmp_path / "out" / "results.csv").exists()
