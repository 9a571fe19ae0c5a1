"""The Kalman filter against values computed by hand from ByteTrack's noise model."""

from __future__ import annotations

import numpy as np
import pytest

from perception.kalman import KalmanXYAH, blocks_to_covariance, xyah_to_xyxy, xyxy_to_xyah

KF = KalmanXYAH()
Z0 = np.array([100.0, 200.0, 0.5, 80.0])  # cx, cy, a, h


def test_initiate_uses_height_relative_noise():
    mean, cov = KF.initiate(Z0)
    np.testing.assert_array_equal(mean, [100, 200, 0.5, 80, 0, 0, 0, 0])
    # std: 2 * h / 20 = 8 px on positions, 10 * h / 160 = 5 px/frame on velocities.
    np.testing.assert_allclose(np.diag(cov), [64, 64, 1e-4, 64, 25, 25, 1e-10, 25])
    assert np.count_nonzero(cov - np.diag(np.diag(cov))) == 0


def test_height_velocity_can_have_its_own_initial_weight():
    kf = KalmanXYAH(initial_velocity_weight=1.0, initial_height_velocity_weight=1.0 / 160.0)
    _, cov = kf.initiate(Z0)
    # std: h = 80 px/frame on the centre's velocities, h / 160 = 0.5 px/frame on the height's.
    np.testing.assert_allclose(np.diag(cov)[4:], [6400, 6400, 1e-10, 0.25])
    means, blocks = kf.initiate_blocks(Z0[None])
    np.testing.assert_allclose(blocks_to_covariance(blocks)[0], cov)


def test_predict_moves_by_velocity_and_adds_process_noise():
    _, cov = KF.initiate(Z0)
    mean = np.array([100.0, 200.0, 0.5, 80.0, 3.0, -2.0, 0.0, 1.0])
    new_mean, new_cov = KF.predict(mean, cov)
    np.testing.assert_allclose(new_mean, [103, 198, 0.5, 81, 3, -2, 0, 1])
    # F P F^T: position variance 64 + 25, cross term 25; Q from h = 80: (4 px)^2, (0.5 px)^2.
    np.testing.assert_allclose(np.diag(new_cov), [105, 105, 2e-4 + 1e-10, 105,
                                                  25.25, 25.25, 2e-10, 25.25])
    assert new_cov[0, 4] == pytest.approx(25.0)
    assert new_cov[4, 0] == pytest.approx(25.0)
    assert new_cov[0, 1] == 0.0
    np.testing.assert_array_equal(mean[:4], [100, 200, 0.5, 80])  # input untouched


def test_update_by_hand_on_the_x_component():
    mean, cov = KF.predict(*KF.initiate(Z0))
    z = np.array([111.0, 200.0, 0.5, 80.0])
    new_mean, new_cov = KF.update(mean, cov, z)
    # x: P = [[105, 25], [25, 25.25]], S = 105 + (80 / 20)^2 = 121, innovation 11.
    assert new_mean[0] == pytest.approx(100.0 + 105.0 / 121.0 * 11.0)
    assert new_mean[4] == pytest.approx(25.0 / 121.0 * 11.0)
    assert new_cov[0, 0] == pytest.approx(105.0 * 16.0 / 121.0)
    assert new_cov[0, 4] == pytest.approx(25.0 * 16.0 / 121.0)
    assert new_cov[4, 4] == pytest.approx(25.25 - 625.0 / 121.0)
    # The other components saw no innovation.
    np.testing.assert_allclose(new_mean[[1, 2, 3, 5, 6, 7]], [200, 0.5, 80, 0, 0, 0])


def test_project_adds_measurement_noise():
    mean, cov = KF.initiate(Z0)
    z, s = KF.project(mean, cov)
    np.testing.assert_array_equal(z, Z0)
    np.testing.assert_allclose(np.diag(s), [64 + 16, 64 + 16, 1e-4 + 1e-2, 64 + 16])


def test_batched_equals_one_by_one():
    rng = np.random.default_rng(3)
    z = np.column_stack([rng.uniform(0, 500, 6), rng.uniform(0, 500, 6),
                         rng.uniform(0.3, 2, 6), rng.uniform(20, 100, 6)])
    means, covs = KF.multi_initiate(z)
    means[:, 4:] = rng.normal(0, 2, (6, 4))
    pm, pc = KF.multi_predict(means, covs)
    meas = z + rng.normal(0, 3, z.shape)
    um, uc = KF.multi_update(pm, pc, meas)
    for i in range(6):
        m1, c1 = KF.predict(means[i], covs[i])
        np.testing.assert_allclose(pm[i], m1)
        np.testing.assert_allclose(pc[i], c1)
        m2, c2 = KF.update(m1, c1, meas[i])
        np.testing.assert_allclose(um[i], m2)
        np.testing.assert_allclose(uc[i], c2)
        np.testing.assert_allclose(uc[i], uc[i].T, atol=1e-9)


def test_blocked_form_runs_the_same_filter():
    rng = np.random.default_rng(5)
    z = np.column_stack([rng.uniform(0, 500, 7), rng.uniform(0, 500, 7),
                         rng.uniform(0.3, 2, 7), rng.uniform(20, 100, 7)])
    means, covs = KF.multi_initiate(z)
    b_means, blocks = KF.initiate_blocks(z)
    np.testing.assert_array_equal(b_means, means)
    np.testing.assert_allclose(blocks_to_covariance(blocks), covs)
    for step in range(6):  # alternate predictions and updates, with a miss on step 3
        means, covs = KF.multi_predict(means, covs)
        b_means, blocks = KF.predict_blocks(b_means, blocks)
        if step != 3:
            meas = means[:, :4] + rng.normal(0, 2, (7, 4))
            means, covs = KF.multi_update(means, covs, meas)
            b_means, blocks = KF.update_blocks(b_means, blocks, meas)
        np.testing.assert_allclose(b_means, means, rtol=1e-12, atol=1e-9)
        np.testing.assert_allclose(blocks_to_covariance(blocks), covs, rtol=1e-9, atol=1e-12)


def test_gating_distance_is_the_mahalanobis_distance():
    mean, cov = KF.initiate(Z0)
    # Projected x variance is 80: one standard deviation off in x gives distance 1.
    d = KF.gating_distance(mean, cov, [[100 + np.sqrt(80.0), 200, 0.5, 80], Z0])
    np.testing.assert_allclose(d, [1.0, 0.0], atol=1e-12)
    d2 = KF.gating_distance(mean, cov, [[100, 200 + 2 * np.sqrt(80.0), 9.0, 1.0]],
                            only_position=True)
    np.testing.assert_allclose(d2, [4.0])


def test_box_conversions_round_trip():
    xyxy = np.array([[10.0, 20.0, 50.0, 100.0]])
    xyah = xyxy_to_xyah(xyxy)
    np.testing.assert_allclose(xyah, [[30, 60, 0.5, 80]])
    np.testing.assert_allclose(xyah_to_xyxy(xyah), xyxy)


@pytest.mark.parametrize("name", ["std_weight_position", "std_weight_velocity",
                                  "std_aspect_measurement", "initial_height_velocity_weight"])
@pytest.mark.parametrize("bad", [0.0, -1.0, float("nan")])
def test_noise_weights_validated(name, bad):
    with pytest.raises(ValueError, match=name):
        KalmanXYAH(**{name: bad})
