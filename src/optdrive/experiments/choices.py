"""The choices the paper leaves open, as data: what the paper says, ours, why, and when.

One record per choice: `paper` quotes the paper's LaTeX source verbatim ("[...]" joins
sentences) or starts with "silent" where it gives nothing; `ours` is the paper budget's
value in words, with "{v}" where the report puts the run's own value (read from
results.json's sweep by `value`, so a run at other settings shows its own); `decided` is
"before" or "after" a run revealed the choice's effect, and `run` names that run (or
the commit that set it before any run; the result folders named that have left
docs/results are in git at 02a35a6). The history is in docs/results/README.md and git
(`git log -S<field> -- src`). The report shows the table (`choices(data)`).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

BEFORE, AFTER = "before", "after"
FIELDS = ("name", "paper", "ours", "why", "decided", "run")


@dataclass(frozen=True)
class Choice:
    name: str
    paper: str
    ours: str
    """Our value in words; "{v}" is replaced by the run's value (`value`)."""
    why: str
    decided: str
    """BEFORE or AFTER a run revealed what the choice does."""
    run: str
    """The run that revealed it (AFTER), or what set it before any run (BEFORE)."""
    value: Callable[[dict], str]
    """The run's value, in words, from results.json's sweep (KeyError if not recorded)."""


def _train(sw, part, key):
    return sw["train"][part][key]


def _densities(sw) -> str:
    return f"{_train(sw, 'env', 'density_min'):g} to {_train(sw, 'env', 'density_max'):g}"


def _exploration(sw) -> str:
    a = sw["train"]["agent"]
    steps = f"{a['explore_decay_steps']:.0e}".replace("e+0", "e")
    return (
        f"epsilon {a['eps_start']:g} -> {a['eps_end']:g} and sigma {a['sigma_start']:g} -> "
        f"{a['sigma_end']:g} over {steps}"
    )


def _overtaking(sw) -> str:
    n, dt = sw["overtaking_steps"], sw["train"]["sim"]["dt"]
    return f"{n} steps of {dt:g} s ({n * dt:g} s), {sw['test_episodes']} episodes"


def _traffic(sw) -> str:
    from optdrive.sim.config import TRAFFIC_MIXES

    name = sw["train"]["traffic"]
    env = sw["train"]["env"] | TRAFFIC_MIXES[name]
    return (
        f"'{name}': the rule-based slow drivers want {-env['rule_slow_hi']:g}-"
        f"{-env['rule_slow_lo']:g} m/s below the limit, a share of {env['rule_frac_min']:g}-"
        f"{env['rule_frac_max']:g} of the drivers rule-based"
    )


def _road(sw) -> str:
    from optdrive.sim.road import ROAD_PRESETS

    name, sim = sw["train"]["sim"]["road"], sw["train"]["sim"]
    segs = ROAD_PRESETS[name]
    parts = sorted({f"{n:g} m straights" for n, k in segs if k == 0})
    parts += sorted({f"arcs of R = {1 / abs(k):g} m" for _, k in segs if k != 0})
    return (
        f"'{name}': a closed loop of {' and '.join(parts)}, "
        f"{sum(n for n, _ in segs):.0f} m in all, {sim['n_lanes']} lanes of "
        f"{sim['lane_width']:g} m"
    )


