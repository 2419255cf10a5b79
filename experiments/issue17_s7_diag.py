"""Issue 17 session 7: why the chains of an unsolved problem fail (which piece, which status).

    PYTHONPATH=<tree> .venv/bin/python experiments/issue17_s7_diag.py PROBLEM.json [--budget 10]

Runs the anytime solver (default model) with the sequencer's pieces instrumented: every transit's
OMPL status (``start_in_collision``, ``goal_in_collision``, ``timeout`` ...; for a configuration
in collision, the closest pairs by the padded and the exact test), and every failed straight
piece: whether an IK waypoint failed or jumped, or which pair the dense check hit. Prints
counts and a few examples; changes nothing.
"""

from __future__ import annotations

import argparse
import collections
import sys
from pathlib import Path


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("problem", type=Path)
    ap.add_argument("--budget", type=float, default=10.0)
    args = ap.parse_args(argv)

    import numpy as np

    from mjx_reorient.motion import planning, sequence
    from mjx_reorient.motion.collision_debug import contacts
    from mjx_reorient.search.dispatch import solve
    from mjx_reorient.search.solvers import SolverConfig
    from mjx_reorient.world.problem import load_problem

    stats = collections.Counter()
    examples: dict[str, list[str]] = collections.defaultdict(list)

    def pairs(checker, q, exact):
        out = []
        for c in contacts(checker, q)[:40]:
            if exact and c.dist >= 0:
                continue
            out.append(f"{c.geom1}/{c.geom2} {c.dist * 1e3:.1f}mm")
        return ", ".join(sorted(set(out))[:4])

    real_plan = planning.plan_path

    def plan_path(checker, q_a, q_b, cfg):
        res = real_plan(checker, q_a, q_b, cfg)
        kind = "held" if checker.holding else "free"
        stats[f"transit-{kind}:{res.status}"] += 1
        if res.status in ("start_in_collision", "goal_in_collision"):
            q = q_a if res.status == "start_in_collision" else q_b
            ex = checker.is_valid(q, exact=True)
            msg = f"exact-valid={ex} padded: {pairs(checker, q, False)}"
            if len(examples[f"transit-{kind}:{res.status}"]) < 4:
                examples[f"transit-{kind}:{res.status}"].append(msg)
        return res

    sequence.plan_path = plan_path

    real_straight = sequence.Sequencer._straight_path

    def straight_path(self, q_from, t_to):
        out = real_straight(self, q_from, t_to)
        if out is None:
            cfg = self.config
            t_from = sequence.tcp_pose(self.scene, q_from)
            dist = float(np.linalg.norm(t_to[:3, 3] - t_from[:3, 3]))
            n = max(1, int(np.ceil(dist / cfg.cartesian_step)))
            path, why = [q_from], "dense check"
            for k in range(1, n + 1):
                target = t_from.copy()
                target[:3, 3] = t_from[:3, 3] + (t_to[:3, 3] - t_from[:3, 3]) * (k / n)
                target[:3, :3] = t_to[:3, :3] if k == n else t_from[:3, :3]
                res = sequence.solve_ik(
                    self.scene, target, path[-1], sequence.replace(cfg.ik, n_seeds=0)
                )
                if not res.success:
                    why = f"ik failed at waypoint {k}/{n}"
                    break
                if np.linalg.norm(res.q - path[-1]) > cfg.max_joint_jump:
                    why = f"joint jump {np.linalg.norm(res.q - path[-1]):.2f} at {k}/{n}"
                    break
                path.append(res.q)
            state = "held" if self.checker.holding else "free"
            dz = t_to[2, 3] - t_from[2, 3]
            stats[f"straight-{state}:{why.split(' at ')[0]}"] += 1
            key = f"straight-{state}:{why.split(' at ')[0]}"
            if why == "dense check":
                p = sequence.resample_path(np.asarray(path))
                bad = self.checker.first_collision(p)
                q = self.checker.densify(p)[bad]
                why += f" hit at {bad}: {pairs(self.checker, q, True)}"
            if len(examples[key]) < 4:
                examples[key].append(f"dz={dz * 1e3:.0f}mm {why}")
        return out

    sequence.Sequencer._straight_path = straight_path

    problem = load_problem(args.problem)
    plan = solve(problem, "anytime", SolverConfig(budget=args.budget))
    print(args.problem.stem, plan.status, plan.first_solution_s, (plan.reason or "")[:300])
    print("failures:", (plan.stats or {}).get("failures"))
    for k, v in sorted(stats.items()):
        print(f"  {v:5d} {k}")
        for e in examples.get(k, []):
            print(f"          {e}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
