"""Demo files, multi-view rendering from saved states, and the training dataset."""

import json

import h5py
import numpy as np
import pytest
import torch

from camvla_suite import geometry
from camvla_suite.data import demos as demos_module
from camvla_suite.data.dataset import DemoDataset
from camvla_suite.data.demos import DemoFileError, collect_demos, expert_noise, open_demos, read_spec
from camvla_suite.data.render import render_views
from camvla_suite.views import DriftingCamera, View
from wrappers import CameraCentricAction, RandomizeCameraExtrinsics

pytestmark = pytest.mark.robosuite

VIEWS = [View(azimuth_deg=0.0), View(azimuth_deg=45.0)]


@pytest.fixture(scope="module")
def lift_demos(tmp_path_factory):
    path = tmp_path_factory.mktemp("demos") / "Lift_Panda.hdf5"
    report = collect_demos("Lift", 3, path, commit_every=2, progress=False)
    assert report.demos_in_file == 3
    files = render_views(path, VIEWS, image_size=64, progress=False)
    return path, files


def test_layout_is_robomimic_style(lift_demos):
    path, _ = lift_demos
    with open_demos(path) as f:
        data = f["data"]
        env_args = json.loads(data.attrs["env_args"])
        assert env_args["env_name"] == "Lift" and env_args["type"] == 1 and "robots" in env_args["env_kwargs"]
        assert data.attrs["instruction"] == "lift the red cube"
        names = sorted(data.keys())
        assert names == ["demo_0", "demo_1", "demo_2"]
        total = 0
        for name in names:
            demo = data[name]
            n = demo.attrs["num_samples"]
            total += n
            assert demo["states"].shape[0] == n and demo["actions"].shape == (n, 7)
            assert demo["rewards"].shape == (n,) and demo["dones"].shape == (n,) and demo["dones"][-1] == 1
            assert demo["obs/proprio"].shape == (n, 8) and demo["obs/robot0_eef_pos"].shape == (n, 3)
            assert "<mujoco" in demo.attrs["model_file"] and demo.attrs["success"]
            assert np.all(np.abs(demo["actions"][()]) <= 1.0)
        assert data.attrs["total"] == total
        train = {n.decode() for n in f["mask/train"][()]}
        valid = {n.decode() for n in f["mask/valid"][()]}
        assert train | valid == set(names) and not train & valid


def test_round_trip_states_reproduce_observations(lift_demos):
    """Restoring a saved state gives back the proprio that was stored with it."""
    path, _ = lift_demos
    with open_demos(path) as f:
        env = read_spec(f).make(camera=None)
        demo = f["data/demo_1"]
        for t in (0, 10, demo.attrs["num_samples"] - 1):
            env.unwrapped.sim.set_state_from_flattened(demo["states"][t])
            env.unwrapped.sim.forward()
            np.testing.assert_allclose(env.unwrapped._proprio(), demo["obs/proprio"][t], atol=1e-6)
        env.close()


def test_replayed_images_equal_live_images_pixel_for_pixel(lift_demos):
    path, files = lift_demos
    with open_demos(path) as f:
        spec, demo = read_spec(f), f["data/demo_0"]
        actions, seed = demo["actions"][()], int(demo.attrs["seed"])
    env = RandomizeCameraExtrinsics(spec.make(camera="agentview", image_size=64), views=VIEWS[1])
    obs, _ = env.reset(seed=seed)
    live = [obs["image"]]
    for a in actions[:-1]:
        obs, *_ = env.step(a)
        live.append(obs["image"])
    env.close()
    with h5py.File(files[1], "r") as vf:
        assert json.loads(vf.attrs["view"])["azimuth_deg"] == 45.0
        replayed = vf["demo_0/images"][()]
    assert replayed.shape == (len(actions), 64, 64, 3)
    np.testing.assert_array_equal(replayed, np.array(live))


