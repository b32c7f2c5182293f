"""Similarity registration of a reconstruction's cloud to a scan (open3d FPFH + RANSAC over a
scale search, ICP): the true similarity is recovered, and a scan that does not determine it
is refused, never answered with a wrong frame."""

from __future__ import annotations

import numpy as np
import pytest
from fixtures.corner_cloud import corner_cloud
from scipy.spatial.transform import Rotation

from descloc.pointcloud.registration import (
    RegistrationError,
    RegistrationOptions,
    register_similarity,
)

pytestmark = pytest.mark.slow

SCALE = 0.137  # model units per metre: the reconstruction's arbitrary scale
ROTATION = Rotation.from_euler("zyx", [47.0, -20.0, 115.0], degrees=True).as_matrix()
SHIFT = np.array([3.0, -7.0, 2.0])
OPTIONS = RegistrationOptions(max_points=60_000, scale_steps=7, seed=0)


def _corner_pair(n_scan: int, n_mvs: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(scan in metres, the same surfaces sampled again with 1 cm noise, that in model units)."""
    scan = corner_cloud(n_scan, seed=0)
    mvs = corner_cloud(n_mvs, seed=1)
    mvs = mvs + np.random.default_rng(2).normal(0.0, 0.01, mvs.shape)
    return scan, mvs, SCALE * mvs @ ROTATION.T + SHIFT


@pytest.fixture(scope="module")
def clouds() -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    return _corner_pair(60_000, 40_000)


def _errors(result, model: np.ndarray, truth: np.ndarray) -> np.ndarray:
    return np.linalg.norm(result.apply(model) - truth, axis=1)


def test_the_true_similarity_is_recovered(clouds) -> None:
    scan, mvs, model = clouds
    result = register_similarity(model, scan, OPTIONS)
    assert result.scale * SCALE == pytest.approx(1.0, abs=0.005)  # scale within 0.5 %
    assert np.median(_errors(result, model, mvs)) < 0.01
    np.testing.assert_allclose(result.rotation, ROTATION.T, atol=2e-3)
    assert result.report["problems"] == [] and result.fitness > 0 and result.overlap > 0


def test_a_partly_overlapping_scan_is_aligned_right_or_refused(clouds) -> None:
    """Cropped to 70 % of the scene the scan still fixes the frame; cropped to half, a shrunk
    model laid on the ground covers it as well as the true placement, and that is refused
    as ambiguous rather than guessed."""
    scan, mvs, model = clouds
    x = scan[:, 0]
    result = register_similarity(model, scan[x < np.quantile(x, 0.7)], OPTIONS)
    assert result.scale * SCALE == pytest.approx(1.0, abs=0.005)
    assert np.median(_errors(result, model, mvs)) < 0.01
    with pytest.raises(RegistrationError, match="ambiguous"):
        register_similarity(model, scan[x < np.median(x)], OPTIONS)


def test_corresponding_points_replace_the_search(clouds) -> None:
    """Where the search is ambiguous (the half scan), three corresponding points (a pillar's
    foot, a box corner, a facade corner) start the ICP and give the right frame."""
    scan, mvs, model = clouds
    x = scan[:, 0]
    picked = np.array([[6.0, 5.0, 0.0], [2.0, 9.0, 0.0], [0.0, 0.0, 6.0]])
    noisy = picked + np.random.default_rng(3).normal(0, 0.05, picked.shape)  # by hand: 5 cm
    initial = {
        "model_points": (SCALE * noisy @ ROTATION.T + SHIFT).tolist(),
        "scan_points": picked.tolist(),
    }
    options = RegistrationOptions(**{**OPTIONS.__dict__, "initial": initial})
    result = register_similarity(model, scan[x < np.median(x)], options)
    assert result.report["start"] == "initial"
    assert result.scale * SCALE == pytest.approx(1.0, abs=0.005)
    assert np.median(_errors(result, model, mvs)) < 0.01


def test_a_scan_of_something_else_is_refused(clouds) -> None:
    _, _, model = clouds
    rng = np.random.default_rng(4)
    blob = rng.normal(size=(30_000, 3))
    blob = 5.0 * blob / np.linalg.norm(blob, axis=1, keepdims=True)  # a 5 m sphere
    with pytest.raises(RegistrationError) as err:
        register_similarity(model, blob, RegistrationOptions(max_points=60_000, scale_steps=3))
    assert err.value.report["problems"]


def test_bad_initial_points_are_one_clear_error(clouds) -> None:
    scan, _, model = clouds
    options = RegistrationOptions(
        **{**OPTIONS.__dict__, "initial": {"model_points": [[0, 0, 0]], "scan_points": [[1, 1, 1]]}}
    )
    with pytest.raises(RegistrationError, match="at least 3"):
        register_similarity(model, scan, options)


def test_a_model_covering_a_sliver_of_the_scan_is_refused_for_overlap(clouds) -> None:
    """A reconstruction of a 6 m x 6 m patch (ground, a pillar) placed right on the scan: all
    of it lies on the scan and the residual is small, but it covers 3 % of the scan, too
    little to trust the frame it gives the rest; refused for that alone."""
    scan, mvs, _ = clouds
    keep = (mvs[:, 0] > 3) & (mvs[:, 0] < 9) & (mvs[:, 1] > 2) & (mvs[:, 1] < 8)
    model = SCALE * mvs[keep] @ ROTATION.T + SHIFT
    q = Rotation.from_matrix(ROTATION.T).as_quat()  # x, y, z, w of scan_from_model
    initial = {"scale": 1 / SCALE, "rotation_wxyz": [q[3], *q[:3]],
               "translation": (-(ROTATION.T @ SHIFT) / SCALE).tolist()}  # fmt: skip
    options = RegistrationOptions(max_points=20_000, seed=0, initial=initial)
    with pytest.raises(RegistrationError) as err:
        register_similarity(model, scan, options)
    report = err.value.report
    assert len(report["problems"]) == 1 and str(err.value) == report["problems"][0]
    assert str(err.value).startswith("the aligned model cloud covers only 3% of the scan")
    assert 0.01 < report["overlap"] < options.min_overlap
    assert report["fitness_half_voxel"] > 2 * options.min_fitness  # most of it on the scan
    assert report["scale"] * SCALE == pytest.approx(1.0, abs=0.01)  # at the right scale


# the cheap set below: small clouds, one scale, a coarser voxel (about a second a registration),
# on one thread (repeatable: the tests compare registrations)
SMALL = RegistrationOptions(
    voxel_rel=0.04, scale_steps=1, ransac_iterations=5_000, max_points=20_000, seed=0, threads=1
)


@pytest.fixture(scope="module")
def small() -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    return _corner_pair(10_000, 5_000)


def _as_array(result) -> np.ndarray:
    return np.r_[result.scale, result.rotation.ravel(), result.translation]


def test_open3d_runs_on_the_threads_given(small, monkeypatch) -> None:
    """``threads`` bounds open3d's CPU threads (TBB, open3d.utility.set_max_threads) during
    the feature, RANSAC and ICP calls, and the limit before the call is restored after it."""
    import open3d as o3d

    from descloc.pointcloud import registration

    scan, _, model = small
    seen: list[int] = []
    ransac = o3d.pipelines.registration.registration_ransac_based_on_feature_matching
    icp = o3d.pipelines.registration.registration_icp

    def spy(f):
        def wrapped(*args, **kwargs):
            seen.append(o3d.utility.get_max_threads())
            return f(*args, **kwargs)

        return wrapped

    monkeypatch.setattr(registration, "_features", spy(registration._features))
    reg = o3d.pipelines.registration
    monkeypatch.setattr(reg, "registration_ransac_based_on_feature_matching", spy(ransac))
    monkeypatch.setattr(reg, "registration_icp", spy(icp))
    before = o3d.utility.get_max_threads()
    for threads in (1, 2):
        seen.clear()
        result = register_similarity(
            model, scan, RegistrationOptions(**{**SMALL.__dict__, "threads": threads})
        )
        assert len(seen) >= 4 and set(seen) == {threads}
        assert result.report["threads"] == threads
        assert o3d.utility.get_max_threads() == before


def test_one_thread_gives_the_same_bits_every_time(small) -> None:
    """open3d's RANSAC draws its samples from one shared generator in whichever thread asks
    first, so on several threads a seed does not fix the result (the last digits differ);
    on one thread (``threads=1``, what ``deterministic: true`` gives) three runs agree bit
    for bit."""
    scan, _, model = small
    assert SMALL.threads == 1
    runs = [_as_array(register_similarity(model, scan, SMALL)) for _ in range(3)]
    for run in runs[1:]:
        np.testing.assert_array_equal(run, runs[0])
