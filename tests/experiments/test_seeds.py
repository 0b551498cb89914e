"""Every claim over all seeds on synthetic numbers: the bootstrap and the three verdicts,
the paired design against IDM/MOBIL, which parameters each seed is tested with, what an
archive keeps for them, and the report reading a seeds/ folder (no JAX program here)."""

import copy
import dataclasses
import json
from pathlib import Path

import numpy as np
import pytest

from optdrive.experiments import claims as C
from optdrive.experiments import seeds as S
from tests.experiments.test_claims import DENS, data, overtaking

# -- the bootstrap and the verdicts -----------------------------------------------------------


def test_an_interval_clearly_above_0_holds_below_does_not_and_straddling_is_inconclusive():
    rng = np.random.default_rng(0)
    noise = rng.normal(0.0, 0.01, 10)
    for centre, verdict in ((0.05, C.HOLDS), (-0.05, C.FAILS), (0.0, C.INCONCLUSIVE)):
        mean, ci = C.bootstrap_mean(centre + noise - noise.mean())
        assert ci[0] <= mean <= ci[1]
        assert C.judge(ci) == verdict, (centre, ci)
    assert C.judge([0.0, 0.1], strict=False) == C.HOLDS  # "a <= t" holds at t
    assert C.judge([0.0, 0.1]) == C.INCONCLUSIVE  # "a > b" does not at equality
    assert C.judge([-0.1, 0.0]) == C.FAILS
    assert C.judge([float("nan")] * 2) == C.NOT_MEASURED


def test_a_band_holds_inside_fails_outside_and_is_inconclusive_across_an_edge():
    band = (5 / 12, 7 / 12)
    assert C.judge_band([0.45, 0.55], band) == C.HOLDS
    assert C.judge_band([0.2, 0.4], band) == C.FAILS
    assert C.judge_band([0.6, 0.7], band) == C.FAILS
    assert C.judge_band([0.38, 0.45], band) == C.INCONCLUSIVE


def test_a_claim_of_parts_fails_on_any_and_holds_on_all():
    H, F, U, N = C.HOLDS, C.FAILS, C.INCONCLUSIVE, C.NOT_MEASURED
    assert C.combine([H, H]) == H
    assert C.combine([H, U]) == U
    assert C.combine([H, U, F]) == F
    assert C.combine([H, N]) == N
    assert C.combine([N, F]) == F
    assert C.combine([]) == N


def test_a_fixed_rng_gives_the_same_interval_twice_and_in_any_order():
    x = np.random.default_rng(1).normal(0.9, 0.02, 10)
    y = np.random.default_rng(2).normal(0.8, 0.05, 7)
    first = C.bootstrap_mean(x, "hybrid")
    assert C.bootstrap_mean(x, "hybrid") == first
    r = C.Resampler()
    r.apply("options", y)  # another sample drawn first changes nothing
    assert C.bootstrap_mean(x, "hybrid", r) == first
    assert C.bootstrap_mean(x, "options") != first  # another setup: another draw
    d1 = C.bootstrap_diff(x, y, ("hybrid", "options"))
    assert C.bootstrap_diff(x, y, ("hybrid", "options")) == d1
    assert d1[0] == pytest.approx(x.mean() - y.mean())
    assert d1[1][0] < d1[0] < d1[1][1]
    # percentile bootstrap, 10,000 resamples: about the normal interval of the mean
    se = x.std(ddof=0) / np.sqrt(x.size)
    assert first[1][1] - first[1][0] == pytest.approx(2 * 1.96 * se, rel=0.15)