def test_camera_frame_labels_reproduce_the_demo(lift_demos):
    path, files = lift_demos
    ds = DemoDataset(path, [files[1]], chunk=1, action_frame="camera", split="all")
    with open_demos(path) as f:
        spec, demo = read_spec(f), f["data/demo_2"]
        a_base, states, seed = demo["actions"][()], demo["states"][()], int(demo.attrs["seed"])
    first = [i for i, (_, name, t) in enumerate(ds._index) if name == "demo_2" and t == 0][0]
    labels = np.array([ds.sample(first + t)["action"][0] for t in range(len(a_base))], dtype=np.float64)
    R = ds.sample(first)["T_base_cam"][:3, :3].astype(np.float64)
    np.testing.assert_allclose(labels, geometry.base_to_camera_action(R, a_base), atol=1e-5)  # float32 labels
    env = CameraCentricAction(RandomizeCameraExtrinsics(spec.make(camera="agentview"), views=VIEWS[1]))
    env.reset(seed=seed)
    exact = geometry.base_to_camera_action(ds._T_base_cam[0]["demo_2"][:, :3, :3], a_base)  # float64 labels
    replayed = []
    for a in exact:
        replayed.append(env.unwrapped.sim.get_state().flatten())
        env.step(a)
    env.close()
    assert np.max(np.abs(np.array(replayed) - states)) <= 1e-9


def test_dataset_shapes_padding_and_splits(lift_demos):
    path, files = lift_demos
    ds = DemoDataset(path, chunk=10, action_frame="camera", state_frame="camera", split="all")
    assert len(ds.view_files) == 2 and [v["azimuth_deg"] for v in ds.views] == [0.0, 45.0]
    sample = ds[0]
    assert sample["image"].shape == (3, 64, 64) and sample["image"].dtype == torch.uint8
    assert sample["proprio"].shape == (8,) and sample["proprio"].dtype == torch.float32
    assert sample["action"].shape == (10, 7) and sample["action_is_pad"].dtype == torch.bool
    assert sample["tau"].shape == (3,) and sample["omega"].shape == (3,)
    assert sample["instruction"] == "lift the red cube"
    # the last step of a demo: one real action, then padding with the last action repeated
    last = max(i for i, (v, name, t) in enumerate(ds._index) if v == 0 and name == "demo_0")
    tail = ds[last]
    assert tail["action_is_pad"].tolist() == [False] + [True] * 9
    assert torch.equal(tail["action"][1:], tail["action"][:1].expand(9, 7))
    # camera-frame proprio is the base-frame one seen from the camera
    base = DemoDataset(path, chunk=10, split="all")[0]
    T = sample["T_base_cam"].double()
    p_cam = T[:3, :3].T @ (base["proprio"][:3].double() - T[:3, 3])
    np.testing.assert_allclose(sample["proprio"][:3].numpy(), p_cam.numpy(), atol=1e-5)
    np.testing.assert_allclose(
        geometry.axis_angle_to_matrix(sample["omega"].double().numpy()), T[:3, :3].numpy(), atol=1e-5
    )
    # splits are by demo
    train, valid = DemoDataset(path, split="train"), DemoDataset(path, split="valid")
    assert set(train.demos).isdisjoint(valid.demos) and len(train.demos) + len(valid.demos) == 3


def test_parallel_rendering_writes_the_same_files(lift_demos, tmp_path, monkeypatch):
    """workers=2 renders views in two processes: the same images and hand-eyes as in-process, and the
    progress bar counts every frame."""
    import shutil

    import camvla_suite.data.render as render

    class Bar:
        def __init__(self, total, *args, **kwargs):
            self.total, self.updates = total, []

        def update(self, n):
            self.updates.append(n)

        def close(self):
            bars.append(self)

    bars = []
    monkeypatch.setattr(render, "progress_bar", Bar)
    path, files = lift_demos
    copy = tmp_path / "copy.hdf5"
    shutil.copyfile(path, copy)
    parallel = render_views(copy, VIEWS, image_size=64, progress=False, workers=2)
    assert [p.name for p in parallel] == [p.name for p in files]
    (bar,) = bars
    assert sum(bar.updates) == bar.total > 0 and min(bar.updates) >= 0
    for a, b in zip(files, parallel, strict=True):
        with h5py.File(a, "r") as fa, h5py.File(b, "r") as fb:
            for name in ("demo_0", "demo_2"):
                np.testing.assert_array_equal(fa[name]["images"][()], fb[name]["images"][()])
                np.testing.assert_array_equal(fa[name]["T_base_cam"][()], fb[name]["T_base_cam"][()])


