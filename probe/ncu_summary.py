"""Temporary: per-variant kernel table from probe/device_ncu.sh's ncu.csv (time, DRAM bytes, throughputs)."""
import csv, io, sys
from collections import defaultdict

text = open(sys.argv[1]).read().splitlines()
blocks, cur = defaultdict(list), "setup"
for line in text:
    if line.startswith("variant "):
        cur = line.split()[1]
    elif line.startswith('"'):
        blocks[cur].append(line)
for name, lines in blocks.items():
    header = next((l for l in lines if l.startswith('"ID"')), None)
    rows = [l for l in lines if not l.startswith('"ID"')]
    if header is None:
        header = next(l for l in text if l.startswith('"ID"'))
    kern = defaultdict(dict)
    for r in csv.DictReader(io.StringIO("\n".join([header] + rows))):
        kern[(int(r["ID"]), r["Kernel Name"][:60])][r["Metric Name"]] = r["Metric Value"].replace(",", "")
    tot = sum(float(m.get("gpu__time_duration.sum", 0)) for m in kern.values())
    print(f"== {name}: {len(kern)} kernels, {tot / 1e3:.1f} us")
    for (i, k), m in sorted(kern.items(), key=lambda kv: -float(kv[1].get("gpu__time_duration.sum", 0)))[:12]:
        g = lambda s: float(m.get(s, "nan") or "nan")  # noqa: E731
        print(f"  {g('gpu__time_duration.sum') / 1e3:8.1f} us  dram {(g('dram__bytes_read.sum') + g('dram__bytes_write.sum')) / 1e6:7.1f} MB"
              f"  sm {g('sm__throughput.avg.pct_of_peak_sustained_elapsed'):5.1f}%  mem {g('gpu__compute_memory_throughput.avg.pct_of_peak_sustained_elapsed'):5.1f}%"
              f"  gmma {g('sm__pipe_tensor_op_gmma_cycles_active.avg.pct_of_peak_sustained_active'):5.1f}%  regs {m.get('launch__registers_per_thread')}"
              f"  warps {g('sm__warps_active.avg.pct_of_peak_sustained_active'):5.1f}%  {k}")
