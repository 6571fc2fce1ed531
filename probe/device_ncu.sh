#!/bin/bash
# Temporary device run: ncu per-kernel table of one cell-step at 400 cells (XLA autotuning off, so no tuning launches).
python3 -m pip install -q --no-index --no-deps --no-compile --target /tmp/site .whl/*.whl
export PYTHONPATH=/tmp/site:$PWD XLA_FLAGS=--xla_gpu_autotune_level=0
m=gpu__time_duration.sum,dram__bytes_read.sum,dram__bytes_write.sum,lts__t_bytes.sum,sm__throughput.avg.pct_of_peak_sustained_elapsed,gpu__compute_memory_throughput.avg.pct_of_peak_sustained_elapsed,launch__registers_per_thread,launch__occupancy_limit_registers,sm__warps_active.avg.pct_of_peak_sustained_active,sm__pipe_tensor_op_gmma_cycles_active.avg.pct_of_peak_sustained_active
timeout ${NCU_S:-400} ncu --clock-control none --csv --print-units base --metrics $m \
  python3 probe/ncu_critic.py ${CELLS:-400} ${VARIANTS:-xla-bf16 mgpu-bf16 mgpu-bf16-wg2} > $OUT/ncu.csv 2> $OUT/ncu.err
tail -5 $OUT/ncu.err; wc -l $OUT/ncu.csv; grep -n "variant" $OUT/ncu.csv | head
