"""The refinement cost and the per-frame and trajectory refinement on a rendered frame."""

import numpy as np
import pytest
import torch

from torchmocap.config import TrackConfig, replace_path
from torchmocap.refine import FrameCost, FrameEvidence, RefineSettings, refine_poses, refine_trajectory
from torchmocap.sources import open_sequence
from torchmocap.synth.scene import make_scene
from torchmocap.tracking import Tracker


@pytest.fixture(scope="module")
def scene(tmp_path_factory):
    """1 s of the procedural wave at 320 x 240 (at 160 x 120 the hands' blobs are mostly missed
    and the edges too coarse to pull a pose back)."""
    out = tmp_path_factory.mktemp("refine") / "wave"
    make_scene("procedural:wave", "clean", 1.0, 3, out)
    return out


def _setup(scene, frames=(10,)):
    """A tracker on the scene (CPU, 100 particles), the frames' evidence and true poses ``[F, D]``."""
    seq = open_sequence(scene)
    cfg = replace_path(replace_path(TrackConfig(), "compute.device", "cpu"), "filter.particles", 100)
    tracker = Tracker(cfg, seq.rig, seq.subject, seq.fps)
    found = []
    for k in frames:
        frame = seq[k]
        maps = tracker.image_line(torch.from_numpy(np.stack((frame.left, frame.right))).permute(0, 3, 1, 2))
        found.append((maps, tracker.blob_search.detector(maps.skin)))
    truth = torch.from_numpy(seq.truth_poses[1][list(frames)]).float()
    return tracker, FrameEvidence.stack(found), truth


def _perturbation(D, generator, angle_rad=0.12, root_mm=40.0):
    d = angle_rad * torch.randn(D, generator=generator)
    d[:3] = root_mm * torch.randn(3, generator=generator)
    return d


def test_frame_cost_gradcheck_float64(scene):
    """gradcheck of the cost w.r.t. q through FK, projection with lens distortion and bilinear
    grid_sample, in float64 (the scene's cameras have distortion)."""
    tracker, evidence, truth = _setup(scene)
    assert tracker.sampler.has_distortion
    tracker.model.double()
    tracker.sampler.double()
    cost = FrameCost(tracker.likelihood, tracker.model, RefineSettings())
    evidence = evidence.to(torch.float64)
    gen = torch.Generator().manual_seed(3)
    # two poses near the truth, inside the limits (the soft limits are quadratic beyond them)
    q = (truth.double() + torch.stack([_perturbation(17, gen, 0.05, 15.0).double() for _ in range(2)]))[None]
    assert bool(((q > tracker.model.lower) & (q < tracker.model.upper)).all())
    prior = truth.double() + 0.02
    q.requires_grad_(True)
    assert torch.autograd.gradcheck(lambda x: cost(x, evidence, prior), (q,), eps=1e-6, atol=1e-5, rtol=1e-4)
    # the image terms take part: the likelihood alone has a gradient in the root and the arms
    (g,) = torch.autograd.grad(cost.log_likelihood(q, evidence).sum(), q)
    assert bool((g[0, :, :3].abs() > 0).all()) and float(g[0, :, 7:].abs().sum()) > 0


def _keypoint_error_mm(model, q, truth):
    with torch.no_grad():
        return float((model.keypoints(q) - model.keypoints(truth)).norm(dim=-1).mean())


def test_per_frame_refinement_converges_towards_the_truth(scene):
    """From perturbed poses, with the prior towards the perturbed pose (the filter's estimate),
    the key point error drops by more than a factor 1.5 (measured: 120 -> 70 mm, 1.7x)."""
    tracker, evidence, truth = _setup(scene, frames=(8, 12, 16, 20))
    gen = torch.Generator().manual_seed(5)
    start = tracker.model.clamp(truth + torch.stack([_perturbation(17, gen) for _ in range(len(truth))]))
    cost = FrameCost(tracker.likelihood, tracker.model, RefineSettings(prior_scale=6.0))
    q, c = refine_poses(cost, start[:, None], evidence, start, steps=40)
    before = _keypoint_error_mm(tracker.model, start, truth)
    after = _keypoint_error_mm(tracker.model, q, truth)
    assert before > 40.0
    assert after < before / 1.5, (before, after)
    # the returned pose is the best met: never above the starting pose's cost
    assert bool((c <= cost(start[:, None], evidence, start)[:, 0] + 1e-4).all())


