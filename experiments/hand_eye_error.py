"""Where the geometric head's hand-eye error comes from: offline per view vs closed loop per view.

Usage:
    python experiments/hand_eye_error.py outputs/bc/Lift_Panda/camvla

For one bc.py run with a geometric head, per training azimuth:

- offline: the head's rotation (deg) and translation (cm) error on the *held-out* demos' frames
  (the valid split, never trained on), rendered from that view: the states an expert visits;
- closed loop, from the run's evaluation (``eval/results.json``): the mean error over an episode
  (the rotation actually used at each step), and the error at the episode's first step, where
  the arm is at its start pose as in every demo.

If the closed-loop error is much larger than the first step's and the offline error, the cause is
the states the policy visits (distribution shift), not the view. Writes ``eval/hand_eye_error.png``
and ``eval/hand_eye_error.csv`` in the run folder.
"""

import os

os.environ.setdefault("MUJOCO_GL", "egl")

import argparse  # noqa: E402
import csv  # noqa: E402
import json  # noqa: E402
import math  # noqa: E402
from pathlib import Path  # noqa: E402


def offline_errors(policy, demos: str, views: list[str], state_frame: str, batch_size: int = 256) -> list[dict]:
    """Per view file: mean rotation / translation error of the head on the valid demos' frames."""
    import numpy as np
    import torch

    from camvla_suite import geometry
    from camvla_suite.data.dataset import DemoDataset, collate

    rows = []
    for view in views:
        ds = DemoDataset(demos, [view], chunk=policy.config.chunk, state_frame=state_frame, split="valid")
        rot, trans = [], []
        loader = torch.utils.data.DataLoader(ds, batch_size=batch_size, collate_fn=collate)  # batched gathers
        for batch in loader:
            out = policy.predict(batch)
            R_gt = batch["T_base_cam"][:, :3, :3].double().numpy()
            R = out["R_base_cam"].numpy()
            rot += [math.degrees(geometry.rotation_angle(a.T @ b)) for a, b in zip(R, R_gt, strict=True)]
            if "tau" in out:
                trans += (100 * (out["tau"].double() - batch["tau"].double()).norm(dim=-1)).tolist()
        rows.append(
            {
                "azimuth_deg": float(ds.views[0]["azimuth_deg"]),
                "offline_rot_err_deg": float(np.mean(rot)),
                "offline_trans_err_cm": float(np.mean(trans)) if trans else None,
                "offline_frames": len(ds),
            }
        )
    return rows


def main(argv=None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("run", type=Path, help="a bc.py run folder (with run.json, train/policy.pt, eval/)")
    args = parser.parse_args(argv)
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from camvla_suite.logs import setup_logging
    from policies import CamVLALite

    setup_logging()
    run = args.run
    info = json.loads((run / "run.json").read_text())
    policy = CamVLALite.load(run / "train" / "policy.pt").eval()
    if policy.geometric_head is None:
        raise ValueError(f"{run} is a {policy.config.variant!r} policy: it has no geometric head to diagnose")
    rows = offline_errors(policy, info["demos"][0], info["views"][0], policy.config.state_frame)
    results = json.loads((run / "eval" / "results.json").read_text())
    closed = {round(r["azimuth_deg"], 6): r for r in results["per_view"]}
    for row in rows:
        r = closed.get(round(row["azimuth_deg"], 6), {})
        row["closed_loop_rot_err_deg"] = r.get("rot_err_deg")
        row["closed_loop_first_step_rot_err_deg"] = r.get("rot_err_deg_first")
        row["closed_loop_trans_err_cm"] = r.get("trans_err_cm")
        row["success"] = r.get("success")
    out = run / "eval"
    with open(out / "hand_eye_error.csv", "w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=list(rows[0]))
        writer.writeheader()
        writer.writerows(rows)

    fig, axes = plt.subplots(1, 2, figsize=(11, 4))
    az = [r["azimuth_deg"] for r in rows]
    unseen = [r for r in results["per_view"] if not r["seen"]]
    for ax, key, unit in ((axes[0], "rot_err_deg", "deg"), (axes[1], "trans_err_cm", "cm")):
        ax.plot(az, [r[f"offline_{key}"] for r in rows], "o-", label="offline: held-out demo frames")
        ax.plot(az, [r[f"closed_loop_{key}"] for r in rows], "s-", label="closed loop: episode mean (seen)")
        ax.plot(
            [r["azimuth_deg"] for r in unseen],
            [r[key] for r in unseen],
            "s",
            mfc="white",
            color="C1",
            label="closed loop: unseen views",
        )
        if key == "rot_err_deg":
            ax.plot(az, [r["closed_loop_first_step_rot_err_deg"] for r in rows], "^--", label="closed loop: first step")
        ax.set_xlabel("camera azimuth (deg)")
        ax.set_ylabel(f"head {key.split('_')[0]} error ({unit})")
        ax.set_yscale("log")
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=8)
    fig.suptitle(f"{info['name']}: hand-eye error of the geometric head, offline vs closed loop")
    fig.tight_layout()
    fig.savefig(out / "hand_eye_error.png", dpi=120)
    plt.close(fig)
    for r in rows:
        print(
            f"az {r['azimuth_deg']:+6.1f}: offline {r['offline_rot_err_deg']:.2f} deg, closed loop "
            f"{r['closed_loop_rot_err_deg'] or float('nan'):.2f} deg (first step "
            f"{r['closed_loop_first_step_rot_err_deg'] or float('nan'):.2f}), success {r['success']}"
        )
    return {"rows": rows}


if __name__ == "__main__":
    main()
