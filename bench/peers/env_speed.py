#!/usr/bin/env python3
"""One environment step, side by side on one core: `mmvae/TableTop-v0` (Rapier, through the
Python package) against a PyBullet Panda tabletop with a camera, the paper's engine.

A step is what a policy's call costs: one 25 Hz control step (IK toward the target, 20 physics
steps at 500 Hz) and the 64x64 RGB camera image. PyBullet's scene mirrors ours (the Panda of
pybullet_data on a table, three small objects, fixed time step 1/500, the arm posed through
position motors, `calculateInverseKinematics` once per control step, `getCameraImage` with
the TinyRenderer at 64x64 from above). Ours is also timed in parts, so the cost of the Python
boundary shows: `Episode.step` alone (the physics and IK in Rust), `Episode.observe` (the
image), and the whole `env.step` (plus the observation dict and gymnasium's checks); PyBullet's
in its two parts too (control: IK and physics; camera).

Usage: taskset -c 1 python env_speed.py [--steps 1000] [--preset left-2distractors]
Prints one line per figure: `NAME us_per_step=...`, the median of 5 runs of STEPS steps.
"""

import argparse
import statistics
import time

import gymnasium
import numpy as np

import mmvae


def timed(fn, steps, runs=5):
    """Median over `runs` of the mean µs per call of `fn(i)` for i in 0..steps."""
    out = []
    for _ in range(runs):
        t = time.perf_counter()
        for i in range(steps):
            fn(i)
        out.append((time.perf_counter() - t) / steps * 1e6)
    return statistics.median(out)


def circle(i):
    """A target that keeps the arm moving: a slow circle above the table."""
    a = i * 0.05
    return np.array([0.1 * np.cos(a), 0.15 * np.sin(a), 0.15 + 0.05 * np.sin(2 * a), 1.0],
                    np.float32)


def ours(preset, steps):
    env = gymnasium.make("mmvae/TableTop-v0", preset=preset, max_steps=10 ** 9)
    env.reset(seed=1)
    episode = env.unwrapped._episode
    physics = timed(lambda i: episode.step(circle(i).tolist()), steps)
    image = timed(lambda i: episode.observe(), steps)
    whole = timed(lambda i: env.step(circle(i)), steps)
    return {"ours-episode-step": physics, "ours-episode-observe": image, "ours-env-step": whole}


def pybullet_scene():
    import pybullet as p
    import pybullet_data

    p.connect(p.DIRECT)
    p.setAdditionalSearchPath(pybullet_data.getDataPath())
    p.setGravity(0, 0, -9.81)
    p.setTimeStep(1 / 500)
    p.loadURDF("plane.urdf")
    p.loadURDF("table/table.urdf", [0.5, 0, -0.625], useFixedBase=True)
    panda = p.loadURDF("franka_panda/panda.urdf", [0, 0, 0], useFixedBase=True)
    for k, pos in enumerate([[0.5, -0.15, 0.03], [0.55, 0.0, 0.03], [0.5, 0.15, 0.03]]):
        p.loadURDF("cube_small.urdf" if k != 1 else "sphere_small.urdf", pos)
    view = p.computeViewMatrix([0.5, 0, 1.2], [0.5, 0, 0], [1, 0, 0])
    proj = p.computeProjectionMatrixFOV(45, 1, 0.1, 3)
    joints = list(range(7))

    def control(i):
        x, y, z, g = circle(i)
        q = p.calculateInverseKinematics(panda, 11, [0.5 + x, y, z], [1, 0, 0, 0])
        p.setJointMotorControlArray(panda, joints, p.POSITION_CONTROL, targetPositions=q[:7])
        p.setJointMotorControlArray(panda, [9, 10], p.POSITION_CONTROL,
                                    targetPositions=[0.04 * (g > 0)] * 2)
        for _ in range(20):
            p.stepSimulation()

    def camera(i):
        _, _, rgb, _, _ = p.getCameraImage(64, 64, view, proj, renderer=p.ER_TINY_RENDERER)
        return np.asarray(rgb, np.uint8).reshape(64, 64, 4)[:, :, :3]

    return p, control, camera


def bullet(steps):
    p, control, camera = pybullet_scene()
    figures = {"pybullet-control": timed(control, steps), "pybullet-camera": timed(camera, steps)}
    figures["pybullet-step"] = timed(lambda i: (control(i), camera(i)), steps)
    p.disconnect()
    return figures


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--steps", type=int, default=1000)
    ap.add_argument("--preset", default="left-2distractors")
    args = ap.parse_args()
    figures = ours(args.preset, args.steps) | bullet(args.steps)
    for name, us in figures.items():
        print(f"{name} us_per_step={us:.1f}", flush=True)
    print(f"ratio pybullet/ours (env.step) = {figures['pybullet-step'] / figures['ours-env-step']:.2f}")


if __name__ == "__main__":
    main()