def test_trajectory_refinement_towards_the_truth_and_smooth(scene):
    """All frames jointly: the error drops (more than 1.5x), the acceleration shrinks, and a
    frame without an estimate (NaN) is filled by the smoothness and marked invalid."""
    frames = tuple(range(6, 22))
    tracker, evidence, truth = _setup(scene, frames=frames)
    gen = torch.Generator().manual_seed(7)
    start = tracker.model.clamp(truth + torch.stack([_perturbation(17, gen, 0.08, 25.0) for _ in frames]))
    start[5] = float("nan")
    cost = FrameCost(tracker.likelihood, tracker.model, RefineSettings(prior_scale=6.0, trajectory_steps=60))
    q, valid = refine_trajectory(cost, start, evidence, fps=30.0)
    assert valid.tolist() == [i != 5 for i in range(len(frames))]
    assert bool(torch.isfinite(q).all())
    keep = valid.numpy()
    before = _keypoint_error_mm(tracker.model, start[keep], truth[keep])
    after = _keypoint_error_mm(tracker.model, q[keep], truth[keep])
    assert after < before / 1.5, (before, after)
    # the filled frame lies near the truth too (between its neighbours)
    assert _keypoint_error_mm(tracker.model, q[5:6], truth[5:6]) < before
    acc = lambda x: float((x[2:] - 2 * x[1:-1] + x[:-2])[:, 3:].abs().mean())  # noqa: E731
    filled = start.clone()
    filled[5] = 0.5 * (start[4] + start[6])
    assert acc(q) < 0.5 * acc(filled)


def test_grid_path_equals_the_reference_path_float64(scene):
    """The refinement's log-likelihood (``GridLogLikelihood``: the fast path written for autograd)
    gives the reference path's values and gradients, each frame's rows on their own maps, in
    float64 (poses near the truth and farther off, partly outside the image)."""
    tracker, evidence, truth = _setup(scene, frames=(8, 16))
    tracker.model.double()
    tracker.sampler.double()
    cost = FrameCost(tracker.likelihood, tracker.model, RefineSettings())
    assert cost.grid is not None  # the default likelihood takes the fast path
    evidence = evidence.to(torch.float64)
    gen = torch.Generator().manual_seed(11)
    q = torch.stack([truth.double() + _perturbation(17, gen, s, 400 * s).double() for s in (0.02, 0.1, 0.3)], 1)
    q[1, 2, 0] += 900.0  # one pose mostly out of the image
    a = q.clone().requires_grad_(True)
    b = q.clone().requires_grad_(True)
    grid = cost.log_likelihood(a, evidence)
    reference = cost.reference_log_likelihood(b, evidence)
    # the grid constants (EdgeGrid's pixel -> [-1, 1] map) were computed in float32: ~1e-8 relative
    torch.testing.assert_close(grid, reference, rtol=1e-7, atol=1e-5)
    (ga,) = torch.autograd.grad(grid.sum(), a)
    (gb,) = torch.autograd.grad(reference.sum(), b)
    torch.testing.assert_close(ga, gb, rtol=1e-5, atol=1e-5)
    assert float(gb.abs().sum()) > 0


