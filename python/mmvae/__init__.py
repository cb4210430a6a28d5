"""mmvae: multimodal VAEs for vision-language-action robot manipulation, from Python.

- `Model(path)`: a model file; `generate`, `caption`, `encode` on numpy arrays (the runtime,
  called directly, with the GIL released).
- `gymnasium.make("mmvae/TableTop-v0", preset=..., arm=...)`: the simulator's 36 presets
  (`mmvae.env`), registered on import.
- `evaluate(policy, preset, trials, seed)`: closed-loop accuracy of any policy, as `mmvae eval`
  reports it (`mmvae.evaluation`); `ModelPolicy(model)`: a model file as such a policy.
- `load_dataset(dir)`: a dataset folder of `mmvae data gen` as numpy arrays.
- `python -m mmvae.onnx MODEL -o DIR`: ONNX graphs of a model's generate and caption paths.
"""

from ._native import (
    CURVE_THRESHOLDS,
    DEFAULT_STEPS,
    FORMAT_VERSION,
    IMAGE_SIZE,
    MAX_WORDS,
    STEP_DIM,
    VOCAB,
    Episode,
    Error,
    Model,
    load_dataset,
    presets,
)
from .evaluation import ModelPolicy, evaluate

__all__ = [
    "CURVE_THRESHOLDS",
    "DEFAULT_STEPS",
    "FORMAT_VERSION",
    "IMAGE_SIZE",
    "MAX_WORDS",
    "STEP_DIM",
    "VOCAB",
    "Episode",
    "Error",
    "Model",
    "ModelPolicy",
    "evaluate",
    "load_dataset",
    "presets",
]


def _register():
    import gymnasium

    if "mmvae/TableTop-v0" not in gymnasium.registry:
        gymnasium.register(id="mmvae/TableTop-v0", entry_point="mmvae.env:TableTopEnv")


_register()
