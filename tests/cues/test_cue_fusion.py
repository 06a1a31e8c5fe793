"""Likelihood names, the cue configuration and the fused likelihood (Eq. 4, Eq. 10)."""

import dataclasses

import pytest
import torch

from cue_refs import single_thread  # noqa: F401 (autouse fixture)

from torchmocap.cues import (
    CueConfig,
    CueInputs,
    Likelihood,
    evaluate_log_likelihood,
    log_p_distance_missing,
    log_p_edge_sad,
    log_p_edge_search,
    log_p_edge_ssd,
    log_p_eq4,
    log_p_eq10,
    log_p_region,
    parse_likelihood,
    pixels_to_grid,
    sample_map,
)

NAMES = {
    "eq1": {"eq1"},
    "eq2": {"eq2"},
    "eq3": {"eq3"},
    "eq6": {"eq6"},
    "eq9": {"eq9"},
    "eq2+eq3": {"eq2", "eq3"},
    "eq4": {"eq2", "eq3"},
    "eq6+eq9": {"eq6", "eq9"},
    "eq10": {"eq6", "eq9"},
    "eq6+eq3": {"eq6", "eq3"},
    "eq6+eq3+eq9": {"eq6", "eq3", "eq9"},
    " EQ9 + eq6 ": {"eq6", "eq9"},
}


@pytest.mark.parametrize("name", list(NAMES))
def test_parse_likelihood(name):
    assert parse_likelihood(name) == NAMES[name]


@pytest.mark.parametrize(
    "name, match",
    [("eq7", "unknown likelihood term 'eq7'"), ("eq6+edge", "'edge'"), ("", "non-empty"),
     ("eq6+eq6", "twice"), ("eq10+eq9", "twice"), ("eq2+eq6", "several edge cues"),
     ("eq1+eq4", "several edge cues")],
)
def test_parse_likelihood_rejects(name, match):
    with pytest.raises(ValueError, match=match):
        parse_likelihood(name)


def test_cue_config_defaults_and_validation():
    cfg = CueConfig()
    assert cfg.likelihood == "eq6+eq9" and cfg.terms == {"eq6", "eq9"}
    assert cfg.sample_mode == "bilinear" and cfg.per_camera is True
    with pytest.raises(dataclasses.FrozenInstanceError):
        cfg.sigma_g = 1.0
    for bad in ({"sigma_g": 0.0}, {"sigma_d_mm": -1.0}, {"sample_mode": "cubic"},
                {"likelihood": "eq5"}, {"search_px": 2.5}, {"per_camera": 1}, {"torso_mode_window_px": -0.5},
                {"torso_mode_window_px": True}, {"torso_outlier_nats": -1.0}, {"torso_outlier_nats": "high"}):
        with pytest.raises(ValueError):
            CueConfig(**bad)


def _inputs(n=3, c=2, p=12, r=10, seed=0):
    g = torch.Generator().manual_seed(seed)
    h, w = 16, 20
    maps = torch.rand(c, 1, h, w, generator=g)
    shirt = (torch.rand(c, 1, h, w, generator=g) > 0.5).float()
    uv = torch.rand(n, c, p, 2, generator=g) * torch.tensor([w + 2.0, h + 2.0]) - 1
    ang = torch.rand(n, c, p, generator=g) * 6.283
    normal = torch.stack((ang.cos(), ang.sin()), -1)
    valid = torch.rand(n, c, p, generator=g) > 0.2
    ruv = torch.rand(n, c, r, 2, generator=g) * torch.tensor([w * 1.0, h * 1.0])
    rvalid = torch.rand(n, c, r, generator=g) > 0.1
    model = torch.randn(n, 3, 3, generator=g) * 100
    blobs = torch.randn(3, 3, generator=g) * 100
    present = torch.tensor([True, False, True])
    return CueInputs(maps, shirt, uv, normal, valid, ruv, rvalid, model, blobs, present)


def _direct(term, cfg, x):
    g = sample_map(x.maps, x.edge_uv, cfg.sample_mode)
    if term == "eq1":
        return log_p_edge_search(x.maps, x.edge_uv, x.edge_normal, x.edge_valid, cfg.search_px,
                                 cfg.mu_px, cfg.sigma_search_px, cfg.edge_threshold, cfg.per_camera)
    if term == "eq2":
        return log_p_edge_ssd(g, x.edge_valid, cfg.sigma_g, cfg.per_camera)
    if term == "eq6":
        return log_p_edge_sad(g, x.edge_valid, cfg.sigma_g, cfg.per_camera)
    if term == "eq3":
        return log_p_region(x.shirt, x.region_uv, x.region_valid, cfg.sigma_r, cfg.sample_mode, cfg.per_camera)
    return log_p_distance_missing(x.model_points_mm, x.blob_positions_mm, x.blob_present, cfg.sigma_d_mm)