def test_state_dataset_needs_no_views_and_matches_the_image_one(lift_demos):
    """images=False (the privileged state policy): one sample per (demo, step), the demos' object state."""
    path, _ = lift_demos
    state = DemoDataset(path, chunk=10, split="all", images=False)
    imaged = DemoDataset(path, chunk=10, split="all", object_state=True, azimuths=[0.0])
    assert len(state) == len(imaged) and state.view_files == [] and state.object_dim == 10
    a, b = state[5], imaged[5]
    assert "image" not in a and "T_base_cam" not in a and a["object"].shape == (10,)
    for key in ("proprio", "object", "action", "action_is_pad"):
        assert torch.equal(a[key], b[key]), key
    with open_demos(path) as f:  # the stored object state of that step
        np.testing.assert_array_equal(a["object"].numpy(), f["data/demo_0/obs/object"][5])
    with pytest.raises(ValueError, match="images=False has no camera"):
        DemoDataset(path, images=False, action_frame="camera")


@pytest.mark.parametrize("action_frame, state_frame", [("base", "base"), ("camera", "base"), ("camera", "camera")])
def test_batched_gather_equals_collated_samples(lift_demos, action_frame, state_frame):
    """DemoDataset.batch (what the DataLoader gets through __getitems__) equals the samples one by
    one, collated: padding at a demo's end, camera-frame labels and proprio included."""
    from torch.utils.data import DataLoader, default_collate

    from camvla_suite.data.dataset import collate

    path, _ = lift_demos
    ds = DemoDataset(path, chunk=10, action_frame=action_frame, state_frame=state_frame, split="all", object_state=True)
    last = max(i for i, (v, name, t) in enumerate(ds._index) if v == 1 and name == "demo_1")
    indices = [0, last, 7, len(ds) - 1, last - 3]
    one_by_one, batched = default_collate([ds[i] for i in indices]), ds.batch(indices)
    assert set(one_by_one) == set(batched)
    for key, value in one_by_one.items():
        if isinstance(value, torch.Tensor):
            assert value.dtype == batched[key].dtype, key
            torch.testing.assert_close(batched[key], value, rtol=0, atol=1e-6, msg=key)
        else:
            assert list(value) == list(batched[key]), key
    loader = DataLoader(ds, batch_size=4, collate_fn=collate)
    assert next(iter(loader))["image"].shape == (4, 3, 64, 64)
    lazy = DemoDataset(path, chunk=10, split="all", in_memory=False)
    assert isinstance(lazy.__getitems__([0, 1]), list)  # images read per sample from the files


def test_lazy_matches_in_memory_and_loads_in_workers(lift_demos):
    path, _ = lift_demos
    eager, lazy = DemoDataset(path, split="all"), DemoDataset(path, split="all", in_memory=False)
    for i in (0, 17, len(eager) - 1):
        a, b = eager.sample(i), lazy.sample(i)
        assert all(np.array_equal(a[k], b[k]) for k in ("image", "action", "proprio", "omega"))
    loader = torch.utils.data.DataLoader(lazy, batch_size=16, num_workers=2, shuffle=True)
    count = sum(len(batch["image"]) for batch in loader)
    assert count == len(lazy)


