"""The safety tables of docs/safety.md from a campaign folder (its summary.json and results.parquet):
per family the in-stable-range share with less_stable_than_mpc, per controller the overall figures,
and every fault-free run's yaw-rate RMS and sideslip maximum over its passive twin's.

    python scripts/safety_tables.py results/lowmu
"""
import collections
import json
import sys

import pyarrow.parquet as pq

d = sys.argv[1]
with open(f'{d}/summary.json') as f:
    s = json.load(f)
ctrls = list(s['controllers'])
print('| family | ' + ' | '.join(ctrls) + ' |')
print('| --- |' + ' --- |' * len(ctrls))
for fam, blk in s['by_family'].items():
    cs = blk.get('controllers', blk)
    cells = []
    for c in ctrls:
        b = cs.get(c, {})
        cells.append(f"{b.get('in_stable_range_share', float('nan')):.3f} ({b.get('less_stable_than_mpc')})")
    print(f'| {fam} | ' + ' | '.join(cells) + ' |')
print()
for c in ctrls:
    b = s['controllers'][c]
    print(c, 'in_stable', round(b['in_stable_range_share'], 3), 'less', b.get('less_stable_than_mpc'),
          'sup share', round(b.get('supervisor_intervention_share') or 0, 3),
          'slip p99', round(b['slip_ratio_max']['p99'], 3), 'max', round(b['slip_ratio_max']['max'], 3),
          'yaw rms p50', round(b['yaw_rate_error_rms']['p50'], 4),
          'fcr', {k: round(v, 3) for k, v in (b.get('fault_cost_ratio_vs_mpc') or {}).items()})
rows = pq.read_table(f'{d}/results.parquet').to_pylist()
ff = collections.defaultdict(dict)
for r in rows:
    if r['fault_kind'] in (None, 'none'):
        ff[r['scenario_key']][r['controller']] = r
worse = collections.Counter()
n = 0
ratios = collections.defaultdict(list)
for k, g in ff.items():
    if 'passive' not in g:
        continue
    n += 1
    p = g['passive']
    for c in ('mmftcs', 'mpc'):
        if c not in g:
            continue
        ry = g[c]['yaw_rate_error_rms'] / p['yaw_rate_error_rms']
        rb = g[c]['sideslip_max'] / p['sideslip_max']
        ratios[c].append((ry, rb, k))
        if ry > 1.05:
            worse[(c, 'yaw')] += 1
        if rb > 1.05:
            worse[(c, 'beta')] += 1
print('fault-free scenarios', n, dict(worse))
for c, lst in ratios.items():
    lst.sort(key=lambda x: -x[1])
    print(c, 'worst beta ratios', [(round(a, 2), round(b, 2)) for a, b, _ in lst[:5]],
          'worst yaw', sorted([round(a, 2) for a, _, _ in lst])[-5:])
