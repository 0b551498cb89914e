"""Beyond the paper (issue 41): a new setup's reproduction judged beside the paper's.

`judge(run, paper)` reads a finished, seed-tested reproduction of a setup beyond the
paper's four (`optdrive reproduce --setups cruise ... --out RUN`, `optdrive test-seeds
RUN`) and the paper's reproduction, checks both tested IDM/MOBIL on the same episodes
(its test rewards agree at every common density), and writes into RUN/results.json

  best_setup   the setup whose selected policy has the highest mean test reward over the
               common densities, among the paper's four and the run's own;
  beyond       per setup of the run, each criterion of the issue with its value and verdict:
    idm_every_density   the selected policy's test reward >= IDM/MOBIL's at every density
    above_paper         its mean over the densities > each paper setup's selected policy's
    seeds_above_idm     at least 7 of its seeds above IDM/MOBIL at 12 and at 16
    no_collisions       no ego collision in training, evaluation or tests (the claim row)
    lane_change_time    every change pooled over its seeds, cut ones included: mean in
                        5 +- 0.5 s, std <= 0.5 s
    overshoot           at most 0.1 m over every change of every seed
    jerk                the selected policy's RMS jerk on the overtaking benchmark <= the
                        paper's selected continuous policy's
and RUN/beyond.md, the same as a table.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from optdrive.experiments.ablation import driving, margins, read_tested
from optdrive.runtime.files import atomic_write_text

IDM = "idm"
DENSE = (12.0, 16.0)
"""Densities at which most seeds must beat IDM/MOBIL (vehicles / km / lane)."""
SEEDS_ABOVE = 7
"""Seeds (of 10) that must beat IDM/MOBIL at each of DENSE."""
LANE_CHANGE = (5.0, 0.5, 0.5)
"""Lane-change time: target (s), tolerance of the mean (s), largest std (s)."""
OVERSHOOT = 0.1
"""Largest lateral overshoot of a lane change (m)."""


def _selected(data: dict, setup: str, dens: list[float]) -> np.ndarray:
    """The selected policy's mean test reward at each of `dens` (densities,)."""
    d = data["tests"][setup]["density"]
    have = [float(x) for x in d["densities"]]
    return np.asarray([d["reward_mean"]["mean"][have.index(x)] for x in dens], np.float64)


def _selected_jerk(data: dict, setup: str) -> float:
    (s,) = [s for s in data["seeds"][setup]["seeds"] if s["selected"]]
    return float(s["overtaking"]["rms_jerk"])


def _verdict(ok: bool) -> str:
    return "holds" if ok else "does not hold"


