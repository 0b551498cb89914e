"""research.keep_right_rescore on a sweep's test traces."""

import numpy as np
import pytest

from optdrive.experiments.units import load_traces
from research.keep_right_rescore import main


@pytest.mark.slow  # the sweep fixture compiles the IDM/MOBIL test unit's rollouts
def test_under_its_own_rule_the_rescore_is_the_reward_the_tests_recorded(idm_test_sweep, capsys):
    rows = main([str(idm_test_sweep)])
    assert [(r["driver"], r["rule"]) for r in rows] == [("idm", 0.0), ("idm", 1.0)]
    tr = load_traces(idm_test_sweep / "tests" / "idm.npz")["density"]
    recorded = np.asarray(tr.reward, np.float64).mean(-1).mean(-1)  # (D,)
    own = next(r for r in rows if r["rule"] == r["trained_rule"])
    np.testing.assert_allclose(list(own["reward"].values()), recorded, atol=1e-5)
    # rule 1 waives the right-lane penalty where the right lane is closed: never less
    r0, r1 = (np.array(list(r["reward"].values())) for r in rows)
    assert (r1 >= r0 - 1e-9).all()
    table = capsys.readouterr().out.splitlines()
    assert len(table) == 4 and table[2].startswith(f"| {idm_test_sweep.name} (1) | idm | 0 |")
