#!/usr/bin/env bash
# The GPU benchmarks and sweeps, stage by stage, each under its own time limit; every result JSON
# a stage writes under benchmarks/results/ (and each sweep's run folder, as a .tgz) is also copied
# to DEST. On any machine with a CUDA GPU and liftjax installed:
#
#   DATA=../shared/data/MyoArmbandDataset bash benchmarks/gpu_session.sh ti ua
#
# DATA: the dataset folder or a `liftjax data export` (default ../shared/data/MyoArmbandDataset).
# DEST: where copies go (default $OUT if set, else runs/gpu_session). WHEELS: a folder of wheels to
# install first into /tmp/site (for a machine without the JAX/MJX stack; see docs/performance.md).
# Stages: check teacher emg env lift kernel split knockouts kernel-ptx smoke cache ti ua ablation ua-serial.
#   check (benchmarks/gpu_check.py, CHECK_LIMIT): the default path compiles, runs and agrees with XLA
#   on a few cells at the paper's sizes. Every other stage runs it first (once a session); if it
#   fails, the session stops there with its reason on one line.
#   ti/ua/ablation: KERNEL=xla|fused|mgpu (the critic path), TAG (a suffix of the result files' and
#   run folder's names), SERIAL_CELLS (default 2; 0: no serial baseline), SWEEP_ARGS (more overrides
#   and flags, e.g. "alpha=1.0 --chunk 100"), REUSE (a run folder whose pre-training to reuse),
#   UA_FILE (ua's sweep file under sweeps/, default user_adaptation).
#   split: SPLIT_ARGS; knockouts: KNOCKOUT_ARGS; kernel: KERNEL_ARGS; cache: CACHE_KERNELS;
#   smoke: SMOKE_FILE, SMOKE_ARGS, SMOKE_XLA_FLAGS (e.g. --xla_gpu_deterministic_ops=true).
#   Each stage's limit: STAGE_LIMIT in seconds (TEACHER_LIMIT, SWEEP_LIMIT, ...).
set -u
DATA=${DATA:-../shared/data/MyoArmbandDataset}
DEST=${DEST:-${OUT:-runs/gpu_session}}
mkdir -p "$DEST"
if [ -n "${WHEELS:-}" ]; then
  [ -e /tmp/site/.installed ] || { python3 -m pip install -q --no-index --no-deps --no-compile --no-cache-dir --upgrade \
    --target /tmp/site "$WHEELS"/*.whl && touch /tmp/site/.installed; } || exit 1
  export PYTHONPATH=/tmp/site:$PWD
fi
nvidia-smi -L
touch /tmp/session_start  # only the result files this session writes are copied
save() { find benchmarks/results -name '*-gpu.json' -newer /tmp/session_start -exec cp {} "$DEST"/ \; ; true; }
check() {  # once a session: stops the session, with the check's one-line reason, if the default path fails
  [ -e /tmp/liftjax_check_ok ] && return 0
  echo "=== check $(date +%T)"
  timeout "${CHECK_LIMIT:-240}" python3 benchmarks/gpu_check.py --data "$DATA" --out runs/gpu_check 2>&1 | grep -v "it/s\|cell/s" | tail -3 > /tmp/liftjax_check.txt
  rc=${PIPESTATUS[0]}
  cat /tmp/liftjax_check.txt
  save
  if [ "$rc" -ne 0 ]; then
    echo "=== check failed (exit $rc): session stopped; $(grep '^check:' /tmp/liftjax_check.txt || echo 'timed out or crashed')"
    exit 1
  fi
  touch /tmp/liftjax_check_ok
}
for stage in "$@"; do
  check
  [ "$stage" = check ] && continue
  echo "=== $stage $(date +%T)"
  case "$stage" in
    teacher)
      timeout "${TEACHER_LIMIT:-330}" python3 benchmarks/teacher_training.py --steps ${TEACHER_STEPS:-150000 200000} \
        --seeds ${TEACHER_SEEDS:-4} --envs 128 --out runs/teachers 2>&1 | cut -c1-400 | tail -5
      tar czf "$DEST/teachers.tgz" runs/teachers
      echo "best: $(python3 benchmarks/pick_teacher.py benchmarks/results/teacher_training_gripper-gpu.json)" ;;
    emg) timeout 60 python3 benchmarks/emg_throughput.py --data "$DATA" 2>&1 | tail -2 ;;
    env) timeout "${ENV_LIMIT:-150}" python3 benchmarks/env_throughput.py --sizes ${ENV_SIZES:-1 1024 16384 65536} \
        2>&1 | tail -9 ;;
    lift) timeout "${LIFT_LIMIT:-180}" python3 benchmarks/lift_throughput.py --cells ${LIFT_CELLS:-1 64 256 512} \
        --steps 10 --kernels ${LIFT_KERNELS:-xla fused} 2>&1 | tail -17 ;;
    kernel) timeout "${KERNEL_LIMIT:-240}" python3 benchmarks/critic_kernel.py ${KERNEL_ARGS:-} 2>&1 | cut -c1-600 | tail -24 ;;
    split) timeout "${SPLIT_LIMIT:-240}" python3 benchmarks/critic_split.py ${SPLIT_ARGS:-} 2>&1 | cut -c1-600 | tail -4 ;;
    knockouts) timeout "${KNOCKOUT_LIMIT:-240}" python3 benchmarks/critic_knockouts.py ${KNOCKOUT_ARGS:-} 2>&1 | cut -c1-600 | tail -6 ;;
    kernel-ptx)  # registers and spills of the fused kernels: ptxas -v on the PTX that XLA dumps (not yet run)
      rm -rf /tmp/xla_dump
      XLA_FLAGS=--xla_dump_to=/tmp/xla_dump timeout 300 python3 -c "
import jax, jax.numpy as jnp
from liftjax.lift import critic
from liftjax.lift.losses import LossConfig
from liftjax.lift.networks import init_params
p = init_params(jax.random.PRNGKey(0), LossConfig())['critic']
x, a, xn = jnp.ones((256, 8)), jnp.zeros((256, 3)), jnp.ones((50, 8))
f = lambda p: critic.infonce(p, 'fused', (256, 256, 256), x, a, xn, 'bfloat16')
jax.block_until_ready(jax.grad(f)(p))"
      ptxas=$(python3 -c "import os, nvidia.cuda_nvcc as m; print(os.path.join(list(m.__path__)[0], 'bin', 'ptxas'))" 2>/dev/null)
      [ -x "$ptxas" ] || ptxas=$(command -v ptxas)
      for f in $(grep -l "grad_kernel\|forward_kernel" /tmp/xla_dump/*.ptx 2>/dev/null); do
        echo "$f"; "$ptxas" -v -arch=sm_90a "$f" -o /dev/null 2>&1 | grep -E "Used|spill"
      done | tee "$DEST/kernel_ptxas.txt" ;;
    smoke) XLA_FLAGS="${SMOKE_XLA_FLAGS:-${XLA_FLAGS:-}}" timeout "${SMOKE_LIMIT:-240}" python3 benchmarks/smoke_agreement.py "${SMOKE_FILE:-sweeps/smoke.yaml}" ${SMOKE_ARGS:-} 2>&1 |
        grep -v "it/s\|cell/s" | tail -6 ;;
    cache)  # CACHE_KERNELS: the critic paths, one after the other (default: KERNEL)
      for k in ${CACHE_KERNELS:-${KERNEL:-xla}}; do
        timeout "${CACHE_LIMIT:-330}" python3 benchmarks/compile_cache.py sweeps/teacher_importance.yaml \
          data="$DATA" matmul_dtype=bfloat16 critic_kernel=$k --tag "$k" 2>&1 | tail -4
        save
      done ;;
    ti|ua|ablation)  # SWEEP_ARGS: more overrides and flags (e.g. "alpha=1.0 --chunk 100"); REUSE: a run dir whose pre-training to reuse
      file=$(case $stage in ti) echo teacher_importance ;; ua) echo "${UA_FILE:-user_adaptation}" ;; *) echo ablation ;; esac)
      kernel=${KERNEL:-xla}
      timeout "${SWEEP_LIMIT:-300}" python3 benchmarks/sweep_throughput.py "sweeps/$file.yaml" \
        data="$DATA" matmul_dtype=bfloat16 critic_kernel=$kernel ${SWEEP_ARGS:-} --serial-cells "${SERIAL_CELLS:-2}" \
        ${REUSE:+--reuse-pretrained "$REUSE"} --tag "$kernel${TAG:+_$TAG}" --out "runs/${file}_$kernel${TAG:+_$TAG}" 2>&1 |
        grep -v "it/s\|cell/s" | tail -12
      tar czf "$DEST/${file}_$kernel${TAG:+_$TAG}.tgz" "runs/${file}_$kernel${TAG:+_$TAG}" ;;
    ua-serial)  # the serial baseline against an untagged ua run's folder, runs/user_adaptation_KERNEL (or VEC_RUN)
      kernel=${KERNEL:-xla}
      timeout "${SWEEP_LIMIT:-300}" python3 benchmarks/sweep_throughput.py sweeps/user_adaptation.yaml \
        data="$DATA" matmul_dtype=bfloat16 critic_kernel=$kernel --serial-cells 2 \
        --tag "$kernel" --vectorised-run "${VEC_RUN:-runs/user_adaptation_$kernel}" 2>&1 | grep -v "it/s\|cell/s" | tail -6 ;;
  esac
  save
done
