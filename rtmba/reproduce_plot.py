"""The figure ``rtmba reproduce`` draws: per env a panel of the figure's metric per episode,
the mean over seeds with a 95% t-band, one line per agent, in the figure's agent order."""

from __future__ import annotations

import math
from collections import defaultdict
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from rtmba.claims import Metric, ResultRow
from rtmba.figures import Figure
from rtmba.plots import mean_band


def per_seed_curves(rows: Sequence[ResultRow], agent: str, env: str,
                    metric: Metric) -> list[np.ndarray]:
    """One array per seed: the metric of each episode, in episode order."""
    by_seed: dict[int, list[tuple[int, float]]] = defaultdict(list)
    for r in rows:
        if r.agent == agent and r.env == env:
            by_seed[r.seed].append((r.episode, r.value(metric)))
    return [np.array([v for _, v in sorted(eps)]) for _, eps in sorted(by_seed.items())]


def draw_figure(figure: Figure, rows: Sequence[ResultRow], path: Path,
                max_steps: int | None = None) -> Path:
    """Draw the panels of the figure's envs that have rows to ``path`` (a PNG)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.ticker import MaxNLocator

    run_envs = {r.env for r in rows}
    domains = [d for d in figure.domains if d.env in run_envs]
    if not domains:
        raise ValueError(f"no results for any of {', '.join(figure.envs)}")
    cols = min(2, len(domains))
    nrows = math.ceil(len(domains) / cols)
    fig, axes = plt.subplots(nrows, cols, figsize=(6.5 * cols, 4.2 * nrows), squeeze=False)
    colors = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    for ax, domain in zip(axes.flat, domains, strict=False):
        for k, agent in enumerate(figure.agents):
            curves = per_seed_curves(rows, agent, domain.env, domain.metric)
            if not curves:
                continue
            mean, half = mean_band(curves)
            x = np.arange(1, mean.size + 1)
            color = colors[k % len(colors)]
            ax.plot(x, mean, color=color, marker="." if mean.size < 30 else None,
                    label=f"{agent} ({len(curves)} seeds)")
            if half is not None:
                ax.fill_between(x, mean - half, mean + half, color=color, alpha=0.2, lw=0)
        if max_steps is not None and domain.metric == "steps":
            ax.axhline(max_steps, color="k", ls=":", lw=1)
        ax.set_title(f"{domain.env} ({'fewer' if domain.better == 'lower' else 'more'} "
                     "is better)", fontsize=10)
        ax.set_xlabel("episode")
        ax.xaxis.set_major_locator(MaxNLocator(integer=True))
        ax.set_ylabel(domain.meaning if domain.metric == "steps" else "return")
        ax.legend(fontsize=8)
    for ax in list(axes.flat)[len(domains):]:
        ax.set_visible(False)
    fig.suptitle(f"{figure.title}\n(mean over seeds, 95% t-band; dotted: the step cap)",
                 fontsize=10)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path
