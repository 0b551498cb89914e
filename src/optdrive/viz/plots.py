"""The report's figures (PNG) from plain data: lists of numbers keyed by setup / policy.

Every function draws one figure, writes it atomically and returns the data it drew, read
back from the figure's artists ({panel: {label: [y...]}}), so a report can show that its
numbers and its figures agree.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from optdrive.runtime.files import atomic_path

COLORS = {
    "continuous": "tab:blue",
    "options": "tab:orange",
    "combined": "tab:green",
    "hybrid": "tab:red",
    "flex": "tab:purple",
    "cruise": "tab:brown",
    "idm": "tab:gray",
}


def color(label: str):
    """A policy's colour: 'hybrid (shipped)' is drawn as hybrid."""
    return COLORS.get(label, COLORS.get(label.split(" ")[0]))


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _save(fig, path, rect=(0, 0, 1, 1)) -> Path:
    fig.tight_layout(rect=rect)
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    with atomic_path(path, ".png") as tmp:
        fig.savefig(tmp, dpi=110, bbox_inches="tight", format="png")
    _plt().close(fig)
    return path


def _lines(ax) -> dict:
    return {ln.get_label(): [float(y) for y in ln.get_ydata()] for ln in ax.get_lines()}


def _band(ax, x, series: dict, label: str, band=("min", "max")):
    c = color(label)
    ax.plot(x, series["mean"], label=label, color=c)
    lo, hi = band
    if lo in series and hi in series:
        ax.fill_between(x, series[lo], series[hi], color=c, alpha=0.2, lw=0)


def training_curves(
    curves: dict,
    path,
    x_key: str,
    xlabel: str,
    ylabel: str = "evaluation reward per step",
    title: str | None = None,
) -> dict:
    """curves: {setup: {x_key: [K], 'mean': [K], 'min': [K], 'max': [K]}}: the mean over
    seeds and the band of the seeds' min to max; title: above the axes (e.g. what a
    smoothing does to the curves)."""
    plt = _plt()
    fig, ax = plt.subplots(figsize=(7, 4))
    for setup, c in curves.items():
        _band(ax, c[x_key], c, setup)
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    if title:
        ax.set_title(title, fontsize=9)
    ax.grid(alpha=0.3)
    ax.legend()
    drawn = {"reward": _lines(ax)}
    _save(fig, path)
    return drawn


def overtaking(traces: dict, path) -> dict:
    """traces: {policy: {'t': [T] (s), 'd': [T] (m), 'v': [T] (m/s)}} of one episode each."""
    plt = _plt()
    fig, (a1, a2) = plt.subplots(2, 1, figsize=(7, 6), sharex=True)
    for policy, tr in traces.items():
        a1.plot(tr["t"], tr["d"], label=policy, color=color(policy))
        a2.plot(tr["t"], tr["v"], label=policy, color=color(policy))
    a1.set_ylabel("lateral position d (m)")
    a2.set_ylabel("speed (m/s)")
    a2.set_xlabel("time (s)")
    for a in (a1, a2):
        a.grid(alpha=0.3)
    a1.legend(ncol=3, fontsize=8)
    drawn = {"d": _lines(a1), "v": _lines(a2)}
    _save(fig, path)
    return drawn


TRAIN_RANGE_LABEL = "training densities"
TRAIN_RANGE_COLOR = "#f3ebbd"  # pale yellow: apart from every policy's colour and band


