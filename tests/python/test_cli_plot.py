"""compress.png (yadefiber.compress.plotCompression) and the transition criteria it draws, and
the module's docstring examples (unit tests, under a second each but the doctest)."""
import doctest
import os

import pytest

from yadefiber import compress as C


def row(k, rho, z, conv, stable, phase="load", p=None, zStart=None):
    return dict(increment=k, density=rho, contacts_per_fiber=z, contacts_start=z if zStart is None else zStart,
                converged=conv, stable=stable, phase=phase, energy_per_fiber=(rho - 0.2) ** 2 if z else 0.0,
                pressure=p if p is not None else (1e-4 * z), residual=1e-6, steps=10)


def record():
    """Loading through the transition, stress control, then unloading to free fibers."""
    rows = [row(1, 0.20, 0.0, True, False, zStart=0.5),     # converged, free: contacts removed
            row(2, 0.22, 0.4, False, False),                  # free, budget spent
            row(3, 0.24, 3.0, False, False, zStart=5.0),      # unsettled: contacts lost
            row(4, 0.26, 8.0, False, True),                   # stable
            row(5, 0.28, 9.0, True, True),                    # converged, entangled
            row(6, 0.30, 9.5, True, True, phase="stress"),
            row(7, 0.29, 9.2, True, True, phase="stress"),
            row(8, 0.25, 2.0, True, True, phase="unload"),
            row(9, 0.21, 0.0, True, True, phase="unload", p=0.0)]  # free at z = 0 on unloading
    return rows


def test_relaxation_states_say_what_the_relaxation_reached():
    assert [C.relaxationState(r) for r in record()] == ["converged", "free", "unsettled", "stable", "converged",
                                                        "converged", "converged", "converged", "converged"]
    # a free state at z = 0 that spent its budget is 'free', never 'stable', whatever its stable flag
    assert C.relaxationState(row(1, 0.2, 0.0, False, True)) == "free"


def test_plot_draws_every_phase_state_and_criterion(tmp_path):
    rows = record()
    tr = C.detectTransition(rows)
    summary = {"transition": tr, "alpha": 20, "n_fibers": 400, "parameters": {"KS": 1.0, "KB": 1.0, "KI": 1.0}}
    path = str(tmp_path / "compress.png")
    drawn = C.plotCompression(path, rows, summary)
    assert os.path.getsize(path) > 10000 and open(path, "rb").read(8) == b"\x89PNG\r\n\x1a\n"
    assert drawn["phases"] == {"load": 5, "stress": 2, "unload": 2}
    assert drawn["states"] == {"converged": 6, "free": 1, "unsettled": 1, "stable": 1}
    assert set(drawn["criteria"]) == set(tr) - {"primary"}
    assert drawn["criteria"]["reference"] == 0.26  # the first stable increment with z >= 1
    assert os.listdir(str(tmp_path)) == ["compress.png"]


def test_no_criterion_reports_a_caging_number_of_zero(tmp_path):
    # a run that never reaches the transition: relaxed states with pressure but no contacts
    rows = [row(k + 1, 0.1 + 0.02 * k, 0.0, True, True, p=1e-5) for k in range(8)]
    tr = C.detectTransition(rows)
    assert all(v is None for v in tr.values()), tr
    drawn = C.plotCompression(str(tmp_path / "c.png"), rows, {"transition": tr, "alpha": 10, "n_fibers": 30,
                                                             "parameters": {}})
    assert set(drawn["criteria"].values()) == {None}
    # the pressure criterion skips a pressure without contacts and picks the first with contacts
    rows[5]["contacts_per_fiber"] = 0.2
    assert C.detectTransition(rows)["pressure"]["increment"] == 6
    # the energy fit whose rho_c falls where z = 0 reports none
    rows = [row(k + 1, 0.1 + 0.02 * k, 0.0 if k < 5 else 2.0 * k, True, True) for k in range(10)]
    for r in rows:
        r["energy_per_fiber"] = max(r["density"] - 0.12, 0) ** 2 if r["contacts_per_fiber"] else 0.0
    assert C.energyScalingTransition(rows)["caging_number"] == 0.0  # rho_c = 0.12, among the free rows
    assert C.detectTransition(rows)["energy"] is None


def test_module_docstring_examples_run_as_written():
    failures, tried = doctest.testmod(C, optionflags=doctest.ELLIPSIS)
    assert tried >= 5 and failures == 0
