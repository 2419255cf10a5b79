import csv, json, statistics as st, sys
AFTER = sys.argv[1] if len(sys.argv) > 1 else "after"
from pathlib import Path
for S in ('novel_dev','novel_dev2'):
    res = {}
    for tag in ("before", AFTER):
        d = Path(f'out/g8/{tag}/{S}')
        sol = {j['problem']: j for j in (json.loads(l) for l in open(d/'solve.log') if l.startswith('{'))}
        ph = {r['plan']: r for r in csv.DictReader(open(d/'phys.csv'))} if (d/'phys.csv').exists() else {}
        plans = {}
        for p in d.glob('plans/*.plan.json'):
            j = json.load(open(p)); plans[p.name.split('.')[0]] = j
        res[tag] = (sol, ph, plans)
    (sb, pb, plb), (sa, pa, pla) = res['before'], res[AFTER]
    solved = lambda s: {k for k, v in s.items() if v['status'] == 'solved'}
    both = sorted(solved(sb) & solved(sa))
    fb = [plb[k]['first_solution_s'] for k in both]; fa = [pla[k]['first_solution_s'] for k in both]
    ratio = [a / b for a, b in zip(fa, fb) if b > 0]
    gb = [plb[k]['stats']['n_grasps'] for k in plb if plb[k].get('stats', {}).get('n_grasps')]
    ga = [pla[k]['stats']['n_grasps'] for k in pla if pla[k].get('stats', {}).get('n_grasps')]
    print(f"{S}: solved before {len(solved(sb))} after {len(solved(sa))} (lost {sorted(solved(sb)-solved(sa))}, gained {sorted(solved(sa)-solved(sb))})")
    print(f"  first plan median [s] on the {len(both)} solved by both: before {st.median(fb):.3f} after {st.median(fa):.3f}; median per-problem ratio after/before {st.median(ratio):.3f}")
    print(f"  total solve s median: before {st.median([sb[k]['s'] for k in both]):.2f} after {st.median([sa[k]['s'] for k in both]):.2f}")
    print(f"  n_grasps median: before {st.median(gb)} after {st.median(ga)}")
    for tag, ph in (('before', pb), (AFTER, pa)):
        if ph:
            ok = sum(r['success'] == 'True' for r in ph.values())
            print(f"  physics {tag}: {ok}/{len(ph)} ({100*ok/len(ph):.1f}%) fail {[(k, r['first']) for k, r in sorted(ph.items()) if r['success'] != 'True']}; median slip {st.median(float(r['max_slip_mm']) for r in ph.values()):.2f} mm")