def test_refinement_runs_on_one_cpu_thread_and_restores_the_count(scene):
    """A per-frame batch is refined on one intra-op thread; the caller's count is restored."""
    from torchmocap.refine import frame

    tracker, evidence, truth = _setup(scene)
    cost = FrameCost(tracker.likelihood, tracker.model, RefineSettings())
    seen = []

    class Spy(FrameCost):
        def __call__(self, q, ev, prior):
            seen.append(torch.get_num_threads())
            return super().__call__(q, ev, prior)

    spy = Spy(tracker.likelihood, tracker.model, RefineSettings(linearise=False))
    linear = FrameCost(tracker.likelihood, tracker.model, RefineSettings())
    knots = linear.grid.knots
    linear.grid.knots = lambda q: (seen.append(("knots", torch.get_num_threads())), knots(q))[1]
    before = torch.get_num_threads()
    torch.set_num_threads(2)
    try:
        frame.refine_poses(spy, truth[:, None], evidence, truth, steps=2)
        assert seen == [1, 1, 1]
        frame.refine_poses(linear, truth[:, None], evidence, truth, steps=2)  # the linearised path
        assert seen[3:] == [("knots", 1)]
        assert torch.get_num_threads() == 2
    finally:
        torch.set_num_threads(before)
    q, c = frame.refine_poses(cost, truth[:, None], evidence, truth, steps=2)
    assert q.shape == truth.shape and bool(torch.isfinite(c).all())


def test_refine_settings_come_from_the_configuration(scene, tmp_path):
    """``track --refine frame --config``: the YAML's ``refine`` section reaches the per-frame
    refiner; a bad value is one error naming the file and the key."""
    from torchmocap.config import ConfigError, config_from_dict, load_config
    from torchmocap.refine.online import FrameRefiner

    seq = open_sequence(scene)
    cfg = config_from_dict({"compute": {"device": "cpu"}, "filter": {"particles": 50},
                            "refine": {"steps": 2, "candidates": 3, "prior_scale": 5.0}})
    tracker = Tracker(cfg, seq.rig, seq.subject, seq.fps)
    settings = FrameRefiner().cost_for(tracker).settings
    assert (settings.steps, settings.candidates, settings.prior_scale) == (2, 3, 5.0)
    assert FrameRefiner(RefineSettings(steps=4)).cost_for(tracker).settings.steps == 4  # explicit wins
    bad = tmp_path / "bad.yaml"
    bad.write_text("refine:\n  candidates: 0\n")
    with pytest.raises(ConfigError, match=r"bad\.yaml.*refine\.candidates"):
        load_config(bad)


def _double_setup(scene, frames, pair_limit_rad=0.0):
    """``_setup`` in float64, optionally with the shoulder-pair prior on."""
    tracker, evidence, truth = _setup(scene, frames=frames)
    if pair_limit_rad:
        tracker.likelihood.config = replace_path(tracker.likelihood.config, "tracker.shoulder_pair_limit_rad",
                                                 pair_limit_rad)
    tracker.model.double()
    tracker.sampler.double()
    return tracker, evidence.to(torch.float64), truth.double()


@pytest.mark.parametrize("pair_limit_rad", [0.0, -0.5])
def test_linearised_cost_is_the_exact_cost_at_the_start_float64(scene, pair_limit_rad):
    """At z = 0 the linearised cost is ``FrameCost`` (each frame's rows on their own maps, the
    priors, the limits and, with a pair limit below every pose's, the shoulder-pair prior), and
    nearby it stays within the linearisation's second-order error of the exact cost."""
    from torchmocap.refine.linear import LinearisedCost

    tracker, evidence, truth = _double_setup(scene, (8, 16), pair_limit_rad)
    cost = FrameCost(tracker.likelihood, tracker.model, RefineSettings())
    gen = torch.Generator().manual_seed(13)
    q0 = torch.stack([truth + _perturbation(17, gen, s, 300 * s).double() for s in (0.02, 0.1)], 1)  # [2, 2, D]
    prior = truth + 0.03
    lin = LinearisedCost(cost, q0, evidence, prior)
    exact = cost(q0, evidence, prior)
    assert pair_limit_rad == 0.0 or float(-tracker.likelihood.log_prior(q0.view(-1, 17)).min()) > 0.1
    torch.testing.assert_close(lin.value(torch.zeros_like(q0)[:, :, None])[..., 0], exact, rtol=1e-10, atol=1e-8)
    z = 0.3 * torch.randn(q0.shape, generator=gen, dtype=torch.float64)  # 0.3 noise sigmas a DOF
    moved = cost(q0 + z * tracker.model.noise_sigma, evidence, prior)
    linear = lin.value(z[:, :, None])[..., 0]
    assert float(((linear - moved) / moved).abs().max()) < 0.02, (linear, moved)


