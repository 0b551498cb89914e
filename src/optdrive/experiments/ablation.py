"""`optdrive ablate`: the whole protocol under named variants of its settings, side by side.

An ablation is a tuple of variants, each a set of `optdrive reproduce` flags (Overrides)
over one budget. Every variant runs the protocol into OUT/<variant> (resumable, as
`reproduce`), has every seed tested (`test-seeds`) and its report redrawn with the
intervals over seeds. OUT/results.json then holds each variant's claim rows as its own
results.json has them, and OUT/report.md puts their verdicts side by side with the one
score that stays comparable when a variant changes the reward or the traffic: each setup's
margin over IDM/MOBIL, which drives the same test episodes under the same reward in each
variant (per seed: mean over the densities of policy - IDM/MOBIL on the same episode keys;
percentile bootstrap over seeds, experiments.claims).
"""

from __future__ import annotations

import dataclasses
import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from optdrive.experiments.config import IDM, Overrides


@dataclass(frozen=True)
class Variant:
    name: str
    changes: dict
    """Overrides fields -> values (an empty dict: the budget as it is)."""
    says: str


BEYOND_DENSITIES = (1.0, 3.0, 5.0, 8.0, 12.0, 16.0, 24.0)
"""The paper's test densities and one beyond every training range (vehicles / km / lane)."""

ABLATIONS: dict[str, tuple[Variant, ...]] = {
    # the two choices the paper leaves open that were set after a run revealed their
    # effect (experiments.choices): at their plain defaults against today's values
    "choices": (
        Variant(
            "ours",
            {},
            "today's values: the 'varied' traffic mix and keep_right_rule = 1 ('keep right "
            "unless overtaking')",
        ),
        Variant(
            "plain",
            {"traffic": "mixed", "keep_right_rule": 0.0},
            "both at the simulator's plain defaults: the 'mixed' traffic and "
            "keep_right_rule = 0 (the penalty from the lateral position alone)",
        ),
    ),
    # issue 41's levers for a driver beyond the paper's four, each on its own, then
    # together; the baseline is hybrid in choices/ours (same budget, traffic and test
    # episodes). Each adds a test density never trained on (24 veh/km/lane).
    "levers": (
        Variant(
            "dense",
            {"setups": ("hybrid",), "density_max": 16.0, "test_densities": BEYOND_DENSITIES},
            "hybrid trained in traffic of 3-16 vehicles / km / lane (the tests' range) instead "
            "of 3-8",
        ),
        Variant(
            "interrupt",
            {"setups": ("flex",), "test_densities": BEYOND_DENSITIES},
            "flex: hybrid with interrupting lateral options and a deliberation cost, trained "
            "in 3-8 vehicles / km / lane",
        ),
        Variant(
            "flex_dense",
            {"setups": ("flex",), "density_max": 16.0, "test_densities": BEYOND_DENSITIES},
            "flex trained in 3-16 vehicles / km / lane: both levers",
        ),
    ),
}


def variants(name: str) -> tuple[Variant, ...]:
    if name not in ABLATIONS:
        raise ValueError(f"ablation={name!r}: one of {sorted(ABLATIONS)}")
    return ABLATIONS[name]


def variant_overrides(base: Overrides, variant: Variant) -> Overrides:
    """`base` (the flags given for every variant) with the variant's changes; a flag given
    that the variant sets is refused (the variant would silently overrule it)."""
    clash = [k for k in variant.changes if getattr(base, k) is not None]
    if clash:
        raise ValueError(f"{', '.join(clash)}: set by the ablation's variant {variant.name!r}")
    return dataclasses.replace(base, **variant.changes)


def run(
    name: str, out: Path, budget: str, base: Overrides, workers: int = 0,
    compile_cache: str = "", echo=print, allow_code_change: bool = False,
    only: tuple[str, ...] = (),
) -> dict:  # fmt: skip
    """Run (or resume) every variant of ablation `name` (or those named in `only`) into
    out/<variant>, test every seed, redraw each report, then write out/results.json and
    out/report.md over the variants whose folders are finished."""
    from optdrive.experiments import budget_sweep
    from optdrive.experiments.report import redraw
    from optdrive.experiments.seeds import run_test_seeds
    from optdrive.experiments.sweep import reproduce

    out = Path(out)
    vs = variants(name)
    unknown = sorted(set(only) - {v.name for v in vs})
    if unknown:
        raise ValueError(f"only={unknown}: not variants of {name!r} ({[v.name for v in vs]})")
    sweeps = [variant_overrides(base, v).apply(budget_sweep(budget)) for v in vs]  # all checked
    if only:
        keep = [i for i, v in enumerate(vs) if v.name in only]
        vs, sweeps = [vs[i] for i in keep], [sweeps[i] for i in keep]
    cache = None if compile_cache == "none" else compile_cache
    for v, sweep in zip(vs, sweeps, strict=True):
        echo(f"ablation {name}: variant {v.name} ({v.says})")
        folder = out / v.name
        reproduce(sweep, folder, "local", None, workers, echo, cache, False, allow_code_change)
        own = str(folder.resolve() / ".jax_cache") if cache == "" else cache  # the sweep's
        run_test_seeds(folder, workers, "selected", own, echo)
        redraw(folder)
    return write(out, name, budget, base)