@pytest.mark.parametrize("name", ["eq1", "eq2", "eq3", "eq6", "eq9", "eq2+eq3", "eq6+eq9", "eq6+eq3", "eq6+eq3+eq9"])
@pytest.mark.parametrize("mode", ["bilinear", "nearest"])
def test_evaluate_is_the_sum_of_its_cues(name, mode):
    cfg = CueConfig(likelihood=name, sample_mode=mode, sigma_g=0.2, sigma_r=0.3, sigma_d_mm=50.0)
    x = _inputs()
    got = evaluate_log_likelihood(cfg, None, x)
    expected = sum(_direct(t, cfg, x) for t in sorted(parse_likelihood(name)))
    assert got.shape == (3,)
    torch.testing.assert_close(got, expected)
    torch.testing.assert_close(Likelihood(cfg)(x), got)
    assert torch.isfinite(got).all() and (got <= 0).all()


def test_eq4_and_eq10_helpers_equal_the_configured_likelihoods():
    x = _inputs(seed=4)
    g = sample_map(x.maps, x.edge_uv)
    cfg = CueConfig(likelihood="eq4")
    torch.testing.assert_close(
        log_p_eq4(g, x.edge_valid, x.shirt, x.region_uv, x.region_valid, cfg.sigma_g, cfg.sigma_r),
        evaluate_log_likelihood(cfg, None, x))
    cfg = CueConfig(likelihood="eq10")
    torch.testing.assert_close(
        log_p_eq10(g, x.edge_valid, x.model_points_mm, x.blob_positions_mm, x.blob_present,
                   cfg.sigma_g, cfg.sigma_d_mm),
        evaluate_log_likelihood(cfg, None, x))


def test_eq10_by_hand():
    # one camera, edge points reading g = 1 and 0 -> 1 - mean g = 0.5; one blob 30 mm off
    maps = torch.zeros(1, 1, 4, 4)
    maps[0, 0, 1, 1] = 1.0
    uv = torch.tensor([[[[1.0, 1.0], [3.0, 3.0]]]])
    x = CueInputs(maps=maps, edge_uv=uv, edge_valid=torch.ones(1, 1, 2, dtype=torch.bool),
                  model_points_mm=torch.tensor([[[30.0, 0, 0], [0, 0, 0], [0, 0, 0]]]),
                  blob_positions_mm=torch.zeros(3, 3), blob_present=torch.tensor([True, False, False]))
    cfg = CueConfig(sigma_g=0.5, sigma_d_mm=30.0)
    expected = -0.5 * (900.0 / 900.0 + 0.5 / 0.25)
    assert evaluate_log_likelihood(cfg, None, x).item() == pytest.approx(expected)


def test_eq1_uses_edge_map_when_given():
    x = _inputs()
    x2 = dataclasses.replace(x, edge_map=torch.zeros_like(x.maps))  # no edges anywhere
    cfg = CueConfig(likelihood="eq1")
    worst = -2 * cfg.mu_px**2 / (2 * cfg.sigma_search_px**2)
    torch.testing.assert_close(evaluate_log_likelihood(cfg, None, x2), torch.full((3,), worst))
    assert (evaluate_log_likelihood(cfg, None, x) > worst).all()


@pytest.mark.parametrize("name, field", [("eq9", "blob_present"), ("eq3", "shirt"), ("eq1", "edge_normal")])
def test_missing_inputs_are_named(name, field):
    x = dataclasses.replace(_inputs(), **{field: None})
    with pytest.raises(ValueError, match=f"CueInputs.{field}"):
        evaluate_log_likelihood(CueConfig(likelihood=name), None, x)


def test_edge_grid_replaces_edge_uv():
    x = _inputs(seed=7)
    grid = pixels_to_grid(x.edge_uv, x.maps.shape[-2], x.maps.shape[-1])
    x2 = dataclasses.replace(x, edge_uv=None, edge_grid=grid)
    for name in ("eq2", "eq6+eq9"):
        cfg = CueConfig(likelihood=name)
        torch.testing.assert_close(evaluate_log_likelihood(cfg, None, x2), evaluate_log_likelihood(cfg, None, x))
