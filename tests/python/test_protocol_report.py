"""validation/protocol.py, the report's section on the reference's own protocol: its schedule and
cell-size arithmetic, and the budget check, on synthetic runs and on the committed runs."""
import math
import os

import pytest

from conftest import SOURCE_DIR
from test_report import report  # noqa: F401 (the fixture)

RUNS = os.path.join(SOURCE_DIR, "validation", "runs")


@pytest.fixture(scope="module")
def proto(report):  # noqa: F811
    return report.importSibling("protocol")


def test_planned_increments_and_cell_size(proto):
    spec = {"rho0": 0.115, "rho1": 0.115 * 1.04 ** 38, "increment": 0.04}
    assert proto.plannedIncrements(spec) == 38
    assert proto.plannedIncrements(dict(spec, rho1=0.115 * 1.04 ** 37.5)) == 38
    # V = pi D^3 (3 alpha - 1)/12 N_F / rho, by hand for alpha = 100, N_F = 750 at rho = 0.046
    assert proto.cellOverLength(100, 750, 0.046) == pytest.approx((math.pi * 299 / 12 * 750 / 0.046) ** (1 / 3) / 100)
    assert proto.cellOverLength(100, 750, 0.046) == pytest.approx(1.08, abs=0.005)  # the report's 1.08 L


SPEC = {"steps": 2000000, "freeStop": 1e-10}


def _row(k, steps, early=False, z=0.0, residual=1e-6):
    return {"increment": k, "steps": steps, "early_stop": early, "contacts_per_fiber": z, "residual": residual}


def _trace(*ends):
    return {k: [{"step": 0}, {"step": 1000}, {"step": end}] for k, end in enumerate(ends, 1)}


def test_budget_check_accepts_the_protocol_and_names_each_departure(proto):
    kept = {"spec": SPEC, "rows": [_row(1, 1250000, True, 0.0, 4e-11), _row(2, 2000000, z=3.1),
                                   _row(3, 1000000, True, 0.0, 0.0)]}  # exactly zero forces
    assert proto.budgetCheck(kept, _trace(1250000, 2000000, 1000000)) == (1, 2, [])
    broken = {"spec": SPEC, "rows": [_row(1, 1250000, True, 0.0, 2e-10),  # residual above freeStop
                                     _row(2, 800000, True, 0.5, 1e-11),  # contacts left
                                     _row(3, 1999999),  # a short budget
                                     _row(4, 2000000)]}  # no trace
    full, early, problems = proto.budgetCheck(broken, _trace(1250000, 800000, 1999999))
    assert (full, early) == (1, 2)
    assert [p.split(":")[0] for p in problems] == ["increment 1", "increment 2", "increment 3", "increment 4"]
    assert "1999999 steps, not 2000000" in problems[2] and "is missing" in problems[3]
    cut = proto.budgetCheck({"spec": SPEC, "rows": [_row(1, 2000000)]}, _trace(1000000))[2]
    assert cut == ["increment 1: its trace runs over steps 0-1000000"]


def test_the_committed_protocol_runs_keep_the_budget(report, proto):  # noqa: F811
    """Every finished increment of every committed run under the protocol: 2e6 steps, or an early
    stop exactly relaxed, and its whole trace (issue 26's definition of the runs)."""
    runsMod = report.importRuns()
    checked = 0
    for spec in runsMod.campaign():
        d = os.path.join(RUNS, spec["name"])
        if not (spec.get("freeStop") and spec["relax"] == "quench" and os.path.exists(os.path.join(d, "compress.csv"))):
            continue
        rows = [r for r in report.readCsv(os.path.join(d, "compress.csv")) if r["phase"] == "load"]
        full, early, problems = proto.budgetCheck({"spec": spec, "rows": rows},
                                                  proto.readTrace(os.path.join(d, "trace.csv")))
        assert problems == [] and full + early == len(rows), spec["name"]
        checked += 1
    assert checked >= 5
