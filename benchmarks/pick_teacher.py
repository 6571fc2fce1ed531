"""Prints the checkpoint of the best teacher in a teacher_training JSON: the lowest mean final
distance acting with the mode, over the evaluated runs whose mode succeeds in >= 98% of episodes
(over all evaluated runs if none does); sampled final distance breaks ties."""

import json
import sys

rows = json.load(open(sys.argv[1]))["results"]
good = [r for r in rows if r["teacher_eval"]["mode"]["success_rate"] >= 0.98] or rows
best = min(
    good, key=lambda r: (r["teacher_eval"]["mode"]["final_distance"], r["teacher_eval"]["sample"]["final_distance"])
)
print(best["checkpoint"])
