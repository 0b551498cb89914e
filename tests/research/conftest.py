"""A sweep folder with test traces, for the research scripts that read them."""

import pytest

from optdrive.experiments import IDM, Unit, budget_sweep
from optdrive.experiments.sweep import check_sweep_file
from optdrive.experiments.units import run_unit


@pytest.fixture(scope="session")
def idm_test_sweep(tmp_path_factory):
    """A folder of the tiny budget's sweep whose IDM/MOBIL test unit ran: sweep.json and
    tests/idm.npz (2 densities x 2 episodes x 30 steps), as `optdrive reproduce` leaves
    them (compiles the overtaking and density rollouts of the continuous mode)."""
    out = tmp_path_factory.mktemp("sweep")
    sw = budget_sweep("tiny")
    check_sweep_file(out, sw)  # writes sweep.json
    run_unit(str(out), sw.to_dict(), Unit("test", IDM))
    return out