@pytest.mark.parametrize("pair_limit_rad", [0.0, -0.5])
def test_linearised_gradient_gradcheck_float64(scene, pair_limit_rad):
    """The written-out gradient (``LinearisedCost.gradient``: the bilinear read's backward kernel,
    the quadratic terms, the limits, the shoulder pair) is the derivative of the linearised
    cost: ``gradcheck`` against central differences of ``value``, in float64."""
    from torchmocap.refine.linear import LinearisedCost

    tracker, evidence, truth = _double_setup(scene, (8, 16), pair_limit_rad)
    cost = FrameCost(tracker.likelihood, tracker.model, RefineSettings())
    gen = torch.Generator().manual_seed(17)
    q0 = torch.stack([truth + _perturbation(17, gen, 0.05, 15.0).double() for _ in range(2)], 1)
    lin = LinearisedCost(cost, q0, evidence, truth)
    z = (0.4 * torch.randn(q0.shape, generator=gen, dtype=torch.float64)).requires_grad_(True)
    assert torch.autograd.gradcheck(lin, (z,), eps=1e-6, atol=1e-5, rtol=1e-4)
    assert float(lin.gradient(z.detach())[..., 3:].abs().sum()) > 0  # the image terms move the joints


def test_linearised_jacobian_is_autograds_float64(scene):
    """The forward-difference Jacobian of the line knots (the edge points interpolate them) is
    autograd's through ``GridLogLikelihood.knots`` (FK, corners, projection, distortion), at a
    small step; and the edge points from the knots are ``geometry``'s."""
    from torchmocap.refine.linear import LinearisedCost

    tracker, evidence, truth = _double_setup(scene, (12,))
    cost = FrameCost(tracker.likelihood, tracker.model, RefineSettings(fd_sigmas=1e-5))
    q0 = truth[:, None]  # [1, 1, D]
    lin = LinearisedCost(cost, q0, evidence, None)
    scale = tracker.model.noise_sigma.double()
    knots_of = lambda z: cost.grid.knots(q0 + (z * scale)[None, None])[0]  # noqa: E731  [1, C, LK, 2]
    J = torch.autograd.functional.jacobian(knots_of, torch.zeros(17, dtype=torch.float64))  # [1, C, LK, 2, D]
    expected = J[0].permute(0, 2, 1, 3).reshape(-1, 17)  # rows: camera, xy, knot (JT_knots' order)
    torch.testing.assert_close(lin.JT_knots[0].T, expected, rtol=1e-4, atol=1e-6)
    assert float(expected.abs().max()) > 1e-3
    with torch.no_grad():
        torch.testing.assert_close(lin._grid(torch.zeros(1, 1, 1, 17, dtype=torch.float64)),
                                   cost.grid.geometry(q0)[0], rtol=0, atol=1e-12)


@pytest.mark.parametrize("rescore", [False, True])
def test_linearised_refinement_matches_the_exact_refinement(scene, rescore):
    """The linearised refinement (the default) reaches the exact one's key point error within
    10 % from perturbed poses, and never returns a pose above the start's exact cost with
    ``rescore`` (without, its linearised cost, exact at the start, never rises). Measured, 12
    steps: 120 mm -> exact 70.2, linearised 66.6 (68.9 with rescore)."""
    tracker, evidence, truth = _setup(scene, frames=(8, 12, 16, 20))
    gen = torch.Generator().manual_seed(5)
    start = tracker.model.clamp(truth + torch.stack([_perturbation(17, gen) for _ in range(len(truth))]))
    exact = FrameCost(tracker.likelihood, tracker.model, RefineSettings(prior_scale=6.0, linearise=False))
    linear = FrameCost(tracker.likelihood, tracker.model, RefineSettings(prior_scale=6.0, rescore=rescore))
    q_exact, _ = refine_poses(exact, start[:, None], evidence, start, steps=12)
    q_linear, c = refine_poses(linear, start[:, None], evidence, start, steps=12)
    before = _keypoint_error_mm(tracker.model, start, truth)
    e_exact = _keypoint_error_mm(tracker.model, q_exact, truth)
    e_linear = _keypoint_error_mm(tracker.model, q_linear, truth)
    assert e_exact < before and e_linear < 1.1 * e_exact, (before, e_exact, e_linear)
    start_cost = exact(start[:, None], evidence, start)[:, 0]
    assert bool((c <= start_cost + 1e-4).all())
    if rescore:
        torch.testing.assert_close(c, exact(q_linear[:, None], evidence, start)[:, 0])