def against_density(
    data: dict, metrics: dict, path, train_range=None, band=("min", "max"),
    band_label: str = "lowest to highest episode",
) -> dict:  # fmt: skip
    """data: {policy: {'densities': [D], metric: {'mean', *band: [D]}}};
    metrics: {panel: axis label} (the panel draws the metric of that name for every
    policy) or {panel: (metric, axis label, policies)} (that metric for those policies
    only, e.g. a scale of their own). One panel each, the mean with the band between the
    two keys of `band` (none where a series lacks them), which the legend calls
    `band_label`; train_range (lo, hi): the training densities, shaded on every panel."""
    plt = _plt()
    n = len(metrics)
    cols = 2
    rows = (n + cols - 1) // cols
    fig, axes = plt.subplots(rows, cols, figsize=(10, 3 * rows), squeeze=False)
    drawn = {}
    for ax, (panel, spec) in zip(axes.ravel(), metrics.items(), strict=False):
        metric, label, only = (panel, spec, None) if isinstance(spec, str) else spec
        if train_range is not None:
            ax.axvspan(
                *train_range, color=TRAIN_RANGE_COLOR, lw=0, zorder=0, label=TRAIN_RANGE_LABEL
            )
        for policy, d in data.items():
            if only is None or policy in only:
                _band(ax, d["densities"], d[metric], policy, band)
        ax.set_xlabel("traffic density (vehicles / km / lane)")
        ax.set_ylabel(label)
        ax.grid(alpha=0.3)
        drawn[panel] = _lines(ax)
    for ax in axes.ravel()[n:]:
        ax.axis("off")
    handles, labels = axes[0, 0].get_legend_handles_labels()
    fig.legend(
        handles,
        labels,
        loc="upper center",
        ncol=len(labels),
        fontsize=9,
        title=f"line: mean over the test episodes; band: {band_label}",
        title_fontsize=9,
    )
    _save(fig, path, rect=(0, 0, 1, 0.93))
    return drawn


def bars(values: dict, path, ylabel: str, groups: dict | None = None) -> dict:
    """values: {label: number}, or with groups: {policy: {category: number}} as grouped bars."""
    plt = _plt()
    fig, ax = plt.subplots(figsize=(7, 3.5))
    drawn = {}
    if groups is None:
        labels = list(values)
        heights = [float(values[k]) for k in labels]
        ax.bar(labels, heights, color=[color(k) or "tab:purple" for k in labels])
        drawn["bars"] = dict(zip(labels, heights, strict=True))
    else:
        cats = list(groups)
        width = 0.8 / max(len(values), 1)
        for i, (policy, shares) in enumerate(values.items()):
            h = [float(shares.get(c, 0.0)) for c in cats]
            ax.bar(np.arange(len(cats)) + i * width, h, width, label=policy, color=color(policy))
            drawn[policy] = dict(zip(cats, h, strict=True))
        ax.set_xticks(np.arange(len(cats)) + 0.4 - width / 2, [groups[c] for c in cats])
        ax.legend(fontsize=8)
    ax.set_ylabel(ylabel)
    ax.grid(alpha=0.3, axis="y")
    _save(fig, path)
    return drawn


def slot_bars(values: dict, path, ylabel: str) -> dict:
    """values: {policy: {panel: {category: number}}}: one panel per panel name (e.g. an
    option slot), grouped bars per category and policy; a policy without a panel is left
    out of it. Returns {panel: {policy: {category: number}}}."""
    plt = _plt()
    panels = list(dict.fromkeys(p for v in values.values() for p in v))
    fig, axes = plt.subplots(
        1, len(panels), figsize=(4.2 * len(panels), 3.5), squeeze=False, sharey=True
    )
    drawn = {}
    for ax, panel in zip(axes[0], panels, strict=True):
        cats = list(dict.fromkeys(c for v in values.values() for c in v.get(panel, {})))
        have = {p: v[panel] for p, v in values.items() if panel in v}
        width = 0.8 / max(len(have), 1)
        drawn[panel] = {}
        for i, (policy, shares) in enumerate(have.items()):
            h = [float(shares.get(c, 0.0)) for c in cats]
            ax.bar(np.arange(len(cats)) + i * width, h, width, label=policy, color=color(policy))
            drawn[panel][policy] = dict(zip(cats, h, strict=True))
        ax.set_xticks(np.arange(len(cats)) + 0.4 - width / 2, cats, fontsize=8)
        ax.set_title(panel, fontsize=9)
        ax.grid(alpha=0.3, axis="y")
    axes[0, 0].set_ylabel(ylabel)
    axes[0, 0].legend(fontsize=8)
    _save(fig, path)
    return drawn
