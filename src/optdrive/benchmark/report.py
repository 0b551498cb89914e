"""A score as a table (text) and as a scorecard figure (matplotlib)."""

from __future__ import annotations

from pathlib import Path

COLUMNS = (
    # (figure, header, width, format)
    ("reward", "reward [95% CI]", 24, None),
    ("collisions", "crash", 5, "d"),
    ("intervention_rate", "interv", 7, "%"),
    ("dv_change_mean", "|dv|", 6, ".3f"),
    ("dd_change_mean", "|dd|", 6, ".3f"),
    ("lane_changes_per_km", "lc/km", 6, ".2f"),
    ("lane_change_time_s", "lc_s", 5, ".1f"),
    ("jerk_rms", "jerk", 6, ".2f"),
    ("speed_mean", "v_m/s", 6, ".2f"),
    ("right_lane_share", "right", 6, ".2f"),
    ("centre_offset", "offset", 6, ".3f"),
)


def _cell(f: dict, key: str, width: int, fmt: str | None) -> str:
    if key == "reward":
        lo, hi = f["reward_ci"]
        ci = "" if lo is None else f" [{lo:.3f}, {hi:.3f}]"
        return f"{f['reward_mean']:.4f}{ci}".ljust(width)
    v = f.get(key)
    if v is None:
        return "-".rjust(width)
    if fmt == "%":
        return f"{100 * v:.1f}%".rjust(width)
    return format(v, fmt).rjust(width)


def _row(label: str, f: dict, first: int) -> str:
    return label.ljust(first) + " " + " ".join(_cell(f, *c[0:1], *c[2:]) for c in COLUMNS)


def table(result: dict) -> str:
    """The score's per-task and overall figures, then the reference drivers' overall rows."""
    first = max(14, *(len(n) for n in result["tasks"]))
    header = (
        "task".ljust(first)
        + " "
        + " ".join(h.ljust(w) if k == "reward" else h.rjust(w) for k, h, w, _ in COLUMNS)
    )
    a = result["agent"]
    safety = "on" if result["safety_layer"] else "OFF (raw collision rate)"
    lines = [
        f"{a['name']} ({a['kind']}, mode {a['mode']}) on suite {result['suite']} "
        f"(version {result['suite_version']}, {result['fingerprint']}), safety layer "
        f"{safety}, {result['wall_s']:.0f} s",
        header,
    ]
    for name, f in result["tasks"].items():
        lines.append(_row(name, f, first))
    lines.append(_row("overall", result["overall"], first))
    o = result["overall"]
    lines.append(
        f"{o['collisions']} collisions in {o['steps']:,} steps "
        f"({o['collisions_per_1000_steps']:.3f} per 1000 steps), {o['lane_changes']} lane "
        f"changes over {o['distance_km']:.0f} km, {o['bound_violations']} bound violations"
    )
    ref = result.get("reference")
    if ref:
        lines.append("")
        stale = f"; STALE for {ref['stale']}" if ref["stale"] else ""
        lines.append(
            f"reference drivers (overall over these tasks; scorecard version "
            f"{ref['suite_version']}, commit {ref['commit']}, safety layer "
            f"{'on' if ref['safety_layer'] else 'off'}{stale}):"
        )
        lines.append("driver".ljust(first) + header[first:])
        for d, r in ref["drivers"].items():
            lines.append(_row(d, r["overall"], first))
    return "\n".join(lines)


def figure(result: dict, path) -> Path:
    """A scorecard figure: reward per task with its interval beside the reference
    drivers', and the collisions, intervention rate and mean speed per task."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    names = list(result["tasks"])
    x = np.arange(len(names))
    ref = (result.get("reference") or {}).get("drivers", {})
    fig, axes = plt.subplots(4, 1, figsize=(max(8, 0.7 * len(names) + 3), 11), sharex=True)
    me = result["agent"]["name"]

    def series(key, tasks):
        return np.array([np.nan if tasks[n][key] is None else tasks[n][key] for n in names])

    ax = axes[0]
    for i, (d, r) in enumerate(ref.items()):
        ax.plot(x + 0.06 * (i - len(ref) / 2), series("reward_mean", r["tasks"]), "o",
                ms=4, alpha=0.7, label=d)  # fmt: skip
    m = series("reward_mean", result["tasks"])
    ci = np.array([result["tasks"][n]["reward_ci"] for n in names], dtype=float)
    ax.errorbar(x, m, yerr=np.abs(ci.T - m), fmt="k*", ms=9, capsize=3, label=me)
    ax.set_ylabel("mean reward / step\n(95% CI)")
    ax.legend(fontsize=7, ncol=3)
    width = 0.8 / (len(ref) + 1)
    for ax, key, label in (
        (axes[1], "collisions", "ego collisions"),
        (axes[2], "intervention_rate", "intervention rate"),
        (axes[3], "speed_mean", "mean speed (m/s)"),
    ):
        rows = [(d, r["tasks"]) for d, r in ref.items()] + [(me, result["tasks"])]
        for i, (d, tasks) in enumerate(rows):
            ax.bar(x + width * (i - len(rows) / 2 + 0.5), series(key, tasks), width,
                   label=d, color="k" if d == me else None)  # fmt: skip
        ax.set_ylabel(label)
        ax.set_ylim(bottom=0.0, top=None if ax.get_ylim()[1] > 0.5 else 1.0)
    axes[-1].set_xticks(x, names, rotation=45, ha="right")
    fig.suptitle(
        f"optdrive score: {me} on suite {result['suite']} (version {result['suite_version']})"
    )
    fig.tight_layout()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


__all__ = ["figure", "table"]
