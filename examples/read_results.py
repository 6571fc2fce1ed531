"""Read a sweep's results into pandas (docs/api.md): the final intent MAE of each cell, LIFT
beside copy-the-teacher. Run the README's main command first (runs/smoke), or pass another
sweep's folder."""

import sys

from liftjax import api

df = api.results(sys.argv[1] if len(sys.argv) > 1 else "runs/smoke")
final = df[df["session"].astype(str) == "val"]
print(final.pivot_table(index="noise", columns="method", values="mae").round(4))
