"""The feature-density factor min(1, (d_ref / d)²) of the information map."""

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import fisherview as fv
from fisherview.config import InformationConfig
import reference as ref
from conftest import hills_terrain, random_views

FAST = settings(max_examples=10, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])


def _distances(terrain, views):
    d = []
    for v in views:
        for j, i in zip(*np.nonzero(terrain.roi_mask)):
            L = np.array([terrain.centers_x[i], terrain.centers_y[j], terrain.elevation[j, i]])
            d.append(np.linalg.norm(L - v.position))
    return np.array(d)


@pytest.mark.parametrize("seed", [0, 1])
@pytest.mark.parametrize("criterion", ["E", "A"])
def test_density_information_gains_and_bounds_match_reference(seed, criterion, small_camera):
    terrain = hills_terrain(seed)
    base = random_views(terrain, 5, seed=seed)
    cands = random_views(terrain, 4, seed=seed + 10)
    d_ref = float(np.median(_distances(terrain, base)))     # some observations on each side of it
    imap = fv.InformationMap(terrain, small_camera, criterion=criterion, density_range_m=d_ref)
    imap.add(base)
    ref.assert_map_matches(imap, terrain, small_camera, base, cands, criterion, density_range=d_ref)


def test_density_scales_far_observations_by_the_squared_distance_ratio(small_camera):
    """One view: every observation beyond d_ref holds (d_ref / d)² of the paper's
    information, every nearer one all of it."""
    terrain = hills_terrain(3)
    view = random_views(terrain, 1, seed=30)
    paper = fv.InformationMap(terrain, small_camera)
    paper.add(view)
    d = np.full(terrain.shape, np.nan)
    for j, i in zip(*np.nonzero(terrain.roi_mask)):
        L = np.array([terrain.centers_x[i], terrain.centers_y[j], terrain.elevation[j, i]])
        d[j, i] = np.linalg.norm(L - view[0].position)
    seen = paper.counts() > 0
    d_ref = float(np.median(d[seen]))
    dens = fv.InformationMap(terrain, small_camera, density_range_m=d_ref)
    dens.add(view)
    ratio = np.minimum(1.0, (d_ref / d) ** 2)
    want = paper.information()[seen] * ratio[seen][:, None, None]
    np.testing.assert_allclose(dens.information()[seen], want, rtol=1e-12, atol=1e-15 * np.abs(want).max())
    assert (ratio[seen] < 1).sum() > 5 and (ratio[seen] == 1).sum() > 5


@FAST
@given(seed=st.integers(0, 500), scale=st.floats(0.2, 3.0))
def test_density_never_adds_information_and_far_range_is_the_paper(seed, scale, small_camera):
    terrain = hills_terrain(seed % 7)
    views = random_views(terrain, 4, seed=seed)
    paper = fv.InformationMap(terrain, small_camera)
    paper.add(views)
    far = fv.InformationMap(terrain, small_camera, density_range_m=1e9)
    far.add(views)
    np.testing.assert_allclose(far.information(), paper.information(), rtol=1e-12, atol=0)
    d_ref = scale * float(np.median(_distances(terrain, views)))
    dens = fv.InformationMap(terrain, small_camera, density_range_m=d_ref)
    dens.add(views)
    roi = terrain.roi_mask
    assert np.all(dens.bounds()[roi] >= paper.bounds()[roi] - 1e-12)
    # F_paper - F_density is positive semi-definite in every cell
    diff = paper.information()[roi] - dens.information()[roi]
    assert np.linalg.eigvalsh(diff).min() >= -1e-9 * max(1.0, np.abs(paper.information()).max())


@pytest.mark.parametrize("bad", [0.0, -5.0, float("nan"), float("inf")])
def test_bad_density_range_is_an_input_error(bad, small_camera):
    with pytest.raises(fv.InputError):
        fv.InformationMap(hills_terrain(0), small_camera, density_range_m=bad)
    if bad != float("inf"):                  # the configuration's "off"
        with pytest.raises(fv.InputError):
            InformationConfig(density_range_m=bad).validate()
