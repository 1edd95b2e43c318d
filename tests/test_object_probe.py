"""experiments/object_probe.py: the auxiliary head's position errors per object-state slice, split by demo."""

from __future__ import annotations

import json
import sys

import numpy as np
import pytest
import torch

from tests.conftest import ROOT
from tests.fakes import tiny_policy_options

sys.path.insert(0, str(ROOT / "experiments"))
import object_probe  # noqa: E402


def test_slice_errors_are_distances_in_cm_per_slice():
    truth = np.zeros((4, 6))
    predicted = np.zeros((4, 6))
    predicted[:, 0] = [0.01, 0.02, 0.03, 0.04]  # 1-4 cm off in x on the first slice
    predicted[:, 3:6] = [0.0, 0.03, 0.04]  # 5 cm off on the second
    errors = object_probe.slice_errors(predicted, truth, {"a_pos": slice(0, 3), "a_to_b": slice(3, 6)})
    assert errors["a_pos"]["median_cm"] == pytest.approx(2.5) and errors["a_pos"]["frames"] == 4
    assert errors["a_to_b"] == {"median_cm": pytest.approx(5.0), "p90_cm": pytest.approx(5.0), "frames": 4}


@pytest.mark.robosuite
def test_a_head_that_outputs_its_mean_errs_by_each_positions_distance_from_it(debug_lift_data, tmp_path):
    """Zero the head's last layer: it then predicts object_mean, so each slice's error is the
    distance of the true position from that mean; checked against the demos' own object state."""
    from camvla_suite.data.dataset import DemoDataset
    from policies import CamVLALite, PolicyConfig

    demos = debug_lift_data / "lift.hdf5"
    views = sorted(str(p) for p in (debug_lift_data / "lift.views").glob("*.hdf5"))
    size = int(views[0].rsplit("_", 1)[-1].split("x")[0])
    policy = CamVLALite(PolicyConfig(**{**tiny_policy_options(image_size=size), "object_dim": 10}))
    last = [m for m in policy.object_head.modules() if isinstance(m, torch.nn.Linear)][-1]
    with torch.no_grad():
        last.weight.zero_()
        last.bias.zero_()
        policy.object_mean.copy_(torch.linspace(0.0, 0.9, 10))
    run = tmp_path / "run"
    policy.save(run / "train" / "policy.pt")
    info = {"demos": [str(demos)], "views": [views], "config": {"env": {"task": "Lift", "robot": "Panda"}}}
    (run / "run.json").write_text(json.dumps(info))

    out = object_probe.probe(run, frames=10**6)  # every frame of each split
    slices = object_probe.position_slices("Lift")
    assert set(slices) == {"cube_pos", "gripper_to_cube_pos"}
    mean = policy.object_mean.numpy()
    for split in ("train", "valid"):
        truth = DemoDataset(demos, split=split, images=False, object_state=True)
        objects = np.stack([truth[i]["object"] for i in range(len(truth))])
        for name, s in slices.items():
            expected = np.median(100 * np.linalg.norm(objects[:, s] - mean[s], axis=-1))
            assert out["splits"][split]["errors"][name]["median_cm"] == pytest.approx(expected, rel=1e-5)
        assert out["splits"][split]["demos"] == len(truth.demos) >= 1
