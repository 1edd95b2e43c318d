"""Views, grids, samplers and the drifting camera; every test-grid view keeps the scene in frame."""

import numpy as np
import pytest

from camvla_suite import geometry
from camvla_suite.views import DriftingCamera, Orbit, View, ViewGrid, ViewSampler

# agentview of robosuite's table arena (MuJoCo quaternion, wxyz)
AGENTVIEW_POS = np.array([0.5, 0.0, 1.35])
AGENTVIEW_QUAT_WXYZ = np.array([0.653, 0.271, 0.271, 0.653])


def _agentview_pose():
    R_mj = geometry.quat_wxyz_to_matrix(AGENTVIEW_QUAT_WXYZ / np.linalg.norm(AGENTVIEW_QUAT_WXYZ))
    return geometry.make_pose(geometry.mujoco_to_opencv_rotation(R_mj), AGENTVIEW_POS)


@pytest.fixture
def orbit():
    return Orbit.from_camera(_agentview_pose(), 45.0, surface_height=0.8)


def test_train_and_test_grids():
    assert [v.azimuth_deg for v in ViewGrid.train(15)] == [float(a) for a in range(-90, 91, 15)]
    assert len(ViewGrid.train(30)) == 7 and len(ViewGrid.train(45)) == 5
    test = ViewGrid.test(train_interval_deg=30)
    assert len(test) == 37
    assert [v.azimuth_deg for v in test.seen] == [float(a) for a in range(-90, 91, 30)]
    assert len(test.unseen) == 30 and all(v.seen is False for v in test.unseen)
    assert ViewGrid.named("train45").name == "train45"
    with pytest.raises(ValueError, match="divide"):
        ViewGrid.train(20)
    with pytest.raises(ValueError, match="unknown view grid 'side'"):
        ViewGrid.named("side")
    with pytest.raises(ValueError, match="unknown view grid 'train15_el'"):
        ViewGrid.named("train15_el")


def test_off_orbit_grids(orbit):
    low = ViewGrid.named("train30_el25")
    assert low.name == "train30_el25" and len(low) == 7 and all(v.seen for v in low)
    assert all(orbit.resolve(v).elevation_deg == 25.0 for v in low)
    far = ViewGrid.named("test_vs_train15_r1.25")
    assert len(far) == 37 and len(far.seen) == 13
    for view in far:  # 125% of the canonical distance from the pivot, same direction
        T_far, _ = orbit.camera_pose(view)
        T_on, _ = orbit.camera_pose(view.replace(radius_scale=1.0))
        pivot = np.asarray(orbit.pivot)
        np.testing.assert_allclose(T_far[:3, 3] - pivot, 1.25 * (T_on[:3, 3] - pivot), atol=1e-12)
        np.testing.assert_allclose(T_far[:3, :3], T_on[:3, :3], atol=1e-12)
    both = ViewGrid.named("canonical_el60_r0.9")
    assert orbit.resolve(both[0]).radius == pytest.approx(0.9 * orbit.radius)
    with pytest.raises(ValueError, match="radius_scale must be a finite number > 0, got 0.0"):
        View(radius_scale=0.0)


def test_azimuth_zero_reproduces_canonical_camera(orbit):
    T_canonical = _agentview_pose()
    T, fovy = orbit.camera_pose(View())
    np.testing.assert_allclose(T, T_canonical, atol=1e-9)
    assert fovy == 45.0
    # the workspace pivot lies on the optical axis, on the table plane
    assert orbit.pivot[2] == pytest.approx(0.8)
    ray = np.asarray(orbit.pivot) - T_canonical[:3, 3]
    assert np.linalg.norm(np.cross(ray, T_canonical[:3, 2])) < 1e-9


