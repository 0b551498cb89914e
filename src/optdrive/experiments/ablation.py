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
from optdrive.runtime.files import read_json


@dataclass(frozen=True)
class Variant:
    name: str
    changes: dict
    """Overrides fields -> values (an empty dict: the budget as it is); its "setups" also
    says which setups the tables show."""
    says: str
    source: str = ""
    """A finished run to read instead of running this variant (a folder relative to the
    ablation's output folder, e.g. another ablation's variant); '' runs it into
    OUT/<name>."""

    def folder(self, out: Path) -> Path:
        return Path(out) / (self.source or self.name)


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
            "hybrid",
            {"setups": ("hybrid",)},
            "the baseline: hybrid at today's settings, read from ablation_choices/ours (the "
            "same budget, traffic and test episodes; no test at 24)",
            source="../ablation_choices/ours",
        ),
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
        Variant(
            "cruise",
            {"setups": ("cruise",), "test_densities": BEYOND_DENSITIES},
            "cruise: hybrid whose continuous part is a target speed (reached at up to 2 "
            "m/s^2, then held) and whose master must pick a lane change between the lanes, "
            "trained in 3-8 vehicles / km / lane",
        ),
        Variant(
            "cruise_dense",
            {"setups": ("cruise",), "density_max": 16.0, "test_densities": BEYOND_DENSITIES},
            "cruise trained in 3-16 vehicles / km / lane: with the density lever",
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
    keep = [i for i, v in enumerate(vs) if (v.name in only or not only) and not v.source]
    vs, sweeps = [vs[i] for i in keep], [sweeps[i] for i in keep]  # borrowed ones are read
    cache = None if compile_cache == "none" else compile_cache
    for v, sweep in zip(vs, sweeps, strict=True):
        echo(f"ablation {name}: variant {v.name} ({v.says})")
        folder = v.folder(out)
        reproduce(sweep, folder, "local", None, workers, echo, cache, False, allow_code_change)
        own = str(folder.resolve() / ".jax_cache") if cache == "" else cache  # the sweep's
        run_test_seeds(folder, workers, "selected", own, echo)
        redraw(folder)
    return write(out, name, budget, base)


def read_tested(folder: Path) -> dict:
    """folder/results.json of a reproduction with its per-seed tests (`optdrive
    test-seeds`); a ValueError that names the missing step otherwise."""
    path = Path(folder) / "results.json"
    if not path.exists():
        raise ValueError(f"{path}: not found; run `optdrive reproduce` into {folder}")
    data = read_json(path)
    if "seeds" not in data:
        raise ValueError(f"{path}: no per-seed tests; run `optdrive test-seeds {folder}`")
    return data


def write(out: Path, name: str, budget: str, base: Overrides) -> dict:
    """out/results.json and out/report.md from the variants' finished folders."""
    from optdrive.train.checkpoint import atomic_write_text

    out = Path(out)
    found, missing = [], []
    for v in variants(name):
        path = v.folder(out) / "results.json"
        if not path.exists():
            missing.append(v.name)
            continue
        found.append((v, read_tested(path.parent)))
    if not found:
        raise ValueError(
            f"{out}: no variant of {name!r} has finished; run `optdrive ablate {name}`"
        )
    # the margins compare across variants over the densities every variant was tested at
    common = sorted(set.intersection(*(set(d["sweep"]["test_densities"]) for _, d in found)))
    rows = [summarise(v, d, common) for v, d in found]
    given = {k: x for k, x in dataclasses.asdict(base).items() if x is not None}
    result = {"ablation": name, "budget": budget, "flags": given, "variants": rows}
    result["common_densities"] = common
    result["missing"] = missing  # variants not run yet (`optdrive ablate NAME --only ...`)
    atomic_write_text(out / "results.json", json.dumps(result, indent=1) + "\n")
    atomic_write_text(out / "report.md", render(result))
    return result


def margins(data: dict, setups=None, over=None) -> dict:
    """Per setup (of `setups`, default all the run trained): its margin over IDM/MOBIL (mean
    over the densities `over`, default all it was tested at, and at each test density),
    mean over seeds with a 95 % interval, paired on the common episode keys."""
    from optdrive.experiments.claims import Resampler, bootstrap_mean

    seeds = data["seeds"]
    dens = [float(x) for x in data["sweep"]["test_densities"]]
    cols = [dens.index(float(x)) for x in (dens if over is None else over)]
    idm = np.asarray(seeds[IDM]["reward_mean"], np.float64)  # (densities,)
    r, res = Resampler(), {}
    for setup in setups or data["sweep"]["setups"]:
        per = np.asarray([s["density"]["reward_mean"] for s in seeds[setup]["seeds"]]) - idm
        mean, ci = bootstrap_mean(per[:, cols].mean(axis=1), setup, r)
        by = [bootstrap_mean(per[:, i], setup, r) for i in range(per.shape[1])]
        res[setup] = {
            "mean": mean,
            "interval": ci,
            "over": [dens[i] for i in cols],
            "n_seeds": len(per),
            "densities": dens,
            "by_density": [{"mean": m, "interval": c} for m, c in by],
            "seeds_above_idm": [int((per[:, i] > 0).sum()) for i in range(per.shape[1])],
        }
    return res


def driving(data: dict, setups) -> dict:
    """Per setup, over all its seeds' tests: the lane-change time (s; mean and std pooled
    over every change at the test densities, cut ones included) and the RMS jerk on the
    overtaking benchmark (m/s^3, mean over seeds with a 95 % interval)."""
    from optdrive.experiments.claims import Resampler, bootstrap_mean

    r, res = Resampler(), {}
    for setup in setups:
        per = data["seeds"][setup]["seeds"]
        n = sum(s["lane_changes"]["count"] for s in per)
        total = sum(s["lane_changes"]["sum"] for s in per)
        sq = sum(s["lane_changes"]["sumsq"] for s in per)
        mean = total / n if n else None  # None: no lane change in any test
        std = float(np.sqrt(max(sq / n - mean**2, 0.0))) if n else None
        jerk, ci = bootstrap_mean(np.asarray([s["overtaking"]["rms_jerk"] for s in per]), setup, r)
        over = [s["lane_changes"]["overshoot_max"] for s in per]
        res[setup] = {
            "lane_change_time": {"mean": mean, "std": std, "n": n},
            "overshoot_max": max((x for x in over if x is not None), default=None),
            "rms_jerk": {"mean": jerk, "interval": ci},
        }
    return res


def summarise(v: Variant, data: dict, common=None) -> dict:
    """One variant's row: its settings, claim rows (as its results.json has them), margins
    over IDM/MOBIL (over the `common` densities of the variants compared), lane changes
    and jerk over its seeds, and whether each selected policy changed lanes on the
    overtaking benchmark (mean lane changes per episode)."""
    tests = data["tests"]
    setups = list(v.changes.get("setups", data["sweep"]["setups"]))
    return {
        "name": v.name,
        "says": v.says,
        "changes": v.changes,
        "folder": v.source or v.name,
        "traffic": data["sweep"]["train"]["traffic"],
        "keep_right_rule": data["sweep"]["train"]["env"]["keep_right_rule"],
        "densities": data["sweep"]["test_densities"],
        "train_densities": [data["train_density_min"], data["train_density_max"]],
        "claims": data["claims"],
        "margin_over_idm": margins(data, setups, common),
        "driving": driving(data, setups),
        "overtaking_lane_changes": {
            s: tests[s]["overtaking"]["metrics"]["lane_changes"]["mean"]
            for s in tests
            if s in (*setups, IDM)
        },
    }


def _lc(lc) -> str:
    if not lc["n"]:
        return "none"
    return f"{lc['mean']:.2f} +- {lc['std']:.2f} ({lc['n']})"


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
    out += [f"- **{m}**: not found (missing from the tables)." for m in result["missing"]]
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
    common = result["common_densities"]
    at = sorted(d for d in {d for v in vs for d in v["densities"]} if d >= 12.0)  # the dense
    out += [
        "",
        "## Margin over IDM/MOBIL",
        "",
        "Mean test reward of policy - IDM/MOBIL, mean over seeds [95 % interval]: IDM/MOBIL "
        "drives the same episodes under the variant's reward and traffic, so the margin "
        "compares across variants where the reward itself does not. 'Over' is the mean over "
        f"the densities every variant was tested at ({', '.join(f'{d:g}' for d in common)}); "
        "the last column counts the seeds above IDM/MOBIL at each density the variant was "
        "tested at. Lane-change time: mean and std over every change of every seed at the "
        "test densities, cut ones included; RMS jerk on the overtaking benchmark, mean over "
        "seeds.",
        "",
        "| setup | variant | trained at | over | "
        + " | ".join(f"at {d:g}" for d in at)
        + " | seeds above IDM/MOBIL | lane change (s) | RMS jerk (m/s^3) |",
        "|---|---|---|---|" + "---|" * len(at) + "---|---|---|",
    ]
    setups = list(dict.fromkeys(s for v in vs for s in v["margin_over_idm"]))
    for s in setups:
        for v in vs:
            if s not in v["margin_over_idm"]:
                continue
            m, drv = v["margin_over_idm"][s], v["driving"][s]
            cells = []
            for d in at:
                i = m["densities"].index(d) if d in m["densities"] else None
                cells.append(_ci(m["by_density"][i]) if i is not None else "-")
            above = " / ".join(
                f"{k}@{d:g}" for k, d in zip(m["seeds_above_idm"], m["densities"], strict=True)
            )
            lc, j = drv["lane_change_time"], drv["rms_jerk"]
            lo, hi = v["train_densities"]
            out.append(
                f"| {s} | {v['name']} | {lo:g}-{hi:g} | {_ci(m)} | " + " | ".join(cells)
                + f" | {above} of {m['n_seeds']} | {_lc(lc)} | {j['mean']:.1f} "
                f"[{j['interval'][0]:.1f}, {j['interval'][1]:.1f}] |"
            )  # fmt: skip
    pols = list(dict.fromkeys(p for v in vs for p in v["overtaking_lane_changes"]))
    out += [
        "",
        "## Overtaking benchmark",
        "",
        "Lane changes per episode of each selected policy (0: it stayed behind the slower "
        "vehicle; 2: out and back).",
        "",
        "| variant | " + " | ".join(pols) + " |",
        "|---|" + "---|" * len(pols),
    ]
    for v in vs:
        lc = v["overtaking_lane_changes"]
        cells = [f"{lc[p]:g}" if p in lc else "-" for p in pols]
        out.append(f"| {v['name']} | " + " | ".join(cells) + " |")
    return "\n".join(out) + "\n"