def test_the_paired_design_removes_the_episodes_common_to_policy_and_idm():
    """IDM/MOBIL and the policy drive the same episode keys: an episode that is hard for
    one is hard for the other. Per seed the mean over the common episodes of policy - IDM
    keeps the policy's lead and drops the episodes' spread."""
    rng = np.random.default_rng(3)
    episodes = rng.normal(0.0, 0.1, 10)  # much larger than the lead
    idm = 0.8 + episodes
    lead = 0.01 + rng.normal(0.0, 0.002, 8)  # per seed
    policy = idm[None] + lead[:, None] + rng.normal(0.0, 0.001, (8, 10))
    d = C.paired_differences(policy, idm)
    np.testing.assert_allclose(d, lead, atol=0.001)
    mean, ci = C.bootstrap_mean(d)
    assert C.judge(ci) == C.HOLDS and ci[0] > 0.005
    # unpaired over the episodes the same lead is lost in their spread
    a, b = np.random.default_rng(0).integers(0, 10, (2, 10_000, 10))
    naive = C.interval(policy.mean(0)[a].mean(1) - idm[b].mean(1))
    assert C.judge(naive) == C.INCONCLUSIVE
    # an episode missing in either is not common
    policy[0, 3] = np.nan
    assert C.paired_differences(policy, idm)[0] == pytest.approx(
        np.mean(np.delete(policy[0] - idm, 3))
    )


def test_the_batched_convergence_step_is_the_paper_procedures_on_each_curve():
    rng = np.random.default_rng(4)
    steps = np.linspace(0, 5e5, 31)
    tau = rng.uniform(2e4, 4e5, (40, 1))
    curves = 0.9 - 0.3 * np.exp(-steps / tau) + rng.normal(0, 0.003, (40, 31))
    curves[-1] = steps / steps[-1]  # still rising at the end: never settles
    got = C.convergence_steps(steps, curves)
    want = [C.convergence_step(steps, [c]) for c in curves]
    np.testing.assert_array_equal(got, want)
    assert np.isnan(got).any() and np.isfinite(got).any()


# -- the claims over all seeds on synthetic seeds files ------------------------------------------
E = 4
EPISODE_EFFECT = np.array([0.0, -0.05, 0.03, 0.02])  # the same episodes for every driver
HIGH = {"continuous": 0.8, "hybrid": 0.81, "options": 0.7, "combined": 0.72}
IDM_REWARD = [0.8, 0.7, 0.6, 0.5]


def _per_episode(means):
    return (np.asarray(means, np.float64)[:, None] + EPISODE_EFFECT[None]).tolist()


def _events(times, overshoot):
    return {
        "times": list(times),
        "overshoots": [overshoot] * len(times),
        "cut": [False] * len(times),
    }


