import csv, statistics as st, sys
def load(p): return {r["plan"]: r for r in csv.DictReader(open(p))}
for s in ("dev2", "dev"):
  for mode in ("", "_timed"):
    try:
        b = load(f"out/p7/{s}_before{mode}.csv"); a = load(f"out/p7/{s}_after{mode}.csv")
    except FileNotFoundError:
        continue
    print(f"== {s}{mode}: before {sum(r['success']=='True' for r in b.values())}/{len(b)}, after {sum(r['success']=='True' for r in a.values())}/{len(a)}")
    print("  fixed", [p for p in b if b[p]["success"]=="False" and a[p]["success"]=="True"], "broke", [p for p in b if b[p]["success"]=="True" and a[p]["success"]=="False"])
    for arm, d in (("before", b), ("after", a)):
        ok = [r for r in d.values() if r["success"] == "True"]
        f = lambda k, rows: (st.median(float(r[k]) for r in rows), max(float(r[k]) for r in rows))
        print(f"  {arm}: set-down depth med/max (all) {f('setdown_mm', d.values())}, set-down N med/max (all) {f('setdown_N', d.values())}, succ: depth {f('setdown_mm', ok)} N {f('setdown_N', ok)}; slip med {st.median(float(r['max_slip_mm']) for r in ok)}; pos err med {st.median(float(r['pos_err_mm']) for r in d.values())}; wall med {st.median(float(r['wall_s']) for r in d.values())}; sim med {st.median(float(r['sim_s']) for r in d.values())}")
        from collections import Counter
        print(f"    fails by first: {dict(Counter(r['first'] for r in d.values() if r['success']!='True'))}")
    print("  stops (after):", sum(int(r["set_downs"].split()[0]) for r in a.values()), "in", sum(r["set_downs"][0] != "0" for r in a.values()), "plans")
    for p in a:
        if a[p]["success"] == "False" or b[p]["success"] == "False":
            print(f"   {p}: before {b[p]['first'] or 'ok'} ({b[p]['setdown_mm']} mm, {b[p]['setdown_N']} N), after {a[p]['first'] or 'ok'} ({a[p]['setdown_mm']} mm, {a[p]['setdown_N']} N) {a[p]['events'][:70]}")
