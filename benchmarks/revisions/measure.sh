#!/usr/bin/env bash
# Kernel patches against the kernel they apply to, on one GPU, side by side in one device call.
#
#   here (CPU):  bash benchmarks/revisions/measure.sh prepare PATCH...
#                  .gpu/main := this commit, unpatched (git archive); the patches go on the working
#                  tree, in order; .gpu/kernels/kN_NAME.py := critic_mgpu.py after each patch but the last
#   there (GPU): TAG=v10 bash benchmarks/revisions/measure.sh run [SECONDS]    (carry .whl and .gpu)
#                  stages in order of importance, each cut to what is left of SECONDS (default 540),
#                  results saved after each: (1) both sides at 400 cells, XLA bf16 beside the kernel,
#                  no checks; (2) the patched path's device checks at 64 cells; (3) the kernel alone
#                  (critic_knockouts: none, nostore), patched beside .gpu/kernels, then main's;
#                  (4) the XLA-reductions split, both sides; (5) the 64-cell smoke agreement, patched.
#   after:       git checkout -- .   (or commit the patches' code if they won)
#
# Results: benchmarks/results/critic_{kernel,knockouts,split}_TAG[-checks|-main-side]-gpu.json and
# smoke_agreement_TAG-gpu.json, through gpu_session.sh (which installs .whl once per machine).
set -u
cd "$(dirname "$0")/../.." || exit 1
case "${1:-}" in
  prepare)
    shift
    [ $# -ge 1 ] || { echo "measure.sh prepare: name the patches, e.g. benchmarks/revisions/v10-stored.patch" >&2; exit 2; }
    git diff HEAD --quiet || { echo "measure.sh prepare: the working tree has changes; commit or stash them first" >&2; exit 2; }
    grep -qxF '/.gpu/' .git/info/exclude 2>/dev/null || echo '/.gpu/' >> .git/info/exclude
    rm -rf .gpu/main .gpu/kernels && mkdir -p .gpu/kernels
    git archive HEAD --prefix=main/ | tar -x -C .gpu
    n=0
    for patch in "$@"; do
      git apply "$patch" || { echo "measure.sh prepare: $patch does not apply; git checkout -- . undoes the others" >&2; exit 1; }
      n=$((n + 1))
      [ "$n" -lt $# ] && cp liftjax/lift/critic_mgpu.py ".gpu/kernels/k${n}_$(basename "$patch" .patch | tr -c 'A-Za-z0-9\n' _).py"
    done
    [ -d .whl ] || echo "no .whl here: run ../shared/tools/device-wheels.sh before the device call"
    git diff --stat | tail -1 ;;
  run)
    deadline=$(($(date +%s) + ${2:-540}))
    lim() { local left=$((deadline - $(date +%s))); [ "$left" -gt "$1" ] && echo "$1" || echo $((left > 1 ? left : 1)); }
    tag=${TAG:?TAG=NAME names the result files}
    kv="--variants xla-bf16 mgpu-bf16-wg2"
    main() { (cd .gpu/main && ln -sfn ../../.whl .whl && bash benchmarks/gpu_session.sh "$@"); }
    KERNEL_LIMIT=$(lim 100) KERNEL_ARGS="--cells 400 $kv --skip-checks --tag $tag" bash benchmarks/gpu_session.sh kernel
    KERNEL_LIMIT=$(lim 100) KERNEL_ARGS="--cells 400 $kv --skip-checks --tag $tag-main-side" main kernel
    KERNEL_LIMIT=$(lim 120) KERNEL_ARGS="--cells 64 $kv --tag $tag-checks" bash benchmarks/gpu_session.sh kernel
    KNOCKOUT_LIMIT=$(lim 110) KNOCKOUT_ARGS="--cells 400 --kernels installed $(ls .gpu/kernels/*.py 2>/dev/null)
      --knockouts none nostore --tag $tag" bash benchmarks/gpu_session.sh knockouts
    KNOCKOUT_LIMIT=$(lim 80) KNOCKOUT_ARGS="--cells 400 --knockouts none nostore --tag $tag-main-side" main knockouts
    SPLIT_LIMIT=$(lim 80) SPLIT_ARGS="--cells 400 --tag $tag" bash benchmarks/gpu_session.sh split
    SPLIT_LIMIT=$(lim 80) SPLIT_ARGS="--cells 400 --tag $tag-main-side" main split
    SMOKE_LIMIT=$(lim 240) SMOKE_FILE=benchmarks/agreement.yaml SMOKE_ARGS="hidden=[256,256,256] --variants xla-f32 mgpu-bf16
      --tag $tag" bash benchmarks/gpu_session.sh smoke
    echo "=== end $(date +%T)" ;;
  *) echo "usage: measure.sh prepare PATCH... | TAG=NAME measure.sh run [SECONDS]" >&2; exit 2 ;;
esac
