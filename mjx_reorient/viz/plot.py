"""The anytime curve of a solve: the plan's cost over planning time, as a PNG (matplotlib)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from mjx_reorient.errors import InvalidPlan

__all__ = ["plot_anytime"]


def plot_anytime(plan, out: str | Path, title: str | None = None) -> Path:
    """Plot ``plan.anytime`` (rows ``[t_s, cost]``, one per improvement) as a step curve.

    The cost holds from each improvement to the next and to ``plan.time_s`` (the solve's end),
    so the last segment shows how long the best plan stood. A plan without a trace is refused.

    Args:
        plan: a :class:`~mjx_reorient.motion.plan.Plan`.
        out: the PNG's path.
        title: the plot's title (default: solver, final cost, number of improvements).

    Returns:
        The PNG's path.

    Raises:
        InvalidPlan: the plan has no anytime trace (no solution, or a solver that writes none).
    """
    trace = np.asarray(plan.anytime, float).reshape(-1, 2)
    if len(trace) == 0:
        raise InvalidPlan(
            f"nothing to plot: the plan (status {plan.status}, solver {plan.solver or '?'}) has no "
            "anytime trace"
        )
    import matplotlib

    matplotlib.use("Agg")  # files only, no display
    import matplotlib.pyplot as plt

    t, c = trace[:, 0], trace[:, 1]
    end = max(float(plan.time_s or 0.0), float(t[-1]))
    fig, ax = plt.subplots(figsize=(6, 3.6), dpi=120)
    ax.step(np.append(t, end), np.append(c, c[-1]), where="post", color="tab:blue", lw=2)
    ax.plot(t, c, "o", color="tab:blue", ms=5, label="improvement")
    if plan.first_solution_s is not None:
        ax.axvline(plan.first_solution_s, color="tab:green", ls="--", lw=1, label="first solution")
    ax.set_xlim(0, end * 1.05 if end > 0 else 1.0)
    ax.set_xlabel("planning time [s]")
    ax.set_ylabel("plan cost")
    ax.set_title(
        title
        or f"{plan.solver or 'solver'}: cost {c[-1]:.1f} after {len(t)} improvement(s), {end:.2f} s"
    )
    ax.grid(alpha=0.3)
    ax.legend(loc="upper right", fontsize=8)
    fig.tight_layout()
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out)
    plt.close(fig)
    return out