def test_orbit_geometry(orbit):
    pivot = np.asarray(orbit.pivot)
    for az in (-90.0, -35.0, 10.0, 90.0):
        T, _ = orbit.camera_pose(View(azimuth_deg=az))
        eye = T[:3, 3]
        assert np.linalg.norm(eye - pivot) == pytest.approx(orbit.radius, abs=1e-9)
        assert eye[2] - pivot[2] == pytest.approx(orbit.radius * np.sin(np.radians(orbit.elevation_deg)), abs=1e-9)
        # looks at the pivot: the pivot projects to the image centre
        uv, depth = geometry.project_points(
            geometry.intrinsics_from_fovy(45, 84, 84), geometry.pose_inverse(T), pivot[None]
        )
        np.testing.assert_allclose(uv[0], [42.0, 42.0], atol=1e-6)
        assert depth[0] == pytest.approx(orbit.radius)
        # azimuth is the angle turned about the vertical through the pivot, counter-clockwise from above
        T0, _ = orbit.camera_pose(View())
        a = T0[:3, 3] - pivot
        b = eye - pivot
        turned = np.degrees(np.arctan2(a[0] * b[1] - a[1] * b[0], a[0] * b[0] + a[1] * b[1]))
        assert turned == pytest.approx(az, abs=1e-9)


def test_view_fields_override_canonical(orbit):
    T, fovy = orbit.camera_pose(View(azimuth_deg=20, elevation_deg=50, radius=1.2, fovy_deg=60, roll_deg=10))
    pivot = np.asarray(orbit.pivot)
    assert np.linalg.norm(T[:3, 3] - pivot) == pytest.approx(1.2)
    assert np.degrees(np.arcsin((T[2, 3] - pivot[2]) / 1.2)) == pytest.approx(50)
    assert fovy == 60
    T_level, _ = orbit.camera_pose(View(azimuth_deg=20, elevation_deg=50, radius=1.2))
    assert geometry.rotation_distance_deg(T[:3, :3], T_level[:3, :3]) == pytest.approx(10, abs=1e-6)


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"elevation_deg": 95}, "elevation_deg"),
        ({"radius": -1}, "radius"),
        ({"fovy_deg": 0}, "fovy_deg"),
        ({"azimuth_deg": float("nan")}, "azimuth_deg"),
        ({"look_at_offset": (0, 1)}, "look_at_offset"),
    ],
)
def test_bad_views_rejected(kwargs, match):
    with pytest.raises(ValueError, match=match):
        View(**kwargs)


def test_sampler_ranges_and_seeding(orbit):
    sampler = ViewSampler((-45, 45), elevation_jitter_deg=5, radius_jitter=0.1, roll_jitter_deg=3, look_at_jitter=0.02)
    views = [sampler.sample(np.random.default_rng(i), orbit) for i in range(200)]
    az = np.array([v.azimuth_deg for v in views])
    assert az.min() >= -45 and az.max() <= 45 and az.std() > 20
    assert all(abs(v.elevation_deg - orbit.elevation_deg) <= 5 for v in views)
    assert all(abs(v.radius - orbit.radius) <= 0.1 for v in views)
    assert all(max(map(abs, v.look_at_offset)) <= 0.02 for v in views)
    assert sampler.sample(np.random.default_rng(3), orbit) == views[3]
    with pytest.raises(ValueError, match="roll_jitter_deg"):
        ViewSampler(roll_jitter_deg=-1)


def test_drifting_camera_is_smooth_bounded_and_starts_at_base(orbit):
    drift = DriftingCamera(azimuth_deg=10, elevation_deg=3, radius=0.03, roll_deg=2, period_steps=(50, 200))
    base = View(azimuth_deg=30)
    track = drift.track(np.random.default_rng(0), base, orbit)
    views = [track.view_at(t) for t in range(500)]
    assert views[0].azimuth_deg == pytest.approx(30) and views[0].elevation_deg == pytest.approx(orbit.elevation_deg)
    az = np.array([v.azimuth_deg for v in views])
    assert np.max(np.abs(az - 30)) <= 20 + 1e-9 and np.max(np.abs(az - 30)) > 2  # bounded, and it does move
    max_step = 2 * np.pi * 10 / 50
    assert np.max(np.abs(np.diff(az))) <= max_step + 1e-9
    poses = [orbit.camera_pose(v)[0] for v in views]
    step_rot = [
        geometry.rotation_distance_deg(a[:3, :3], b[:3, :3]) for a, b in zip(poses[:-1], poses[1:], strict=True)
    ]
    assert max(step_rot) < 2.0  # degrees per control step: smooth
    with pytest.raises(ValueError, match="period_steps"):
        DriftingCamera(period_steps=(100, 10))
