#!/bin/bash
# Temporary device run for branch mgpu-v2: per-tuning kernel probe, then the benchmark (JSON tagged v2).
python3 -m pip install -q --no-index --no-deps --no-compile --target /tmp/site .whl/*.whl
export PYTHONPATH=/tmp/site:$PWD
nvidia-smi --query-gpu=name,clocks.max.sm --format=csv,noheader
MOSAIC_GPU_DUMP_PTXAS=1 timeout ${PROBE_S:-170} python3 probe/mgpu_time.py ${SPECS:-8,64,2,1 8,64,2,2 8,32,4,2} > $OUT/probe.txt 2>&1
grep -E "registers|spill|ms/cell|error|Error" $OUT/probe.txt | head -40
timeout ${BENCH_S:-380} python3 benchmarks/critic_kernel.py --cells ${CELLS:-1 64 400} --tag v2 \
  --variants ${VARIANTS:-xla-f32 xla-bf16 fused-bf16 mgpu-bf16 mgpu-bf16-wg2} > $OUT/bench.txt 2>&1
grep -E '^\{|wrote' $OUT/bench.txt | grep -v wrote | cut -c1-400
tail -3 $OUT/bench.txt
cp benchmarks/results/critic_kernel_v2-gpu.json $OUT/ 2>/dev/null