def judge(run: Path, paper: Path) -> dict:
    """Judge every setup of the reproduction in `run` beside the paper's in `paper`; write
    run/results.json's "best_setup" and "beyond" and run/beyond.md. Returns both."""
    run, paper = Path(run), Path(paper)
    ours, theirs = read_tested(run), read_tested(paper)
    new = [s for s in ours["sweep"]["setups"] if s not in theirs["sweep"]["setups"]]
    if not new:
        raise ValueError(f"{run}: trains no setup beyond {paper}'s {theirs['sweep']['setups']}")
    dens = [float(x) for x in theirs["sweep"]["test_densities"]]
    missing = sorted(set(dens) - {float(x) for x in ours["sweep"]["test_densities"]})
    if missing:
        raise ValueError(f"{run}: not tested at the paper's densities {missing}")
    idm = _selected(ours, IDM, dens)
    gap = float(np.abs(idm - _selected(theirs, IDM, dens)).max())
    if gap > 1e-6:  # the rewards are float32 means: equal episodes agree far below this
        raise ValueError(
            f"{run} and {paper}: IDM/MOBIL's test rewards differ by up to {gap:.2e}, so the "
            "two ran different test episodes (test_seed, test_episodes, test_steps or the "
            "traffic) and their policies cannot be compared"
        )
    means = {s: float(_selected(theirs, s, dens).mean()) for s in theirs["sweep"]["setups"]}
    means.update({s: float(_selected(ours, s, dens).mean()) for s in new})
    best = max(means, key=means.get)
    cont = "continuous"
    jerk_ref = _selected_jerk(theirs, cont) if cont in theirs["seeds"] else None
    marg, drv = margins(ours, new, dens), driving(ours, new)
    claim = {c["claim"]: c for c in ours["claims"]}["No crashes in training and evaluation"]
    judged = {}
    for s in new:
        r = _selected(ours, s, dens)
        m = marg[s]
        above = {d: m["seeds_above_idm"][m["densities"].index(d)] for d in DENSE}
        lc, over = drv[s]["lane_change_time"], drv[s]["overshoot_max"]
        t, tol, sd = LANE_CHANGE
        lc_ok = bool(lc["n"]) and abs(lc["mean"] - t) <= tol and lc["std"] <= sd
        jerk = _selected_jerk(ours, s)
        judged[s] = {
            "idm_every_density": {
                "margins": dict(zip(map(str, dens), (r - idm).tolist(), strict=True)),
                "verdict": _verdict(bool((r >= idm).all())),
            },
            "above_paper": {
                "mean": means[s],
                "paper": {p: means[p] for p in theirs["sweep"]["setups"]},
                "verdict": _verdict(all(means[s] > means[p] for p in theirs["sweep"]["setups"])),
            },
            "seeds_above_idm": {
                "at": {str(d): k for d, k in above.items()},
                "of": m["n_seeds"],
                "verdict": _verdict(all(k >= SEEDS_ABOVE for k in above.values())),
            },
            "no_collisions": {"measured": claim["measured"], "verdict": claim["verdict"]},
            "lane_change_time": {**lc, "verdict": _verdict(lc_ok)},
            "overshoot": {"max": over, "verdict": _verdict(over is not None and over <= OVERSHOOT)},
            "jerk": {
                "selected": jerk,
                "continuous": jerk_ref,
                "verdict": _verdict(jerk_ref is not None and jerk <= jerk_ref),
            },
        }
    result = {
        "best_setup": best,
        "beyond": {
            "paper": str(paper),
            "densities": dens,
            "means": means,
            "idm": idm.tolist(),
            "idm_max_abs_diff": gap,
            "setups": judged,
        },
    }
    ours.update(result)  # keep whatever else results.json has
    atomic_write_text(run / "results.json", json.dumps(ours, indent=1) + "\n")
    atomic_write_text(run / "beyond.md", render(result))
    return result


def render(result: dict) -> str:
    b = result["beyond"]
    dens = ", ".join(f"{d:g}" for d in b["densities"])
    out = [
        "# Beyond the paper",
        "",
        f"Mean test reward of each selected policy over the densities {dens} (vehicles / km / "
        f"lane), the paper's from `{b['paper']}`, on the same episodes (IDM/MOBIL's rewards "
        f"agree to {b['idm_max_abs_diff']:.1e}): best **{result['best_setup']}**.",
        "",
        "| setup | mean |",
        "|---|---|",
    ]
    out += [f"| {s} | {m:.4f} |" for s, m in sorted(b["means"].items(), key=lambda x: -x[1])]
    for s, j in b["setups"].items():
        lc = j["lane_change_time"]
        lct = f"{lc['mean']:.2f} +- {lc['std']:.2f} s ({lc['n']})" if lc["n"] else "none"
        marg = ", ".join(
            f"{float(d):g}: {m:+.4f}" for d, m in j["idm_every_density"]["margins"].items()
        )
        seeds = ", ".join(f"{k} at {float(d):g}" for d, k in j["seeds_above_idm"]["at"].items())
        ref = j["jerk"]["continuous"]
        rows = [
            ("at least IDM/MOBIL at every density", marg, j["idm_every_density"]),
            ("above each paper setup on the mean", f"{j['above_paper']['mean']:.4f}",
             j["above_paper"]),
            (f"at least {SEEDS_ABOVE} seeds above IDM/MOBIL at 12 and 16",
             f"{seeds} of {j['seeds_above_idm']['of']}", j["seeds_above_idm"]),
            ("no collisions", j["no_collisions"]["measured"], j["no_collisions"]),
            ("lane changes 5 +- 0.5 s (std <= 0.5 s), cut ones included", lct, lc),
            (f"overshoot <= {OVERSHOOT} m", f"{j['overshoot']['max']}", j["overshoot"]),
            ("RMS jerk (overtaking) <= continuous's",
             f"{j['jerk']['selected']:.2f} against {ref:.2f} m/s^3" if ref is not None else "-",
             j["jerk"]),
        ]  # fmt: skip
        out += ["", f"## {s}", "", "| criterion | measured | verdict |", "|---|---|---|"]
        out += [f"| {c} | {m} | {v['verdict']} |" for c, m, v in rows]
    return "\n".join(out) + "\n"
