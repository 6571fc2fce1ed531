"""EMG simulator throughput (features/s) at 10^3 ... 10^6 actions, and the dataset load time.

python benchmarks/emg_throughput.py [--data ../shared/data/MyoArmbandDataset]
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import jax

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from benchmarks import common  # noqa: E402
from liftjax import emg  # noqa: E402

DEFAULT_DATA = Path(__file__).resolve().parents[2] / "shared" / "data" / "MyoArmbandDataset"


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__)
    p.add_argument("--data", default=str(DEFAULT_DATA) if DEFAULT_DATA.is_dir() else None)
    p.add_argument("--sizes", nargs="+", type=int, default=[10**3, 10**4, 10**5, 10**6])
    args = p.parse_args()
    t0 = time.perf_counter()
    data = emg.load(args.data)
    load_s = time.perf_counter() - t0
    person = next(iter(data.people.values()))
    bank = emg.feature_bank(person)
    sim = jax.jit(emg.simulate)
    rows = []
    for n in args.sizes:
        actions = jax.random.uniform(jax.random.PRNGKey(1), (n, 3), minval=-1, maxval=1)
        first, best = common.timed(sim, jax.random.PRNGKey(0), bank, actions, repeats=5)
        rows.append({"actions": n, "seconds": best, "features_per_s": n / best})
        print(json.dumps(rows[-1]), flush=True)
    common.write(
        "emg_throughput",
        {
            "data": data.source,
            "synthetic": data.synthetic,
            "people": len(data.people),
            "load_and_features_s": load_s,
            "results": rows,
        },
    )


if __name__ == "__main__":
    main()
