"""Closed-loop evaluation of any Python policy through `mmvae/TableTop-v0`, reported as
`mmvae eval` reports it (its eval.json: both protocols, the reach curve, every trial)."""


import numpy as np

from ._native import CURVE_THRESHOLDS, DEFAULT_STEPS, Model


class ModelPolicy:
    """A model file as a policy: at an episode's first step it generates the whole trajectory
    from the camera image and the instruction (as `mmvae eval` does), then returns its steps in
    turn (the last one held). `scored_draws`, `draw_seed`: as `Model.generate`."""

    def __init__(self, model, scored_draws=0, draw_seed=1):
        self.model = model if isinstance(model, Model) else Model(model)
        self.scored_draws, self.draw_seed = scored_draws, draw_seed
        self.has_language = self.model.info["config"].get("language") is not None
        self.plan = None

    def __call__(self, obs):
        if obs["step"] == 0 or self.plan is None:
            words = [int(t) for t in obs["tokens"] if t != 0] if self.has_language else None
            self.plan = self.model.generate(obs["image"], words, scored_draws=self.scored_draws,
                                            draw_seed=self.draw_seed)
        return self.plan[min(obs["step"], len(self.plan) - 1)]


def evaluate(policy, preset, trials=500, seed=1, arm="motors", steps=DEFAULT_STEPS):
    """Run `policy(observation) -> action` on test scenes 0..trials of `seed` and return the
    record of `mmvae eval --preset P --trials N --seed S --arm A --steps K` (its eval.json
    fields; `caption_accuracy` is None: captioning is a model's, not a policy's)."""
    import gymnasium

    env = gymnasium.make("mmvae/TableTop-v0", preset=preset, arm=arm, max_steps=steps)
    per_trial = []
    try:
        for i in range(trials):
            obs, start = env.reset(seed=seed) if i == 0 else env.reset()
            scene = start["scene"]
            done = False
            while not done:
                obs, _, done, truncated, info = env.step(policy(obs))
                done = done or truncated
            per_trial.append({"index": i, "scene_seed": info["scene_seed"],
                              "verdict": info["verdict"],
                              "object": scene["objects"][scene["target"]]["kind"],
                              "caption_correct": None})
    finally:
        env.close()

    def frac(ok):
        return sum(1 for t in per_trial if ok(t)) / max(trials, 1)

    return {
        "preset": preset,
        "trials": trials,
        "seed": seed,
        "steps_executed": steps,
        "arm": arm,
        "grasp_assist": any(t["verdict"]["grasp_assist"] for t in per_trial),
        "scored_draws": getattr(policy, "scored_draws", 0),
        "accuracy_paper": frac(lambda t: t["verdict"]["paper"]),
        "accuracy_code": frac(lambda t: t["verdict"]["code"]),
        "caption_accuracy": None,
        "reach_curve": [
            # compared in float32, as the simulator measures and `mmvae eval` compares
            (th, frac(lambda t, th=th: np.float32(t["verdict"]["distances"]["reach_euclidean"])
                      < np.float32(th)))
            for th in CURVE_THRESHOLDS
        ],
        "per_trial": per_trial,
    }
