from os import PathLike
from typing import Optional, Sequence, Union

import numpy as np
import numpy.typing as npt

F32 = npt.NDArray[np.float32]

def mve(gt: F32, pred: F32) -> float: ...
def lve(gt: F32, pred: F32, lips: Sequence[int]) -> float: ...
def fdd(gt: F32, pred: F32, template: F32, upper: Sequence[int], variant: str = "pooled") -> float: ...
def mee(gt: F32, samples: F32, lips: Sequence[int]) -> Optional[float]: ...
def ce(gt: F32, samples: F32, lips: Sequence[int]) -> Optional[float]: ...
def diversity(samples: F32, seed: int = 0) -> Optional[float]: ...

class Flame:
    """The FLAME vertex layer: FLAME 2020 ``generic_model.pkl``/``.npz``, or vqface's synthetic head."""
    def __init__(self, path: Optional[Union[str, PathLike[str]]] = None) -> None: ...
    def vertices(self, params: F32, shape: Optional[F32] = None) -> F32:
        """(..., T, 103) float32 parameters (100 expression, 3 jaw axis-angle in rad) -> (..., T, V, 3) m."""
    @property
    def faces(self) -> npt.NDArray[np.uint32]:
        """(F, 3) vertex indices."""
    @property
    def n_verts(self) -> int: ...

class Model(Flame):
    """A trained run folder (``runs/NAME``), loaded once: generator, encoders, and the FLAME
    head it extends (``.vertices``, ``.faces``, ``.n_verts``)."""
    @staticmethod
    def load(
        run_dir: Union[str, PathLike[str]],
        flame: Optional[Union[str, PathLike[str]]] = None,
    ) -> "Model": ...
    def generate(
        self,
        audio: Union[str, PathLike[str], F32],
        text: Sequence[str],
        sample_rate: Optional[int] = None,
        subject: Optional[str] = None,
        samples: int = 1,
        seed: int = 0,
        baseline: Optional[str] = None,
        emotion: Optional[str] = None,
    ) -> F32:
        """(samples, T, 103) float32 at 25 fps: what ``cli generate`` writes to params.npy.

        ``audio``: a file path, or float32 samples (N,) / (N, channels) at ``sample_rate`` Hz.
        ``text``: one sentence, or several keyed over time (``"A man feels calm.@0"``).
        ``baseline``: ``faceformer``, ``codetalker``, ``facediffuser`` or ``probtalk3d``
        trained beside the run; ``emotion``: such a baseline's label ``NAME[:LEVEL]``.
        """
    @property
    def run_dir(self) -> PathLike[str]: ...