def test_resume_appends_and_keeps_what_exists(tmp_path):
    path = tmp_path / "lift.hdf5"
    collect_demos("Lift", 2, path, progress=False)
    with open_demos(path) as f:
        before = {n: f["data"][n]["states"][()] for n in ("demo_0", "demo_1")}
        seeds = [int(f["data"][n].attrs["seed"]) for n in ("demo_0", "demo_1")]
    with pytest.raises(FileExistsError, match="resume"):
        collect_demos("Lift", 3, path, progress=False)
    with pytest.raises(DemoFileError, match="cannot resume"):
        collect_demos("Lift", 3, path, resume=True, robot="Sawyer", progress=False)
    with pytest.raises(DemoFileError, match="expert noise 0, not 0.1"):  # two expert behaviours in one file
        collect_demos("Lift", 3, path, resume=True, noise=0.1, progress=False)
    collect_demos("Lift", 3, path, resume=True, progress=False)
    with open_demos(path) as f:
        assert sorted(f["data"].keys()) == ["demo_0", "demo_1", "demo_2"]
        for name, states in before.items():
            np.testing.assert_array_equal(f["data"][name]["states"][()], states)
        assert int(f["data/demo_2"].attrs["seed"]) not in seeds
        assert expert_noise(f) == 0.0


def test_two_collectors_of_one_file_take_turns(tmp_path):
    """Two campaign runners starting on one task both top up its demo file: the second waits for the
    first and finds its demos, rather than appending a second copy of each (once: 200 demos in an
    n100 file)."""
    import threading

    path = tmp_path / "lift.hdf5"
    reports = []

    def collect():
        reports.append(collect_demos("Lift", 2, path, resume=True, commit_every=1, progress=False))

    threads = [threading.Thread(target=collect) for _ in range(2)]
    for thread in threads:
        thread.start()
    for thread in threads:
        thread.join(120)
    assert sorted(r.demos_added for r in reports) == [0, 2]
    with open_demos(path) as f:
        assert sorted(f["data"].keys()) == ["demo_0", "demo_1"]
        assert int(f["data"].attrs["next_episode"]) == 2


def test_file_lock_excludes_across_the_release_that_deletes_it(tmp_path):
    """The holder deletes the lock file on release; a waiter that got the deleted file must lock the
    new one, so that the next process is still kept out, and the folder is left clean."""
    import threading

    from camvla_suite.data.demos import file_lock

    target = tmp_path / "x.hdf5"
    waiter_holds, release = threading.Event(), threading.Event()

    def wait_then_hold():
        with file_lock(target) as held:
            assert held
            waiter_holds.set()
            release.wait(30)

    with file_lock(target) as held:
        assert held
        with file_lock(target, blocking=False) as other:
            assert not other
        thread = threading.Thread(target=wait_then_hold)
        thread.start()
        thread.join(0.3)
        assert not waiter_holds.is_set()
    assert waiter_holds.wait(30)
    with file_lock(target, blocking=False) as other:
        assert not other  # the waiter holds it, deleted file or not
    release.set()
    thread.join(30)
    with file_lock(target, blocking=False) as held:
        assert held
    assert list(tmp_path.iterdir()) == []


def test_a_view_another_process_renders_is_waited_for_not_rendered_twice(lift_demos, tmp_path):
    """A view whose lock another process holds is skipped, the free views are rendered meanwhile, and
    the file the other process wrote is taken as it is once its lock is released."""
    import shutil
    import threading

    from camvla_suite.data.demos import file_lock
    from camvla_suite.data.render import views_dir

    path, files = lift_demos
    copy = tmp_path / "copy.hdf5"
    shutil.copyfile(path, copy)
    out = views_dir(copy)
    busy, free = out / files[0].name, out / files[1].name
    result = []
    with file_lock(busy) as held:
        assert held
        thread = threading.Thread(target=lambda: result.append(render_views(copy, VIEWS, image_size=64, workers=1)))
        thread.start()
        for _ in range(600):  # the free view is rendered while the busy one is held
            if free.exists():
                break
            thread.join(0.1)
        assert free.exists() and not busy.exists() and thread.is_alive()
        shutil.copyfile(files[0], busy)  # "the other process" finishes its view
        written = busy.stat().st_mtime_ns
    thread.join(120)
    assert not thread.is_alive() and [p.name for p in result[0]] == [p.name for p in files]
    assert busy.stat().st_mtime_ns == written  # taken as it was, not rendered again