CHOICES = (
    Choice(
        name="training traffic density",
        paper=r"The baseline policy over continuous actions and policy over hybrid options "
        r"seem to outperform the other policies at higher traffic densities (more "
        r"congestion), not seen during training.",
        ours="{v} vehicles / km / lane, drawn uniformly at each reset",
        why="The paper gives no numbers; its test sentence needs test densities above the "
        "training range. Light to moderate traffic, so that 12 and 16 lie above it. "
        "density_range/ trained options and combined at 3 to 12 (paper budget, 3 seeds): "
        "options did not gain at 12 or 16, combined did; the range was kept, since the "
        "protocol trains below the densities it tests.",
        decided=BEFORE,
        run="set with the training code (f9df99e, 2026-12-13) before any run; "
        "density_range/ (2026-12-23, after paper_rule0/; both in git at 02a35a6) measured "
        "3 to 12 later",
        value=_densities,
    ),
    Choice(
        name="test densities",
        paper=r"Finally, the best performing policies for each configuration are also "
        r"extensively tested under various traffic conditions, ranging from very calm to "
        r"dense traffic scenarios, and compared with a conservative baseline policy "
        r"following IDM and MOBIL.",
        ours="{v} vehicles / km / lane",
        why="Very calm (1) to dense (16, twice the training maximum), with the training "
        "range's ends and two densities above it. Density 1 lies below the training range, "
        "so it was not seen in training either; the claims read 'not seen during training' "
        "as the paper's 'higher traffic densities', those above the range.",
        decided=BEFORE,
        run="the sweep's first version (117263a, 2026-12-13), before any test",
        value=lambda sw: ", ".join(f"{x:g}" for x in sw["test_densities"]),
    ),
    Choice(
        name="traffic mix",
        paper=r"Various vehicles are randomly distributed along the different available "
        r"lanes and are assigned different target velocities at initialization.",
        ours="{v} (the simulator's own mix, 'mixed': 2-5 m/s below the limit)",
        why="The paper gives no speed distribution. Under the reward, following beats the "
        "middle lane only behind a leader more than about 4.2 m/s below the limit, so with "
        "2-5 m/s a slower leader was rarely worth overtaking and the option policies did "
        "not overtake. Chosen to make them overtake.",
        decided=AFTER,
        run="diagnosis/ and diagnosis_traffic/ (runs/exp17: options, 3 seeds x 200 "
        "episodes, mixed against varied) and runs/exp17c (3 seeds x 1e6 steps after the "
        "lane-change fix); the default since 840882b (2026-12-18); the folders are in git "
        "at 02a35a6; what it buys, both choices at their defaults against ours at 10 seeds "
        "x 100 episodes: docs/results/ablation_choices/ (`optdrive ablate choices`)",
        value=_traffic,
    ),
    Choice(
        name="keep-right penalty",
        paper=r"In order of appearance, these components give a penalty for insufficient "
        r"following distance ($\rc{F}$), inappropriate speed ($\rc{V}$), drifting from lane "
        r"center ($\rc{C}$) and not keeping right ($\rc{R}$).",
        ours="keep_right_rule = {v} (1: 'keep right unless overtaking', no penalty while the "
        "lane to the right is closed by a vehicle within 2 s ahead or behind; 0: the "
        "lateral position alone, on every step off the right lane)",
        why="The paper names the penalty and gives no shape. Under the position-only shape "
        "a pass pays the penalty from its first step off the right lane to its last, more "
        "discounted return than the speed it gains, so the learned option policies stayed "
        "behind slower cars. Chosen to make them overtake; weights and thresholds are the "
        "paper's.",
        decided=AFTER,
        run="paper_rule0/ (the full protocol under 0), diagnosis_blocked/ and "
        "keep_right_rule/ (runs/kr0, runs/kr1: options, 3 seeds x 100 episodes, side by "
        "side); the default since 52fecbb (2026-12-22); the folders are in git at 02a35a6; "
        "what it buys: docs/results/ablation_choices/ (`optdrive ablate choices`)",
        value=lambda sw: f"{_train(sw, 'env', 'keep_right_rule'):g}",
    ),
    Choice(
        name="exploration schedule",
        paper=r"The $\epsilon$ and $\sigma$ parameters trade off the amount of exploration "
        r"versus exploitation of the learned policy, and are typically attenuated throughout "
        r"the training process.",
        ours="{v} environment steps per seed after the warm-up, linearly",
        why="The paper gives no schedule; no reason beyond 'ours' was recorded. 2e5 steps "
        "is also where the paper dates the convergence of continuous and hybrid, so the "
        "convergence row partly measures this schedule.",
        decided=BEFORE,
        run="set with the learners (413b70d, 2026-12-13) before any run; never changed",
        value=_exploration,
    ),
    Choice(
        name="smoothness weight lambda_s",
        paper=r"silent: Algorithm 3 weighs the smoothness term by $\lambda_\mathrm{s}$; "
        r"Table 2 gives no value",
        ours="{v}",
        why="STD3's smoothness regulariser (continuous, and the hybrid actor) weighed like "
        "the actor loss; not tuned.",
        decided=BEFORE,
        run="set with the learners (413b70d, 2026-12-13) before any run; never changed",
        value=lambda sw: f"{_train(sw, 'agent', 'smooth_lambda'):g}",
    ),
    Choice(
        name="overtaking benchmark",
        paper=r"\figref{fig:overtaking} shows the observed driving behaviour for the simple "
        r"scenario of overtaking one slower vehicle in front of the ego vehicle.",
        ours="{v}: the ego at the speed limit in the rightmost lane, 80 m behind one "
        "vehicle keeping 20 m/s",
        why="The paper gives no speeds, gap or length. 40 s leaves time to close the 80 m "
        "gap at 10 m/s, change lanes (about 5 s), pass and return.",
        decided=BEFORE,
        run="the scenario with the simulator (e5e73ef), its length with the sweep's first "
        "version (117263a, 2026-12-13), before any run",
        value=_overtaking,
    ),
    Choice(
        name="the benchmark's slower vehicle",
        paper=r"\figref{fig:overtaking} shows the observed driving behaviour for the simple "
        r"scenario of overtaking one slower vehicle in front of the ego vehicle.",
        ours="a rule-based slow driver that keeps its lane",
        why="An IDM/MOBIL driver there yielded to the approaching ego by moving left, so "
        "nobody had to overtake.",
        decided=AFTER,
        run="the first sweep's benchmark (117263a); changed in ddb825e (2026-12-13)",
        value=lambda sw: "a rule-based slow driver that keeps its lane",
    ),
    Choice(
        name="road",
        paper=r"A three lane highway with both straight and curved segments is considered "
        r"for all experiments.",
        ours="{v}",
        why="The paper's simulator is proprietary and its road not given. A closed loop "
        "keeps the density of an episode constant; 'hwsim' (two 398 m straights, R = 100 m) "
        "is the other curved preset.",
        decided=BEFORE,
        run="the simulator's first version (e5e73ef, 2026-12-13), before any run",
        value=_road,
    ),
)


def choices(data: dict) -> list[dict]:
    """The table: {name, paper, ours, why, decided, run} per choice, `ours` with the run's
    own value; where it differs from the paper budget's, that is said, and where the
    results.json does not record it, the paper budget's value is shown and that is said."""
    from optdrive.experiments.config import budget_sweep

    paper = budget_sweep("paper").to_dict()
    mine = data.get("sweep", {})
    out = []
    for c in CHOICES:
        default = c.value(paper)
        try:
            v = c.value(mine)
        except (KeyError, TypeError):
            v = None
        if v is None:
            ours = c.ours.format(v=default) + " (the paper budget's; not recorded in this run)"
        elif v != default:
            budget = data.get("budget", "this")
            ours = c.ours.format(v=v) + f" (this {budget} run; the paper budget: {default})"
        else:
            ours = c.ours.format(v=v)
        row = {k: getattr(c, k) for k in FIELDS if k != "ours"} | {"ours": ours}
        out.append({k: row[k] for k in FIELDS})
    return out
