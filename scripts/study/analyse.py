#!/usr/bin/env python3
"""Compares run directories with a fault-free one: end distance, contact angles, safe-mode ticks.
Usage: analyse.py FAULT_FREE_RUN RUN..."""
import csv, sys, json, math
ref = sys.argv[1]
def final(d):
    rows = list(csv.DictReader(open(d + '/load.csv')))
    r = rows[-1]
    return float(r['x']), float(r['y']), float(r['theta'])
fx, fy, ft = final(ref)
for d in sys.argv[2:]:
    try:
        x, y, t = final(d)
    except Exception as e:
        print(d, 'ERR', e); continue
    maxang = 0; safe_ticks = 0; late = 0; maxang_safe = 0; maxang_other = 0
    for r in csv.DictReader(open(d + '/robots.csv')):
        if int(r['tick']) < 2: continue
        a = float(r['contact_angle_deg'])
        if not math.isnan(a):
            maxang = max(maxang, a)
            if r['robot'] == '2': maxang_safe = max(maxang_safe, a)
            else: maxang_other = max(maxang_other, a)
        if r['safe'] == '1': safe_ticks += 1
    s = json.load(open(d + '/summary.json'))
    err = math.hypot(x - fx, y - fy) * 1e3
    print(f"{d.split('/')[-1]:24s} end off {err:8.3f} mm  angle max {maxang:6.2f} (robot2 {maxang_safe:6.2f}, others {maxang_other:6.2f})  safe ticks {safe_ticks:5d} late {s['late_commands']:5d} maxF {s['max_force_error_n']:.2f}")
