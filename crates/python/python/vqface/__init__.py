"""vqface: emotion-controllable 3D talking faces on the FLAME head, from Rust.

- ``vqface.metrics``: MVE, LVE, FDD (both published variants), MEE, CE and Diversity on NumPy
  arrays in metres, the implementation ``cli eval`` runs (SPEC §6).
- ``vqface.Flame``: the FLAME vertex layer (official FLAME 2020 ``.pkl``/``.npz``, or the
  synthetic head shipped with vqface).
- ``vqface.Model``: a trained run's generator: speech and an emotion sentence to face
  parameters, the numbers ``cli generate`` writes.
"""

from . import metrics
from ._vqface import Flame, Model

__all__ = ["Flame", "Model", "metrics"]
