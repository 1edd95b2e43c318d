"""Env steps/s of residual PPO against the raw env, measured in the same run (one process, one core).

Four loops on the same env stack (Lift / Panda, 84 px, a random training view per episode):

- ``raw``: the env alone, random actions;
- ``bc_chunks``: the BC policy acting, chunks of ``n_action_steps`` (one network pass per chunk);
- ``bc_every_step``: the same weights re-planning every step (what a per-step PPO actor costs);
- ``residual_rollout``: the residual env (BC chunks + the residual observation) with the SB3 actor
  sampling an action every step: PPO's rollout collection;
- ``ppo_loop``: ``FineTunePPO.learn`` end to end (collection and the updates), one env.

The loops alternate over ``--rounds`` and the medians are compared; printed as ratios to ``raw``.
``--json PATH`` writes them.

Usage:
    python benchmarks/ppo_throughput.py --init outputs/competence/Lift_Panda/camvla/seed0/train/policy.pt
"""

from __future__ import annotations

import argparse
import logging
import os
import time

os.environ.setdefault("MUJOCO_GL", "egl")

import camvla_suite  # noqa: E402, F401  (first: its process-wide settings must precede torch's import)

# isort: split
import numpy as np  # noqa: E402
import torch  # noqa: E402

from camvla_suite.logs import setup_logging, write_json  # noqa: E402

log = logging.getLogger("ppo_throughput")


def env_stack(init: str, object_obs: bool, head: bool = True):
    from camvla_suite.envs import make_env
    from camvla_suite.views import ViewGrid
    from policies import CamVLALite
    from wrappers.stack import camera_stack

    bc = CamVLALite.load(init).eval()
    env = make_env("Lift", image_size=bc.config.image_size, terminate_on_success=True, object_obs=object_obs)
    hand_eye = None
    if bc.config.action_frame == "camera":
        hand_eye = bc.predict_hand_eye if head else "ground_truth"
    env = camera_stack(
        env,
        ViewGrid.named("train15"),
        state_frame=bc.config.state_frame,
        action_frame=bc.config.action_frame,
        hand_eye=hand_eye,
    )
    return env, bc


def timed(step, reset, steps: int) -> float:
    reset()
    start = time.perf_counter()
    for _ in range(steps):
        if step():
            reset()
    return steps / (time.perf_counter() - start)


def loops(init: str, instruction: str):
    from stable_baselines3.common.vec_env import DummyVecEnv

    from policies.ppo import FineTunePPO
    from policies.residual import ResidualActorCritic, ResidualEnv, residual_policy_kwargs

    rng = np.random.default_rng(0)
    out = {}

    env, _ = env_stack(init, object_obs=False, head=False)  # random actions: the ground-truth rotation
    out["raw"] = (lambda: any(env.step(rng.uniform(-1, 1, 7))[2:4]), lambda: env.reset())

    for name, k in (("bc_chunks", None), ("bc_every_step", 1)):
        env_b, bc = env_stack(init, object_obs=False)
        if k is not None:
            bc.config = bc.config.replace(n_action_steps=k)
        state = {}

        def reset(env_b=env_b, bc=bc, state=state):
            state["obs"], _ = env_b.reset()
            bc.reset(instruction)

        def step(env_b=env_b, bc=bc, state=state):
            state["obs"], _, term, trunc, _ = env_b.step(bc.select_action(state["obs"]))
            return term or trunc

        out[name] = (step, reset)

    env_r, bc = env_stack(init, object_obs=True)
    residual_env = ResidualEnv(env_r, bc, instruction, 0.1, 150)
    actor = ResidualActorCritic(
        residual_env.observation_space, residual_env.action_space, lambda _: 3e-4, **residual_policy_kwargs(-1.0)
    )
    r_state = {}

    def r_reset():
        r_state["obs"], _ = residual_env.reset()

    def r_step():
        obs = {k: torch.as_tensor(v)[None] for k, v in r_state["obs"].items()}
        with torch.no_grad():
            action, _, _ = actor(obs)
        r_state["obs"], _, term, trunc, _ = residual_env.step(action[0].numpy())
        return term or trunc

    out["residual_rollout"] = (r_step, r_reset)

    env_p, bc_p = env_stack(init, object_obs=True)
    venv = DummyVecEnv([lambda: ResidualEnv(env_p, bc_p, instruction, 0.1, 150)])
    model = FineTunePPO(
        ResidualActorCritic,
        venv,
        n_steps=512,
        batch_size=256,
        n_epochs=10,
        policy_kwargs=residual_policy_kwargs(-1.0),
        critic_warmup_max_steps=0,
        device="cpu",
    )
    out["ppo_loop"] = model
    return out


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--init", required=True, help="a BC policy.pt (CamVLA: camera-frame actions)")
    parser.add_argument("--steps", type=int, default=512, help="env steps per loop per round")
    parser.add_argument("--rounds", type=int, default=3)
    parser.add_argument("--json", default=None)
    args = parser.parse_args(argv)
    setup_logging()
    torch.set_num_threads(1)
    from camvla_suite.tasks import get_task

    runs = loops(args.init, get_task("Lift").instruction)
    rates: dict[str, list[float]] = {name: [] for name in runs}
    for r in range(args.rounds):
        for name, loop in runs.items():
            if name == "ppo_loop":
                start = time.perf_counter()
                loop.learn(args.steps, reset_num_timesteps=False)
                rates[name].append(args.steps / (time.perf_counter() - start))
            else:
                rates[name].append(timed(*loop, args.steps))
            log.info("round %d %s: %.1f env steps/s", r, name, rates[name][-1])
    medians = {name: float(np.median(v)) for name, v in rates.items()}
    result = {
        "env_steps_per_s": medians,
        "ratio_to_raw": {name: medians[name] / medians["raw"] for name in medians},
        "rounds": rates,
        "steps": args.steps,
    }
    for name, value in medians.items():
        print(f"{name:>18}: {value:6.1f} env steps/s  ({value / medians['raw']:.2f}x raw)")
    if args.json:
        write_json(args.json, result)


if __name__ == "__main__":
    main()
