"""Parameter sweeps: every combination runs in its own process, locally or on a Dask cluster; one
folder per run, a summary table and figure; a failing run is a row, not the end of the sweep."""

import csv

import numpy as np
import pytest

from orchestrator.cli import main
from orchestrator.errors import ScenarioError
from orchestrator.sweep import combinations, parse_grid, sweep
from tests.figure_facts import assert_readable, recorded_figures
from tests.test_run import system_text

FORCE = "peak:device.tool.f[3]"


def read_summary(folder):
    with open(folder / "summary.csv") as f:
        return list(csv.DictReader(f))


def test_grid_entries_multiply_and_names_in_one_entry_share_values():
    axes = parse_grid(["coarse.E,fine0.E=3e3,8e3", "fine0.nu=0.3,0.45"])
    points = combinations(axes)
    assert len(points) == 4
    assert all(p["coarse.E"] == p["fine0.E"] for p in points)
    assert {(p["coarse.E"], p["fine0.nu"]) for p in points} == {(3e3, 0.3), (3e3, 0.45), (8e3, 0.3), (8e3, 0.45)}
    with pytest.raises(ScenarioError, match="expected 'unit.parameter"):
        parse_grid(["E=3e3"])
    with pytest.raises(ScenarioError, match="not a finite number"):
        parse_grid(["coarse.E=nan"])


def test_local_sweep_runs_every_point_and_a_failure_is_a_row(tiny, tmp_path, capsys):
    path = tmp_path / "system.toml"
    path.write_text(system_text(tiny, 0.01, 0.8))
    out = tmp_path / "sweep"
    # nu = 0.5 is impossible: that run fails, the others go on
    with recorded_figures() as seen:
        rc = main(["sweep", str(path), "--grid", "coarse.E,fine0.E=3e3,8e3", "--grid", "fine0.nu=0.3,0.5",
                   "--workers", "2", "--out", str(out)])
    assert rc == 0 and "4 runs" in capsys.readouterr().out
    # its figure as a reader sees it (tests/figure_facts.py): the swept parameters and the metric with their
    # units on the axes, a legend for the other axis's lines, beside them
    facts = seen["summary.png"]
    assert_readable("summary.png", facts)
    (panel,) = facts["panels"]
    assert panel["labels"][0] == "coarse.E, fine0.E (Pa)" and panel["labels"][1].endswith("(N)"), panel
    assert facts["legends"]
    rows = read_summary(out)
    assert [r["run"] for r in rows] == ["run_000", "run_001", "run_002", "run_003"]
    failed = [r for r in rows if r["status"] != "ok"]
    assert [r["fine0.nu"] for r in failed] == ["0.5", "0.5"] and "Poisson" in failed[0]["status"]
    ok = {float(r["coarse.E"]): float(r[FORCE]) for r in rows if r["status"] == "ok"}
    assert ok[8e3] < ok[3e3] < 0  # a stiffer body pushes back harder on the same press (down: the sign kept)
    assert (out / "summary.png").stat().st_size > 0
    from orchestrator.sweep import most_varied

    assert most_varied([{k: float(v) for k, v in r.items() if k.startswith("peak:")} for r in rows
                        if r["status"] == "ok"]) == FORCE  # the figure shows what the grid changed
    assert (out / "run_000" / "run" / "signals.csv").is_file() and (out / "run_000" / "description.toml").is_file()


def test_sweep_on_a_dask_cluster_gives_the_local_results(tiny, tmp_path):
    from dask.distributed import LocalCluster

    path = tmp_path / "system.toml"
    path.write_text(system_text(tiny, 0.01, 0.8))
    local = sweep(path, ["coarse.E,fine0.E=3e3,8e3"], out=tmp_path / "local", workers=1, progress=lambda *_: None)
    with LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None) as cluster:
        remote = sweep(path, ["coarse.E,fine0.E=3e3,8e3"], out=tmp_path / "dask", scheduler=cluster.scheduler_address,
                       progress=lambda *_: None)
    a, b = read_summary(local), read_summary(remote)
    assert [r["status"] for r in b] == ["ok", "ok"]
    # the same runs, wherever they ran: to rounding, as Dask's workers run BLAS on one thread (the fine
    # mesh's dense inverse then sums in another order)
    np.testing.assert_allclose([float(r[FORCE]) for r in a], [float(r[FORCE]) for r in b], rtol=1e-12, atol=0)


def test_a_body_grid_reaches_every_unit_and_plot_redraws_the_summary(tiny, tmp_path, capsys):
    path = tmp_path / "system.toml"
    path.write_text(system_text(tiny, 0.01, 0.8))
    out = tmp_path / "sweep"
    assert main(["sweep", str(path), "--grid", "body.E=3e3,8e3", "--workers", "2", "--out", str(out)]) == 0
    rows = read_summary(out)
    assert [r["status"] for r in rows] == ["ok", "ok"]
    assert float(rows[1][FORCE]) < float(rows[0][FORCE]) < 0  # the whole body stiffer, not one unit
    import json

    units = json.loads((out / "sweep.json").read_text())["units"]
    assert units["body.E"] == "Pa" and units["device.tool.f"] == "N"  # the figure's axes say them
    (out / "summary.png").unlink()
    capsys.readouterr()
    assert main(["plot", str(out)]) == 0
    assert f"wrote {out / 'summary.png'}" in capsys.readouterr().out and (out / "summary.png").stat().st_size > 0


def test_the_summary_keeps_the_sign_ignores_round_off_and_labels_its_axes_with_units(tmp_path):
    from orchestrator.sweep import Axis, most_varied, signal_summary, summary_labels

    (tmp_path / "signals.csv").write_text("time,f[3],x[1]\n0,0.0,0.035\n0.1,-0.3,0.04\n0.2,0.1,0.065\n")
    got = signal_summary(tmp_path / "signals.csv")
    assert got["peak:f[3]"] == -0.3 and got["peak:x[1]"] == 0.065 and got["range:x[1]"] == pytest.approx(0.03)
    # a resultant's y-component is round-off beside its z-component: its spread relative to itself is the
    # largest, but it is not what the grid moved
    rows = [{"peak:F[2]": 1e-16, "peak:F[3]": -0.050, "peak:E": 1e-3},
            {"peak:F[2]": -2e-16, "peak:F[3]": -0.080, "peak:E": 1e-3 * (1 + 1e-12)}]
    assert most_varied(rows) == "peak:F[3]"
    assert most_varied([{"peak:E": 1.0}, {"peak:E": 1.0 + 1e-13}]) is None  # nothing moved: no figure
    x, y = summary_labels([Axis(("body.E",), (3e3, 8e3))], "peak:device.tool.f[3]", {"body.E": "Pa", "device.tool.f": "N"})
    assert x == "body.E (Pa)" and y == "device.tool.f[3]: peak (largest magnitude, signed) (N)"
