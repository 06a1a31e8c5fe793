"""The shirt-region root proposal (torchmocap.tracking.root_proposal), and the torso depth cue
in the tracker's likelihood: the fast path equals the reference path with the cue on."""

import math

import pytest
import torch

from torchmocap.blobs import BlobObservation
from torchmocap.body import BodyModel
from torchmocap.config import TrackConfig, replace_path
from torchmocap.blobs.shirt_depth import ShirtDepth
from torchmocap.geometry.camera import StereoRig
from torchmocap.imaging import ImageMaps
from torchmocap.tracking.likelihood import TorsoRows, torso_band_height_mm
from torchmocap.tracking.root_proposal import RootProposal
from torchmocap.tracking.tracker import Tracker


def _particles(model, N, seed):
    g = torch.Generator().manual_seed(seed)
    q = model.rest_pose.expand(N, -1).clone()
    q[:, :3] = torch.tensor([100.0, 250.0, 2500.0]) + 150.0 * torch.randn(N, 3, generator=g)
    q = q + 0.2 * torch.randn(q.shape, generator=g) * model.is_angle
    return model.clamp(q)


def _torso_points_slow(model, q, height_mm):
    """The pelvis link's axis point at ``height_mm``, one configuration at a time (float64)."""
    i = model.link_names.index("pelvis")
    out = []
    for row in q:
        T = model.link_poses(row[None].double())[0, i].double()
        out.append((T[:3, :3] @ torch.tensor([0.0, 0.0, height_mm], dtype=torch.float64) + T[:3, 3]))
    return torch.stack(out)


def test_moved_particles_put_their_torso_on_the_centre_and_keep_their_pose():
    model = BodyModel()
    q = _particles(model, 400, 0)
    h = torso_band_height_mm(model.subject, 250.0)
    centre = torch.tensor([-80.0, 300.0, 3300.0])
    proposal = RootProposal(model, fraction=0.35, torso_height_mm=h, lateral_sigma_mm=0.0)
    moved = proposal(q, centre, 0.0, torch.Generator().manual_seed(3))
    changed = (moved != q).any(-1)
    after = _torso_points_slow(model, moved, h)
    before = _torso_points_slow(model, q, h)
    # the moved ones: x and z on the centre, y their own; every other DOF untouched
    torch.testing.assert_close(after[changed][:, [0, 2]], centre[[0, 2]].double().expand(int(changed.sum()), 2),
                               atol=0.05, rtol=0)
    torch.testing.assert_close(after[changed][:, 1], before[changed][:, 1], atol=0.05, rtol=0)
    cols = [model.dof_names.index(n) for n in ("root_tx", "root_tz")]
    keep = [c for c in range(model.D) if c not in cols]
    assert torch.equal(moved[:, keep], q[:, keep])
    assert torch.equal(moved[~changed], q[~changed])


def test_the_stated_fraction_moves():
    model = BodyModel()
    N, fraction = 20000, 0.3
    q = _particles(model, N, 1)
    proposal = RootProposal(model, fraction, torso_band_height_mm(model.subject, 250.0), 20.0)
    moved = proposal(q, torch.tensor([0.0, 250.0, 3000.0]), 40.0, torch.Generator().manual_seed(0))
    share = float((moved != q).any(-1).double().mean())
    assert abs(share - fraction) < 4 * math.sqrt(fraction * (1 - fraction) / N)  # binomial, 4 sigma
    # the noise: the moved particles' z spread about the centre by the depth sigma
    h = torso_band_height_mm(model.subject, 250.0)
    z = proposal.torso_points(moved[(moved != q).any(-1)])[:, 2]
    assert abs(float(z.mean()) - 3000.0) < 3.0 and abs(float(z.std()) - 40.0) < 3.0
    assert float(h) == pytest.approx(-model.subject.shirt_hem_below_pelvis + 125.0)


def _maps(H=240, W=320, seed=0):
    g = torch.Generator().manual_seed(seed)
    gradient = torch.rand(2, 1, H, W, generator=g)
    shirt = (torch.rand(2, 1, H, W, generator=g) > 0.5).float()
    return ImageMaps(gradient, shirt, torch.zeros(2, 1, H, W))


