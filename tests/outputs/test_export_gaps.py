"""Exports of a run whose frames are not all estimated (``searching`` before the person is found,
``missing`` frames): every format is written, BVH fills its frames, the plots skip them."""

import numpy as np
import pybvh
import pytest
import torch

from test_export import _Result, make_run
from torchmocap.export import main
from torchmocap.outputs import ExportError, RunWriter, filled_dofs, load_run

N = 20
EMPTY = [0, 1, 2, 8, 9, 10, 19]  # searching at the start, a gap, missing at the end


@pytest.fixture
def gap_run(tmp_path):
    q, kp, model = make_run(tmp_path / "run", n_frames=N)
    with RunWriter(tmp_path / "run", model.dof_names, model.keypoint_names) as w:  # the same run, with gaps
        for i in range(N):
            empty = i in EMPTY
            w.write(_Result(i, i / 25.0, torch.full((model.D,), float("nan")) if empty else torch.as_tensor(q[i]),
                            torch.full((model.K, 3), float("nan")) if empty else torch.as_tensor(kp[i]),
                            0.0 if empty else 0.9, ("missing" if i == 19 else "searching") if empty else "tracking"))
    return tmp_path / "run", q


def test_filled_dofs_interpolate_inside_and_hold_at_the_ends():
    rng = np.random.default_rng(0)
    q = rng.normal(size=(N, 5))
    q[EMPTY] = np.nan
    q[4, 2] = np.inf  # one bad value makes the whole row unestimated
    filled, count = filled_dofs(q)
    valid = np.isfinite(q).all(axis=1)
    assert count == int((~valid).sum()) == len(EMPTY) + 1
    rows = np.arange(N)
    for d in range(q.shape[1]):  # the reference: np.interp per column (it holds at the ends)
        np.testing.assert_allclose(filled[:, d], np.interp(rows, rows[valid], q[valid, d]), atol=1e-12)
    with pytest.raises(ExportError, match="no frame of the run has an estimate"):
        filled_dofs(np.full((3, 5), np.nan))


@pytest.mark.parametrize("fmt", ["bvh", "trc", "c3d", "csv", "json", "plots"])
def test_every_format_exports_a_run_with_frames_without_estimate(gap_run, fmt, capsys):
    folder, _ = gap_run
    assert main([str(folder), "--format", fmt, "--quiet"]) == 0
    out = capsys.readouterr().out
    if fmt == "bvh":
        assert f"{len(EMPTY)} frames without an estimate" in out


def test_bvh_of_a_run_with_gaps_keeps_the_estimated_frames(gap_run):
    """Read back by pybvh: on the estimated frames the joints are joints.csv's; an empty frame
    lies between its neighbours (the root's position: the DOFs are interpolated linearly)."""
    folder, _ = gap_run
    assert main([str(folder), "--format", "bvh", "--quiet"]) == 0
    b = pybvh.read_bvh_file(folder / "motion.bvh")
    P = b.node_positions()  # [T, nodes, 3] mm, Y up: (x, -y, -z) of the left camera frame
    run = load_run(folder)
    want = run.joints_mm @ np.diag([1.0, -1.0, -1.0])
    neck = next(i for i, n in enumerate(b.nodes) if n.name == "neck")
    root = 0
    estimated = [i for i in range(N) if i not in EMPTY]
    assert P.shape[0] == N
    np.testing.assert_allclose(P[estimated, neck], want[estimated, run.joint_names.index("neck")], atol=0.01)
    np.testing.assert_allclose(P[9, root], (P[7, root] + P[11, root]) / 2, atol=1e-3)  # midway from 7 to 11
    np.testing.assert_allclose(P[0, root], P[3, root], atol=1e-3)  # held before the first estimate
    np.testing.assert_allclose(P[19, root], P[18, root], atol=1e-3)  # and after the last
