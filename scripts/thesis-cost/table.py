#!/usr/bin/env python3
"""Print the markdown results tables of docs/results/costmodel/thesis-ratio.json."""
import json
import os
import sys

path = sys.argv[1] if len(sys.argv) > 1 else os.path.join(
    os.path.dirname(os.path.abspath(__file__)), "..", "..", "docs", "results", "costmodel",
    "thesis-ratio.json")
d = json.load(open(path))


def us(x):
    return "-" if x is None else ("%.0f" % (x * 1e6) if x * 1e6 >= 100 else "%.1f" % (x * 1e6))


print("| framework | env | c_sim µs | c_train µs | c_env µs | c_train/c_sim median [min, max] "
      "| c_env/c_sim median [min, max] | repeats |")
print("|---|---|---:|---:|---:|---|---|---:|")
for fw, envs in d["frameworks"].items():
    for e, r in envs.items():
        a = r["spread"]["ratio_train_sim"]
        b = r["spread"]["ratio_env_sim"]
        print("| %s | %s | %s | %s | %s | %.2f [%.2f, %.2f] | %.4f [%.4f, %.4f] | %d |" % (
            fw, e, us(r["c_sim_s"]), us(r["c_train_s"]), us(r["c_env_s"]),
            a["median"], a["min"], a["max"], b["median"], b["min"], b["max"], r["repeats"]))
print()
print("| framework | env | env steps/sim | net calls/sim | deepcopy µs | batch-1 forward µs "
      "| grad step µs | grad step w/o summaries µs | batch assembly µs | sims/block |")
print("|---|---|---:|---:|---:|---:|---:|---:|---:|---:|")
for fw, envs in d["frameworks"].items():
    for e, r in envs.items():
        x = r["detail"]
        print("| %s | %s | %.2f | %.2f | %s | %s | %s | %s | %s | %d |" % (
            fw, e, x["env_steps_per_sim"], x["nn_calls_per_sim"], us(x["c_deepcopy_env_s"]),
            us(x["c_forward_batch1_s"]), us(x["c_train_grad_only_s"]),
            us(x.get("c_train_grad_no_summaries_s")), us(x["c_train_batch_assembly_s"]),
            x["sims_per_block"]))