@pytest.mark.parametrize("likelihood, outlier_nats", [("eq6+eq9", 0.0), ("eq2", 0.0), ("eq6+eq9", 4.5)])
def test_fast_path_equals_the_reference_path_with_the_torso_depth_cue(likelihood, outlier_nats):
    rig = StereoRig.paper_default(dtype=torch.float32)
    cfg = replace_path(replace_path(TrackConfig(), "compute.device", "cpu"), "cues.likelihood", likelihood)
    cfg = replace_path(replace_path(cfg, "cues.torso_depth", True), "cues.torso_outlier_nats", outlier_nats)
    tracker = Tracker(cfg, rig)
    lf = tracker.likelihood
    assert lf.use_fast_path
    maps = _maps()
    blobs = BlobObservation(torch.tensor([[0.0, -300.0, 2500.0], [-250.0, 100.0, 2400.0], [250.0, 100.0, 2400.0]]),
                            torch.tensor([True, True, False]), torch.zeros(3, 2, 2), torch.zeros(3, 2))
    torso = ShirtDepth(torch.tensor([0.0, 250.0, 2550.0]), 2550.0, 2550.0 ** 2 / (390.0 * 110.0), 30, 0.1, True)
    q = _particles(tracker.model, 300, 2)
    fast = lf.make(maps, blobs, torso=torso)(q)
    without = lf.make(maps, blobs)(q)
    lf.use_fast_path = False
    reference = lf.make(maps, blobs, torso=torso)(q)
    torch.testing.assert_close(fast, reference, rtol=1e-5, atol=2e-4)
    # the term itself: the torso point's depth against the measurement, sigma 0.3 px at 2550 mm
    z = _torso_points_slow(tracker.model, q, torso_band_height_mm(tracker.model.subject, 250.0))[:, 2]
    sigma = 0.3 * torso.mm_per_px
    expected = -0.5 * ((z - 2550.0) / sigma) ** 2
    if outlier_nats:  # the Gaussian mixed with a floor of c nats
        c = outlier_nats
        expected = torch.log((torch.exp(expected) + math.exp(-c)) / (1 + math.exp(-c)))
        assert float(expected.min()) < -0.9 * c  # some particles reach the floor
    torch.testing.assert_close((fast - without).double(), expected, rtol=1e-4, atol=2e-3)
    assert float(expected.std()) > 1.0  # the particles differ in depth


def test_torso_rows_weigh_each_row_by_its_own_band_and_rows_without_one_not_at_all():
    """``TorsoRows`` (BatchTracker's rows of particles tied to rows of measurements): a row with
    sigma inf gets exactly no term, the others the cue of their own measurement."""
    rig = StereoRig.paper_default(dtype=torch.float32)
    tracker = Tracker(replace_path(TrackConfig(), "compute.device", "cpu"), rig)
    lf = tracker.likelihood
    maps = _maps()
    blobs = BlobObservation(torch.tensor([[0.0, -300.0, 2500.0], [-250.0, 100.0, 2400.0], [250.0, 100.0, 2400.0]]),
                            torch.tensor([True, True, False]), torch.zeros(3, 2, 2), torch.zeros(3, 2))
    q = _particles(tracker.model, 60, 3)
    depth = torch.tensor([2550.0] * 20 + [0.0] * 20 + [2300.0] * 20)
    sigma = torch.tensor([45.0] * 20 + [math.inf] * 20 + [38.0] * 20)
    rows = lf.make(maps, blobs, chunked=False, torso=TorsoRows(depth, sigma))(q)
    without = lf.make(maps, blobs, chunked=False)(q)
    assert torch.equal(rows[20:40], without[20:40])
    z = _torso_points_slow(tracker.model, q, torso_band_height_mm(tracker.model.subject, 250.0))[:, 2]
    r = (z - depth.double()) / sigma.double()
    c = tracker.config.cues.torso_outlier_nats
    expected = torch.log((torch.exp(-0.5 * r * r) + math.exp(-c)) / (1 + math.exp(-c)))
    keep = torch.cat((torch.arange(20), torch.arange(40, 60)))
    torch.testing.assert_close((rows - without).double()[keep], expected[keep], rtol=1e-4, atol=2e-3)
