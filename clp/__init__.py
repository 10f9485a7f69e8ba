"""Closed Loop Primitives (CLPs): learning, recognition and generation of actions.

Notation (the paper's):
    x, ẋ, ẍ   position, velocity, acceleration of the end effector (metres, seconds)
    g         goal position; the goal-centred state is z = [x − g, ẋ]      (eq. 6)
    f(z, W)   the learned forcing term, here an LWPR model                  (eq. 5)
    w_f       weighting factor exp(−∫h dt), which decays from 1 to 0       (eq. 7–9)
    rs        recognition signals, a softmax of negative cumulative errors (eq. 11–12)
    Υ         decision threshold on rs_top1 / rs_top2

For one's own arrays: ``ClosedLoopPrimitive().fit(demos).rollout(x0, goal)``, and
``Recognizer(fit_actions({...}), objects)`` (:mod:`clp.closed_loop_primitive`).

The package is pure numpy math (numba for LWPR's inner loops); it never imports
the server, the simulator or the 3-D scene.
"""

from importlib.metadata import PackageNotFoundError
from importlib.metadata import version as _distribution_version

from clp.closed_loop_primitive import (
    ClosedLoopPrimitive,
    Recognizer,
    assemble_model_set,
    fit_actions,
)
from clp.evaluation import Condition, EvaluationResult, evaluate
from clp.learning import ModelSet, TrainingConfig, train_model_set
from clp.lwpr import LWPR, LWPRConfig
from clp.model_io import load_model_set, save_model_set
from clp.preprocess import SmoothingConfig
from clp.primitive import Generator, PrimitiveConfig, rollout
from clp.recognition import Decision, OnlineRecognizer, RecognitionConfig, recognize
from clp.recordings import Dataset, Recording, read_dataset, read_recording, write_dataset

try:
    __version__: str = _distribution_version("clp-game")
except PackageNotFoundError:  # a checkout on sys.path, not installed
    __version__ = "0.0.0+unknown"
del PackageNotFoundError, _distribution_version

__all__ = [
    "LWPR",
    "ClosedLoopPrimitive",
    "Condition",
    "Dataset",
    "Decision",
    "EvaluationResult",
    "Generator",
    "LWPRConfig",
    "ModelSet",
    "OnlineRecognizer",
    "PrimitiveConfig",
    "RecognitionConfig",
    "Recognizer",
    "Recording",
    "SmoothingConfig",
    "TrainingConfig",
    "__version__",
    "assemble_model_set",
    "evaluate",
    "fit_actions",
    "load_model_set",
    "read_dataset",
    "read_recording",
    "recognize",
    "rollout",
    "save_model_set",
    "train_model_set",
    "write_dataset",
]
