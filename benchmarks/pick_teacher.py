"""Prints the checkpoint of the best teacher in a teacher_training JSON: highest success rate
(sampling, then mode), then lowest final distance, over the runs that were evaluated."""

import json
import sys

rows = json.load(open(sys.argv[1]))["results"]
best = max(
    rows,
    key=lambda r: (
        r["teacher_eval"]["sample"]["success_rate"],
        r["teacher_eval"]["mode"]["success_rate"],
        -r["teacher_eval"]["sample"]["final_distance"],
    ),
)
print(best["checkpoint"])
