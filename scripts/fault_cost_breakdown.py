#!/usr/bin/env python3
r"""Where a controller's fault cost is above a share of the MPC's, by fault kind and actuator group.

    .venv/bin/python scripts/fault_cost_breakdown.py \
        docs/results/campaigns/faults-offnominal/results.parquet [--share 0.7]

Pairs every run with `mpc`'s on the same scenario (as the campaign summary's
fault_cost_ratio_vs_mpc does), keeps the scenarios where mpc's own cost exceeds 1e-3 rad/s and
counts, per fault kind and actuator group, those where `mmftcs`'s and `fault-oracle`'s cost is
above ``share`` of mpc's (docs/campaigns.md).
"""

import sys
from collections import Counter, defaultdict

import pyarrow.parquet as pq

from mmftc.campaign.summary import MPC_COST_FLOOR


def main(path: str, share: float = 0.7) -> None:
    rows = pq.read_table(path).to_pylist()
    by = defaultdict(dict)
    for r in rows:
        key = (r["family"], r["scenario"], r["speed"], r["mu"], r["seed"], r["fault_kind"],
               str(r["fault_actuators"]), r["fault_magnitude"], r["fault_onset"], r["mode"])
        by[key][r["controller"]] = r
    tot, over = Counter(), defaultdict(Counter)
    for k, d in by.items():
        m = d.get("mpc", {}).get("fault_cost_rms")
        if m is None or m <= MPC_COST_FLOOR:
            continue
        a = k[6]
        group = ("steer" if "delta" in a else "motor") + (" pair" if "+" in a else "")
        cat = (k[5], group)
        tot[cat] += 1
        for c in ("mmftcs", "fault-oracle"):
            cost = d.get(c, {}).get("fault_cost_rms")
            if cost is not None and cost / m > share:
                over[c][cat] += 1
    print(f"| fault | actuators | scenarios (mpc's cost > {MPC_COST_FLOOR:g}) | mmftcs above {share:g} of mpc's "
          f"| fault-oracle above {share:g} of mpc's |")
    print("| --- | --- | --- | --- | --- |")
    for cat in sorted(tot):
        print(f"| {cat[0]} | {cat[1]} | {tot[cat]} | {over['mmftcs'][cat]} | {over['fault-oracle'][cat]} |")
    print(f"| all | | {sum(tot.values())} | {sum(over['mmftcs'].values())} | {sum(over['fault-oracle'].values())} |")


if __name__ == "__main__":
    args = sys.argv[1:]
    share = float(args[args.index("--share") + 1]) if "--share" in args else 0.7
    main(args[0], share)
