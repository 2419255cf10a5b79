"""compare.py BEFORE AFTER [SETS...]: solved, physics, failures by first event, first-plan medians."""
import csv, json, statistics as st, sys
from collections import Counter
from pathlib import Path
B, A = sys.argv[1], sys.argv[2]
SETS = sys.argv[3:] or ["novel_dev", "novel_dev2", "novel_dev3"]
tot = {B: [0, 0, 0, Counter()], A: [0, 0, 0, Counter()]}
allfb, allfa = [], []
for S in SETS:
    res = {}
    for tag in (B, A):
        d = Path(f"out/s9p/{tag}/{S}")
        sol = {j["problem"]: j for j in (json.loads(l) for l in open(d / "solve.log") if l.startswith("{"))}
        ph = {r["plan"]: r for r in csv.DictReader(open(d / "phys.csv"))} if (d / "phys.csv").exists() else {}
        plans = {p.name.split(".")[0]: json.load(open(p)) for p in d.glob("plans/*.plan.json")}
        res[tag] = (sol, ph, plans)
    (sb, pb, plb), (sa, pa, pla) = res[B], res[A]
    solved = lambda s: {k for k, v in s.items() if v["status"] == "solved"}
    both = sorted(solved(sb) & solved(sa))
    fb = [plb[k]["first_solution_s"] for k in both]; fa = [pla[k]["first_solution_s"] for k in both]
    allfb += fb; allfa += fa
    ratio = [a / b for a, b in zip(fa, fb) if b > 0]
    changed = [k for k in both if json.dumps(plb[k].get("steps")) != json.dumps(pla[k].get("steps"))]
    print(f"{S}: solved {B} {len(solved(sb))} {A} {len(solved(sa))} (lost {sorted(solved(sb)-solved(sa))}, gained {sorted(solved(sa)-solved(sb))}); plans changed {len(changed)}: {changed}")
    print(f"  first plan median [s] on the {len(both)} solved by both: {B} {st.median(fb):.3f} {A} {st.median(fa):.3f}; per-problem ratio median {st.median(ratio):.3f}")
    for tag, ph, sol in ((B, pb, sb), (A, pa, sa)):
        ok = sum(r["success"] == "True" for r in ph.values())
        fails = [(k, r["first"]) for k, r in sorted(ph.items()) if r["success"] != "True"]
        tot[tag][0] += len(solved(sol)); tot[tag][1] += len(ph); tot[tag][2] += ok; tot[tag][3].update(f for _, f in fails)
        print(f"  physics {tag}: {ok}/{len(ph)} ({100*ok/max(1,len(ph)):.1f}%) fail {fails}")
for tag in (B, A):
    s, n, ok, c = tot[tag]
    print(f"ALL {tag}: solved {s}, physics {ok}/{n} ({100*ok/max(1,n):.1f}%), first events {dict(c)}")
print(f"ALL first plan median on problems solved by both: {B} {st.median(allfb):.3f} {A} {st.median(allfa):.3f}")