def write(out: Path, name: str, budget: str, base: Overrides) -> dict:
    """out/results.json and out/report.md from the variants' finished folders."""
    from optdrive.train.checkpoint import atomic_write_text

    out = Path(out)
    rows, missing = [], []
    for v in variants(name):
        path = out / v.name / "results.json"
        if not path.exists():
            missing.append(v.name)
            continue
        data = json.loads(path.read_text())
        if "seeds" not in data:
            raise ValueError(f"{path}: no per-seed tests; run `optdrive test-seeds {path.parent}`")
        rows.append(summarise(v, data))
    given = {k: x for k, x in dataclasses.asdict(base).items() if x is not None}
    if not rows:
        raise ValueError(
            f"{out}: no variant of {name!r} has finished; run `optdrive ablate {name}`"
        )
    result = {"ablation": name, "budget": budget, "flags": given, "variants": rows}
    result["missing"] = missing  # variants not run yet (`optdrive ablate NAME --only ...`)
    atomic_write_text(out / "results.json", json.dumps(result, indent=1) + "\n")
    atomic_write_text(out / "report.md", render(result))
    return result


def margins(data: dict) -> dict:
    """Per setup: its margin over IDM/MOBIL (mean over the test densities, and at each),
    mean over seeds with a 95 % interval, paired on the common episode keys."""
    from optdrive.experiments.claims import Resampler, bootstrap_mean

    seeds = data["seeds"]
    idm = np.asarray(seeds[IDM]["reward_mean"], np.float64)  # (densities,)
    r, res = Resampler(), {}
    for setup in data["sweep"]["setups"]:
        per = np.asarray([s["density"]["reward_mean"] for s in seeds[setup]["seeds"]]) - idm
        mean, ci = bootstrap_mean(per.mean(axis=1), setup, r)
        by = [bootstrap_mean(per[:, i], setup, r) for i in range(per.shape[1])]
        res[setup] = {
            "mean": mean,
            "interval": ci,
            "n_seeds": len(per),
            "by_density": [{"mean": m, "interval": c} for m, c in by],
            "seeds_above_idm": [int((per[:, i] > 0).sum()) for i in range(per.shape[1])],
        }
    return res


def summarise(v: Variant, data: dict) -> dict:
    """One variant's row: its settings, claim rows (as its results.json has them), margins
    over IDM/MOBIL and whether each selected policy changed lanes on the overtaking
    benchmark (mean lane changes per episode)."""
    tests = data["tests"]
    return {
        "name": v.name,
        "says": v.says,
        "changes": v.changes,
        "folder": v.name,
        "traffic": data["sweep"]["train"]["traffic"],
        "keep_right_rule": data["sweep"]["train"]["env"]["keep_right_rule"],
        "densities": data["sweep"]["test_densities"],
        "claims": data["claims"],
        "margin_over_idm": margins(data),
        "overtaking_lane_changes": {
            s: tests[s]["overtaking"]["metrics"]["lane_changes"]["mean"] for s in tests
        },
    }


def _ci(m) -> str:
    lo, hi = m["interval"]
    return f"{m['mean']:+.3f} [{lo:+.3f}, {hi:+.3f}]"


def render(result: dict) -> str:
    vs = result["variants"]
    names = [v["name"] for v in vs]
    flags = " ".join(f"--{k.replace('_', '-')} {x}" for k, x in result["flags"].items())
    title = f"{result['budget']} budget" + (f", {flags}" if flags else "")
    out = [
        f"# Ablation '{result['ablation']}' ({title})",
        "",
        "Each variant ran the whole protocol (`optdrive reproduce`, its folder below) and had "
        "every seed tested (`optdrive test-seeds`); made by `optdrive ablate "
        f"{result['ablation']} --budget {result['budget']}{' ' + flags if flags else ''}`.",
        "",
    ]
    out += [f"- **{v['name']}** (`{v['folder']}/`): {v['says']}." for v in vs]
    out += [f"- **{m}**: not run yet (missing from the tables)." for m in result["missing"]]
    out += [""]
    out += [
        "## Claims",
        "",
        "Per variant: the verdict of the paper's procedure (the selected policy per setup) / "
        "the verdict over all seeds (95 % intervals; each folder's report.md has the values).",
        "",
        "| claim | " + " | ".join(names) + " |",
        "|---|" + "---|" * len(vs),
    ]
    for i, c in enumerate(vs[0]["claims"]):
        cells = [f"{v['claims'][i]['verdict_paper']} / {v['claims'][i]['verdict']}" for v in vs]
        out.append(f"| {c['claim']} | " + " | ".join(cells) + " |")
    dens = vs[0]["densities"]
    out += [
        "",
        "## Margin over IDM/MOBIL",
        "",
        "Mean test reward of policy - IDM/MOBIL, mean over seeds [95 % interval]: IDM/MOBIL "
        "drives the same episodes under the variant's reward and traffic, so the margin "
        "compares across variants where the reward itself does not. Last column: seeds "
        f"above IDM/MOBIL at each density ({', '.join(f'{d:g}' for d in dens)}).",
        "",
        "| setup | variant | over the densities | at " + f"{dens[-1]:g} | seeds above IDM/MOBIL |",
        "|---|---|---|---|---|",
    ]
    for s in vs[0]["margin_over_idm"]:
        for v in vs:
            m = v["margin_over_idm"][s]
            above = " / ".join(str(k) for k in m["seeds_above_idm"])
            row = f"| {s} | {v['name']} | {_ci(m)} | {_ci(m['by_density'][-1])} |"
            out.append(f"{row} {above} of {m['n_seeds']} |")
    out += [
        "",
        "## Overtaking benchmark",
        "",
        "Lane changes per episode of each selected policy (0: it stayed behind the slower "
        "vehicle; 2: out and back).",
        "",
        "| variant | " + " | ".join(vs[0]["overtaking_lane_changes"]) + " |",
        "|---|" + "---|" * len(vs[0]["overtaking_lane_changes"]),
    ]
    for v in vs:
        cells = [f"{x:g}" for x in v["overtaking_lane_changes"].values()]
        out.append(f"| {v['name']} | " + " | ".join(cells) + " |")
    return "\n".join(out) + "\n"