def raw_policy(setup, n=8, noise=0.003, seed=0, high=None, spread=0.0):
    """A seeds/<setup>.json as run_job writes it, with every seed near the setup's numbers
    of test_claims.data(); `spread`: a per-seed offset of the reward above the training
    range (uniform in +-spread)."""
    rng = np.random.default_rng([seed, len(setup)])
    high = HIGH[setup] if high is None else high
    falls = setup in ("continuous", "hybrid")
    out = []
    for k in range(n):
        off = rng.normal(0, noise)
        jump = rng.uniform(-spread, spread)
        reward = np.array([0.9, 0.85, high + jump, high - 0.05 + jump]) + off
        right = np.array([0.9, 0.7, 0.5, 0.4] if falls else [0.9] * 4) + rng.normal(0, 0.01)
        centre = [0.3] * 4 if setup == "continuous" else [0.02] * 4
        if setup == "continuous":
            times, shoot = rng.uniform(0.5, 6.0, 10), 0.4
        else:
            times, shoot = 5.0 + rng.normal(0, 0.05, 10), 0.0
        o = overtaking("steps" if setup in ("options", "combined") else "smooth")
        if setup == "continuous":
            o["v"] = (np.asarray(o["v"]) + 0.02 * np.sin(np.arange(300) + k)).tolist()
        out.append(
            {
                "seed": k,
                "group": k // (n // 2),
                "index": k % (n // 2),
                "selected": k == 1,
                "pick": {"episode": 28, "reward_mean": 0.9},
                "tested": {"episode": 28, "file": f"train/{setup}-g0/params/ep0028.npz"},
                "own": k != 3,
                "why": "" if k != 3 else "its own pick, episode 27, is not in the folder",
                "density": {
                    "densities": DENS,
                    "reward_mean": _per_episode(reward),
                    "right_lane_share": _per_episode(right - EPISODE_EFFECT.mean()),
                    "centre_offset": _per_episode(np.asarray(centre) - EPISODE_EFFECT.mean()),
                    "lane_changes_events": [_events(times, shoot)] + [_events([], 0.0)] * 3,
                },
                "speed_change_share": 0.5 + rng.normal(0, 0.01) if setup == "combined" else None,
                "test_collisions": 0,
                "overtaking": {"reward_mean": [0.9] * E, "lane_changes_events": _events([], 0)} | o,
            }
        )
    return {"policy": setup, "which": "selected", "tests": TESTS, "seeds": out, "check": {}}


TESTS = {
    "test_seed": 1,
    "test_densities": DENS,
    "test_episodes": E,
    "test_steps": 100,
    "overtaking_steps": 300,
}


def raw_idm():
    return {"policy": "idm", "which": "selected", "tests": TESTS,
            "density": {"reward_mean": _per_episode(IDM_REWARD)}, "check": {}}  # fmt: skip


def with_seeds(d=None, raw=None):
    d = copy.deepcopy(data() if d is None else d)
    d["sweep"] = TESTS | {"train": {"episodes": 30, "eval_episodes": 4}}
    for s in d["training"]:  # ten seeds each: hybrid tight and ahead, the others spread
        rng = np.random.default_rng(len(s))
        centre, sd = (0.85, 0.003) if s == "hybrid" else (0.8, 0.02)
        d["training"][s]["final_scores"] = (centre + rng.normal(0, sd, 10)).tolist()
    raw = raw or {s: raw_policy(s) for s in d["training"]}
    d["seeds"] = S.summarise(raw | {"idm": raw_idm()}, d)
    return d


NAMES = [f.__name__ for f in C.CHECKS]


def rows(d) -> dict:
    return dict(zip(NAMES, C.claims(d), strict=True))


def test_without_seeds_data_the_rows_are_as_before():
    for row in C.claims(data()):
        assert "uncertainty" not in row and "verdict_paper" not in row


def test_on_seeds_made_to_fit_every_claim_holds_over_all_seeds_with_its_interval():
    d = with_seeds()
    got = rows(d)
    assert {n: r["verdict"] for n, r in got.items()} == {n: C.HOLDS for n in NAMES}
    before = rows(data())
    for n, r in got.items():
        assert r["verdict_paper"] == before[n]["verdict"]  # the paper's procedure, kept
        u = r["uncertainty"]
        assert u["text"] and u["method"], n
        if n != "wall_clock":
            assert u["n_seeds"], n
    u = got["high_density_best"]["uncertainty"]
    assert u["n_seeds"] == {s: 8 for s in ("continuous", "hybrid", "options", "combined")}
    assert u["n_episodes"] == E * 2  # two test densities above the training range
    assert [p["test"] for p in u["parts"]] == [
        "continuous - options", "continuous - combined", "hybrid - options", "hybrid - combined",
    ]  # fmt: skip
    for p in u["parts"]:
        assert p["verdict"] == C.HOLDS and 0 < p["interval"][0] < p["mean"] < p["interval"][1]
    assert "bootstrap over seeds" in u["method"] and "on their own" in u["method"]
    assert "paired" in got["beats_idm"]["uncertainty"]["method"]
    assert got["no_crashes"]["uncertainty"]["upper_95"] == pytest.approx(
        3 / (4 * 8 * (len(DENS) + 1) * E)
    )
    assert "no interval" in got["wall_clock"]["uncertainty"]["why"]


def test_a_gap_inside_the_seed_spread_is_inconclusive_and_one_beyond_it_does_not_hold():
    """Hybrid's mean above the training range: options' + 0.001 with seeds spread +-0.05
    is inconclusive; well below options' it does not hold."""
    d = with_seeds()
    raw = {s: raw_policy(s) for s in d["training"]}
    raw["hybrid"] = raw_policy("hybrid", high=HIGH["options"] + 0.001, spread=0.05)
    got = rows(with_seeds(raw=raw))["high_density_best"]
    assert got["verdict"] == C.INCONCLUSIVE
    hyb = [p for p in got["uncertainty"]["parts"] if p["test"] == "hybrid - options"][0]
    assert hyb["verdict"] == C.INCONCLUSIVE and hyb["interval"][0] < 0 < hyb["interval"][1]
    raw["hybrid"] = raw_policy("hybrid", high=HIGH["options"] - 0.05)
    assert rows(with_seeds(raw=raw))["high_density_best"]["verdict"] == C.FAILS


def test_against_idm_each_pair_is_paired_over_the_common_episodes():
    d = with_seeds()
    raw = {s: raw_policy(s) for s in d["training"]}
    # options: IDM/MOBIL's reward at every density (0.8 at 1: a tie), +-0.02 per seed
    raw["options"] = raw_policy("options", noise=0.02)
    for s in raw["options"]["seeds"]:
        off = np.mean(s["density"]["reward_mean"][0]) - 0.9
        s["density"]["reward_mean"] = _per_episode(np.asarray(IDM_REWARD) + off)
    row = rows(with_seeds(raw=raw))["beats_idm"]
    assert row["verdict"] == C.INCONCLUSIVE
    parts = {p["test"]: p for p in row["uncertainty"]["parts"]}
    assert parts["options at 1"]["verdict"] == C.INCONCLUSIVE
    assert parts["continuous at 1"]["verdict"] == C.HOLDS
    assert row["uncertainty"]["n_episodes"] == E
    for s in raw["options"]["seeds"]:  # now 0.01 below it at density 5 in every seed
        s["density"]["reward_mean"][1] = (
            np.asarray(s["density"]["reward_mean"][1]) - 0.05
        ).tolist()
    row = rows(with_seeds(raw=raw))["beats_idm"]
    assert row["verdict"] == C.FAILS
    assert "options at 5" in row["uncertainty"]["text"]


def test_the_combined_share_is_judged_against_the_band_over_seeds():
    d = with_seeds()
    raw = {s: raw_policy(s) for s in d["training"]}
    for share, verdict in ((0.30, C.FAILS), (5 / 12, C.INCONCLUSIVE), (0.5, C.HOLDS)):
        for s in raw["combined"]["seeds"]:
            s["speed_change_share"] = share + 0.02 * (s["seed"] % 3 - 1)
        assert rows(with_seeds(raw=raw))["combined_speed_change"]["verdict"] == verdict, share


def test_the_summary_reads_each_seeds_choice_and_checks_the_tests():
    d = with_seeds()
    x = d["seeds"]["options"]
    assert x["n_seeds"] == 8 and x["which"] == "selected"
    s3 = x["seeds"][3]
    assert not s3["own"] and "not in the folder" in s3["why"]
    assert x["seeds"][1]["selected"]
    lc = x["seeds"][0]["lane_changes"]
    assert lc["count"] == 10
    other = copy.deepcopy(TESTS) | {"test_episodes": 5}
    raw = {s: raw_policy(s) for s in d["training"]}
    raw["options"]["tests"] = other
    with pytest.raises(ValueError, match="made on other tests"):
        with_seeds(raw=raw)


# -- which parameters each seed is tested with -----------------------------------------------------
def _sweep(episodes=6):
    from optdrive.experiments import budget_sweep

    tiny = budget_sweep("tiny")
    return dataclasses.replace(
        tiny, setups=("options",), train=tiny.train.replace(episodes=episodes)
    )


# (episode, seed 0, seed 1): the setup's pick is seed 0 at 5; seed 1's own pick is 4
EVALS = [(0, 0.1, 0.1), (1, 0.5, 0.5), (2, 0.6, 0.6), (3, 0.99, 0.99), (4, 0.8, 0.9),
         (5, 0.95, 0.7), (6, 0.85, 0.8)]  # fmt: skip


def _run_folder(tmp_path, kept=(5,)):
    """A trained tiny sweep folder on disk: eval.csv, final.npz (episode 6), params/ at
    the episodes `kept`, finished-unit markers."""
    from optdrive.train.checkpoint import save

    sw = _sweep()
    out = tmp_path / "run"
    d = out / "train" / "options-g0"
    (d / "params").mkdir(parents=True)
    (out / "sweep.json").write_text(sw.to_json())
    lines = ["episode,seed,reward_mean"]
    lines += [f"{e},{s},{r[s]}" for e, *r in EVALS for s in (0, 1)]
    (d / "eval.csv").write_text("\n".join(lines) + "\n")
    (d / "config.json").write_text("{}")
    save(d / "final.npz", {"w": np.zeros(2)}, {"episode": 6})
    for e in kept:
        save(d / "params" / f"ep{e:04d}.npz", {"w": np.full(2, e)}, {"episode": e})
    (out / "units").mkdir()
    for u in sw.units():
        (out / "units" / f"{u.name}.json").write_text(json.dumps({"unit": u.name}))
    return out, sw


def test_each_seed_is_tested_at_its_own_pick_or_says_why_not(tmp_path):
    out, sw = _run_folder(tmp_path, kept=(5,))
    got = S.seed_choices(out, sw, "options")
    assert [c["pick"]["episode"] for c in got] == [5, 4]  # 3 is before 2/3 of training
    s0, s1 = got
    assert s0["selected"] and s0["own"] and s0["why"] == ""
    assert s0["tested"] == {"episode": 5, "file": "train/options-g0/params/ep0005.npz",
                            "reward_mean": 0.95}  # fmt: skip
    # seed 1's own pick (4) is not kept: the best of its evaluations among those kept (5, 6)
    assert not s1["selected"] and not s1["own"]
    assert s1["tested"]["episode"] == 6 and s1["tested"]["file"].endswith("final.npz")
    assert "its own pick, episode 4, is not in the folder" in s1["why"]
    # with every evaluation kept (a full run directory) each seed gets its own
    out2, _ = _run_folder(tmp_path / "full", kept=range(7))
    assert [c["tested"]["episode"] for c in S.seed_choices(out2, sw, "options")] == [5, 4]
    assert all(c["own"] for c in S.seed_choices(out2, sw, "options"))
    final = S.seed_choices(out, sw, "options", "final")
    assert [c["tested"]["file"] for c in final] == ["train/options-g0/final.npz"] * 2
    assert all("--which final" in c["why"] for c in final)


def test_a_seeds_file_of_another_which_is_refused(tmp_path):
    out, _ = _run_folder(tmp_path)
    path = S.seeds_file(out, "options")
    path.parent.mkdir()
    path.write_text(json.dumps({"which": "final"}))
    assert S._done(out, "options", "final")
    with pytest.raises(ValueError, match="holds --which final"):
        S._done(out, "options", "selected")


# -- the report ------------------------------------------------------------------------------
QUICK = Path(__file__).parents[2] / "docs" / "results" / "quick" / "results.json"


def test_the_report_reads_a_seeds_folder_and_shows_the_interval_beside_the_value(tmp_path):
    from optdrive.experiments.report import _nan, redraw

    d = json.loads(QUICK.read_text())
    sw = d["sweep"]
    tests = {k: sw[k] for k in TESTS} | {"test_densities": [float(x) for x in sw["test_densities"]]}
    n_d, n_e = len(sw["test_densities"]), sw["test_episodes"]
    rng = np.random.default_rng(0)
    folder = tmp_path / "seeds"
    folder.mkdir()
    for s in d["training"]:
        doc = raw_policy("hybrid" if s == "hybrid" else s, n=4)
        for k, x in enumerate(doc["seeds"]):
            base = np.asarray(d["tests"][s]["density"]["reward_mean"]["mean"], np.float64)
            rew = base[:, None] + rng.normal(0, 0.01, (n_d, n_e))
            x["density"] = {
                "densities": tests["test_densities"],
                "reward_mean": rew.tolist(),
                "right_lane_share": rng.uniform(0, 1, (n_d, n_e)).tolist(),
                "centre_offset": rng.uniform(0, 0.1, (n_d, n_e)).tolist(),
                "lane_changes_events": [_events([5.0, 5.1], 0.0)] * n_d,
            }
            x["selected"] = k == 0
        doc["tests"] = tests
        doc["check"] = {"against": "results.json", "max_abs_diff": 0.0, "equal": True, "seed": 0}
        (folder / f"{s}.json").write_text(json.dumps(doc))
    idm = {"policy": "idm", "which": "selected", "tests": tests, "check": {"max_abs_diff": 0.0},
           "density": {"reward_mean": np.tile(np.asarray(d["tests"]["idm"]["density"]
                       ["reward_mean"]["mean"])[:, None], (1, n_e)).tolist()}}  # fmt: skip
    (folder / "idm.json").write_text(json.dumps(idm))
    (tmp_path / "results.json").write_text(json.dumps(d))

    got = redraw(tmp_path)
    before = C.claims(_nan(copy.deepcopy(d)))
    assert set(got["seeds"]) == {*d["training"], "idm"}
    assert all(got["seeds"][s]["n_seeds"] == 4 for s in d["training"])
    for row, old in zip(got["claims"], before, strict=True):
        assert row["verdict_paper"] == old["verdict"] and row["measured"] == old["measured"]
        assert row["verdict"] in (C.HOLDS, C.FAILS, C.INCONCLUSIVE, C.NOT_MEASURED)
        assert "uncertainty" in row
    md = (tmp_path / "report.md").read_text()
    assert "| verdict over all seeds |" in md and "## Every seed" in md
    for row in got["claims"]:  # the interval beside the value, both verdicts
        u = row["uncertainty"]["text"]
        assert f"| {row['measured']} | {row['verdict_paper']} | {u}" in md
    assert "its own pick, episode 27, is not in the folder" in md
    assert "the same as its test unit's" in md
    page = (tmp_path / "report.html").read_text()
    assert "verdict over all seeds" in page and "Every seed" in page
    # kept in results.json: a redraw without the seeds/ folder gives the same rows
    for p in folder.iterdir():
        p.unlink()
    folder.rmdir()
    again = redraw(tmp_path)
    assert again["claims"] == got["claims"] and again["seeds"] == got["seeds"]


def test_the_command_needs_a_trained_sweep_folder(tmp_path, capsys):
    from optdrive import cli

    with pytest.raises(SystemExit) as e:
        cli.main(["test-seeds", str(tmp_path)])
    assert e.value.code == 2
    assert "no sweep here (sweep.json missing)" in capsys.readouterr().err
    out, _ = _run_folder(tmp_path)
    (out / "train" / "options-g0" / "final.npz").unlink()
    with pytest.raises(ValueError, match="no final.npz"):
        S.run_test_seeds(out)


def test_compact_keeps_float32_values_and_everything_else():
    from optdrive.experiments.seeds import compact

    xs = np.random.default_rng(0).normal(0, 100, 1000).astype(np.float32)
    doc = {"a": [*map(float, xs), 3, "s", True, None], "b": {"c": (1e-12 / 3, 12345.678901234)}}
    got = compact(doc)
    np.testing.assert_array_equal(np.float32(got["a"][:1000]), xs)  # float32 read back exactly
    assert got["a"][1000:] == [3, "s", True, None] and isinstance(got["a"][1000], int)
    assert got["b"]["c"] == [pytest.approx(1e-12 / 3, rel=1e-8), 12345.6789]
    assert len(json.dumps(got)) < len(json.dumps(doc))
