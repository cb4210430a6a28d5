"""`mmvae/TableTop-v0`: the simulator's tabletop as a Gymnasium environment.

One episode is one unseen test scene of a preset: `reset(seed=s)` starts the scene stream of
`mmvae eval --seed s` at its scene 0, and every later `reset()` takes the stream's next scene,
so a policy run here sees the scenes `mmvae eval` runs, in its order. Each step is one 25 Hz
control step (20 physics steps at 500 Hz) toward an absolute end-effector target, executed as
the simulator replays a trajectory; after `max_steps` steps the episode is judged under both
protocols (the paper's text and the authors' code) and ends.
"""

import string

import gymnasium
import numpy as np
from gymnasium import spaces

from ._native import DEFAULT_STEPS, IMAGE_SIZE, MAX_WORDS, STEP_DIM, VOCAB, Episode, presets

ARMS = ("motors", "kinematic")
PROTOCOLS = ("paper", "code")
# Commands beyond the table are legal (the arm moves at most 4 cm per axis and step toward
# them); the box bounds what a random policy draws.
ACTION_LOW = np.array([-1.0, -1.0, -0.1, -1.0], np.float32)
ACTION_HIGH = np.array([1.0, 1.0, 1.0, 1.0], np.float32)
# The grasp point stays within the Panda's reach of its base (0.85 m; the base within 0.6 m of
# the table's centre); the gripper reads 1 open, -1 closed.
STATE_LOW = np.array([-2.0, -2.0, -2.0, -1.0], np.float32)
STATE_HIGH = np.array([2.0, 2.0, 2.0, 1.0], np.float32)


class TableTopEnv(gymnasium.Env):
    """Observation: `image` (64, 64, 3) uint8 camera image (before the first step: the image
    `mmvae eval` gives a model), `instruction` text, `tokens` (MAX_WORDS,) int64 ids padded with
    0, `state` (4,) float32 measured grasp point (m) and the gripper as last commanded (1 open,
    -1 closed), `step`.
    Action: (x, y, z, gripper) float32, an absolute grasp-point target and a gripper command
    (> 0 opens). Reward: 1.0 at the end if the episode succeeded under `reward` ("paper" or
    "code"), else 0.0; `info["verdict"]` holds both protocols' verdicts and distances.
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 25}

    def __init__(self, preset="left-2distractors", arm="motors", max_steps=DEFAULT_STEPS,
                 reward="paper", render_mode=None, render_size=128):
        if preset not in presets():
            raise ValueError(f"unknown preset {preset!r}; the 36 presets: {', '.join(presets())}")
        if arm not in ARMS:
            raise ValueError(f"unknown arm {arm!r}: expected motors or kinematic")
        if reward not in PROTOCOLS:
            raise ValueError(f"unknown reward protocol {reward!r}: expected paper or code")
        if not (isinstance(max_steps, int) and max_steps >= 1):
            raise ValueError(f"max_steps must be a positive int, got {max_steps!r}")
        if render_mode not in (None, "rgb_array"):
            raise ValueError(f"unknown render_mode {render_mode!r}: expected None or 'rgb_array'")
        self.preset, self.arm, self.max_steps, self.reward_protocol = preset, arm, max_steps, reward
        self.render_mode, self.render_size = render_mode, render_size
        self.observation_space = spaces.Dict({
            "image": spaces.Box(0, 255, (IMAGE_SIZE, IMAGE_SIZE, 3), np.uint8),
            "instruction": spaces.Text(max_length=32, min_length=0,
                                       charset=string.ascii_lowercase + " "),
            "tokens": spaces.Box(0, len(VOCAB) - 1, (MAX_WORDS,), np.int64),
            "state": spaces.Box(STATE_LOW, STATE_HIGH, dtype=np.float32),
            "step": spaces.Discrete(max_steps + 1),
        })
        self.action_space = spaces.Box(ACTION_LOW, ACTION_HIGH, dtype=np.float32)
        self._stream_seed, self._next_index = 1, 0
        self._episode = None
        self._final_frame = None
        self.scene_index = None

    def _observation(self):
        return {
            "image": self._episode.observe(),
            "instruction": self._instruction,
            "tokens": self._tokens.copy(),
            "state": np.asarray(self._episode.state, np.float32),
            "step": self._episode.steps,
        }

    def reset(self, *, seed=None, options=None):
        """`seed`: start that scene stream at scene 0 (as `mmvae eval --seed`); none: the next
        scene. `options={"index": i}` jumps to scene i of the current stream."""
        super().reset(seed=seed)
        if seed is not None:
            self._stream_seed, self._next_index = int(seed), 0
        if options and "index" in options:
            self._next_index = int(options["index"])
        self.scene_index = self._next_index
        self._episode = Episode(self.preset, self._stream_seed, self.scene_index, self.arm)
        self._next_index += 1
        # An episode's instruction is fixed: read once, not at every step.
        self._instruction = self._episode.instruction
        self._tokens = np.zeros(MAX_WORDS, np.int64)
        ids = self._episode.tokens
        self._tokens[: len(ids)] = ids
        info = {"seed": self._stream_seed, "index": self.scene_index, "scene": self._episode.scene}
        return self._observation(), info

    def step(self, action):
        if self._episode is None:
            raise RuntimeError("call reset() before step()")
        action = np.asarray(action, np.float32)
        if action.shape != (STEP_DIM,):
            raise ValueError(f"action has shape {action.shape}, expected ({STEP_DIM},)")
        self._episode.step(action.tolist())
        obs = self._observation()
        if self._episode.steps < self.max_steps:
            return obs, 0.0, False, False, {}
        # The judged world is gone: a frame of the last step is kept for render().
        self._final_frame = self._episode.frame(self.render_size) if self.render_mode else None
        verdict = self._episode.finish()
        reward = 1.0 if verdict[self.reward_protocol] else 0.0
        info = {"verdict": verdict, "scene_seed": self._episode.scene["seed"],
                "index": self.scene_index}
        self._episode = None
        return obs, reward, True, False, info

    def render(self):
        if self.render_mode != "rgb_array":
            return None
        if self._episode is not None:
            return self._episode.frame(self.render_size)
        if self._final_frame is None:
            raise RuntimeError("call reset() before render()")
        return self._final_frame
