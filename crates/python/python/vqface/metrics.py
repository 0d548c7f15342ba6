"""The published talking-face metrics (SPEC §6), computed by vqface's Rust ``metrics`` crate.

Every array is float32 (other float dtypes are converted; NaN or Inf is refused): vertex
sequences ``(T, V, 3)`` in metres, samples ``(S, T, V, 3)``, a template ``(V, 3)``, vertex
index lists for the lips and the upper face.
"""

import numpy as np

from . import _vqface

__all__ = ["mve", "lve", "fdd", "mee", "ce", "diversity"]


def _f32(name, a):
    a = np.asarray(a)
    if not np.issubdtype(a.dtype, np.floating):
        raise ValueError(f"{name}: dtype {a.dtype}, expected floating point (metres)")
    return np.ascontiguousarray(a, dtype=np.float32)


def _idx(name, i):
    i = np.asarray(i)
    if i.ndim != 1 or not np.issubdtype(i.dtype, np.integer) or (i < 0).any():
        raise ValueError(f"{name}: a 1-D array of vertex indices >= 0")
    return [int(x) for x in i]


def mve(gt, pred):
    """Mean vertex error in m: mean over frames and vertices of ||gt - pred||_2."""
    return _vqface.mve(_f32("gt", gt), _f32("pred", pred))


def lve(gt, pred, lips):
    """Lip vertex error in m^2: mean over frames of max over ``lips`` of ||gt - pred||_2^2."""
    return _vqface.lve(_f32("gt", gt), _f32("pred", pred), _idx("lips", lips))


def fdd(gt, pred, template, upper, variant="pooled"):
    """Upper-face dynamics deviation.

    ``variant="pooled"`` (the paper's code, m): mean over the ``upper`` vertices and their
    coordinates of |std_gt - std_pred|, the standard deviations over frames of (x - template).
    ``variant="sequence"`` (CodeTalker, ProbTalk3D, m^2): mean over ``upper`` of the standard
    deviation over frames of ||x - template||^2, ground truth minus prediction (signed).
    """
    return _vqface.fdd(
        _f32("gt", gt), _f32("pred", pred), _f32("template", template), _idx("upper", upper), variant
    )


def mee(gt, samples, lips):
    """Mean estimation error in m^2: the LVE of the mean of ``samples`` (S, T, V, 3)."""
    return _vqface.mee(_f32("gt", gt), _f32("samples", samples), _idx("lips", lips))


def ce(gt, samples, lips):
    """Closest expectation in m^2: the smallest LVE among ``samples`` (S, T, V, 3)."""
    return _vqface.ce(_f32("gt", gt), _f32("samples", samples), _idx("lips", lips))


def diversity(samples, seed=0):
    """Diversity in m: mean ||a - b||_2 over frames and vertices between the first and second
    half of ``samples`` (S >= 2, T, V, 3) taken in a random order drawn from ``seed``."""
    return _vqface.diversity(_f32("samples", samples), seed)