def test_the_cost_takes_the_hands_either_way_as_the_tracker_does(scene):
    """With the hands matched either way (the default), the refinement's Eq. 9 is the better of
    the two labellings per row, by a float64 loop (mean squared distance over the blobs seen);
    the linearised cost keeps, per row, the labelling that fits its start, so at z = 0 it is the
    exact cost; with ``labelled`` (the paper's) the labels are the blob search's. A refinement
    from the truth on evidence whose hand labels were exchanged stays at the truth."""
    from torchmocap.refine.linear import LinearisedCost

    frames = (8, 12, 16, 20)
    tracker, evidence, truth = _setup(scene, frames=frames)
    assert bool(evidence.present[:, 1:].all())  # both hands seen on these frames
    exchange = torch.tensor([True, False, True, False])
    swapped = FrameEvidence(evidence.maps,
                            torch.where(exchange[:, None, None], evidence.positions_mm[:, [0, 2, 1]], evidence.positions_mm),
                            torch.where(exchange[:, None], evidence.present[:, [0, 2, 1]], evidence.present))
    assert tracker.likelihood.hands_either
    cost = FrameCost(tracker.likelihood, tracker.model, RefineSettings())
    labelled = Tracker(replace_path(tracker.config, "cues.hand_matching", "labelled"), tracker.rig,
                       tracker.model.subject, 30.0)
    plain = FrameCost(labelled.likelihood, labelled.model, RefineSettings())
    q = truth[:, None]  # [F, 1, D]
    with torch.no_grad():
        either = cost.log_likelihood(q, swapped)[:, 0]
        as_given = plain.log_likelihood(q, swapped)[:, 0]
        points = tracker.model.blob_points_from_links(tracker.model.link_poses(truth)).double()
    sigma2 = tracker.config.cues.sigma_d_mm ** 2
    for f in range(len(frames)):
        pos = swapped.positions_mm[f].double()
        given = float(((points[f] - pos) ** 2).sum()) / 3
        other = float(((points[f] - pos[[0, 2, 1]]) ** 2).sum()) / 3
        # the two costs differ by Eq. 9 alone: the better labelling against the given one
        assert abs(float(either[f] - as_given[f]) - 0.5 * (given - min(given, other)) / sigma2) < 1e-3, f
    assert float(either[0] - as_given[0]) > 1.0 and float(either[1] - as_given[1]) == 0.0
    lin = LinearisedCost(cost, q, swapped, truth)
    torch.testing.assert_close(lin.value(torch.zeros_like(q)[:, :, None])[..., 0], cost(q, swapped, truth),
                               rtol=1e-5, atol=1e-4)
    # from the truth, on the exchanged labels: the refinement keeps the truth's arms; as labelled,
    # the hands are pulled towards each other's blobs
    refined, _ = refine_poses(cost, truth[:3, None], swapped.select(torch.arange(3)), truth[:3])
    pulled, _ = refine_poses(plain, truth[:3, None], swapped.select(torch.arange(3)), truth[:3])
    assert _keypoint_error_mm(tracker.model, refined, truth[:3]) < 20.0
    assert _keypoint_error_mm(tracker.model, pulled, truth[:3]) > 25.0
