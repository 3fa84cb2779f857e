"""The FE demo writes its files, and its slow press behaves quasi-statically."""

import numpy as np

from models.body import paper_body
from models.demo import main, run
from models.fe import point_load, solve_static


def test_demo_writes_results_and_peak_matches_static_solution(tmp_path):
    times, uz = run(tmp_path, duration=1.0, dt=2e-3, peak_force=0.2)
    for name in ("fe_demo.png", "load_point.csv", "deformed.vtu"):
        assert (tmp_path / name).stat().st_size > 0
    body = paper_body()
    node = body.top_node_nearest((0.05, 0.04, 0.04))
    static = solve_static(body.K, point_load(body.mesh, node, [0.0, 0.0, -0.2]), body.bc)[3 * node + 2]
    # a 1 Hz press is well below the block's first resonance: the peak is close to the static value
    assert abs(uz.min() / static - 1) < 0.05
    data = np.loadtxt(tmp_path / "load_point.csv", delimiter=",", skiprows=1)
    assert data.shape == (len(times), 3)


def test_demo_reports_bad_input_without_traceback(tmp_path, capsys):
    assert main(["--out", str(tmp_path), "--dt", "-1"]) == 2
    assert "time step must be a positive" in capsys.readouterr().err