def test_crash_mid_write_loses_nothing_already_written(tmp_path, monkeypatch):
    path = tmp_path / "lift.hdf5"
    collect_demos("Lift", 2, path, progress=False)
    original = path.read_bytes()
    calls = []

    def failing_write(data, name, episode):
        calls.append(name)
        if len(calls) == 2:  # the second demo of the commit: the first one is already in the temp file
            raise RuntimeError("simulated crash")
        return real_write(data, name, episode)

    real_write = demos_module.write_demo
    monkeypatch.setattr(demos_module, "write_demo", failing_write)
    with pytest.raises(RuntimeError, match="simulated crash"):
        collect_demos("Lift", 4, path, resume=True, commit_every=2, progress=False)
    assert path.read_bytes() == original  # the previous file is intact
    assert sorted(p.name for p in tmp_path.iterdir()) == ["lift.hdf5"]  # no temp file left behind
    with open_demos(path) as f:
        assert len(f["data"]) == 2


def test_first_collection_crash_leaves_no_file(tmp_path, monkeypatch):
    def crash(*args, **kwargs):
        raise RuntimeError("boom")

    monkeypatch.setattr(demos_module, "write_demo", crash)
    with pytest.raises(RuntimeError, match="boom"):
        collect_demos("Lift", 1, tmp_path / "new.hdf5", progress=False)
    assert list(tmp_path.iterdir()) == []


def test_drifting_camera_is_rendered_per_step(lift_demos):
    path, _ = lift_demos
    (drift_file,) = render_views(
        path, View(), image_size=32, drift=DriftingCamera(azimuth_deg=20, period_steps=(10, 20))
    )
    assert drift_file.name.startswith("drift")
    ds = DemoDataset(path, drift=True, split="all")
    T = ds._T_base_cam[0]["demo_0"]
    steps = [geometry.rotation_distance_deg(a[:3, :3], b[:3, :3]) for a, b in zip(T[:-1], T[1:], strict=True)]
    assert min(steps) > 1e-4  # the camera moved at every step
    # camera-frame labels use each step's own rotation
    ds_cam = DemoDataset(path, drift=True, split="all", chunk=3, action_frame="camera")
    with open_demos(path) as f:
        a_base = f["data/demo_0/actions"][()]
    np.testing.assert_allclose(
        ds_cam.sample(0)["action"], geometry.base_to_camera_action(T[:3, :3, :3], a_base[:3]), atol=1e-5
    )


@pytest.mark.parametrize(
    "kwargs, error, match",
    [
        ({"task": "Wipe"}, ValueError, "unknown task 'Wipe'; registered tasks"),
        ({"n_demos": 0}, ValueError, "n_demos"),
    ],
)
def test_bad_collection_arguments(tmp_path, kwargs, error, match):
    args = {"task": "Lift", "n_demos": 1, "path": tmp_path / "x.hdf5", "progress": False, **kwargs}
    with pytest.raises(error, match=match):
        collect_demos(**args)


def test_foreign_and_corrupt_files_are_refused(tmp_path, lift_demos):
    junk = tmp_path / "junk.hdf5"
    junk.write_bytes(b"not an hdf5 file at all")
    with pytest.raises(DemoFileError, match="not a readable HDF5"):
        open_demos(junk)
    foreign = tmp_path / "foreign.hdf5"
    with h5py.File(foreign, "w") as f:
        f.create_group("data")
    with pytest.raises(DemoFileError, match="not a camvla demo file"):
        open_demos(foreign)
    with pytest.raises(DemoFileError, match="not a camvla demo file"):
        collect_demos("Lift", 2, foreign, resume=True, progress=False)
    path, _ = lift_demos
    with pytest.raises(ValueError, match="action_frame"):
        DemoDataset(path, action_frame="world")
    with pytest.raises(ValueError, match="no rendered views"):
        DemoDataset(path, azimuths=[12.5])
