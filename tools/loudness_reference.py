"""Independent NumPy implementation of metrics::loudness (frame levels, pauses, the clamped
envelope, the lagged jaw-loudness correlation), and the writer of its fixture.

    python3 tools/loudness_reference.py   # rewrites crates/metrics/tests/fixtures/loudness_*

The case is 3 s of made-up speech at 8 kHz: bursts of tones at several levels, a 0.6 s pause
with a noise floor, a short dip and digital silence at the end; the jaw follows the bursts'
envelope 2 frames early plus noise.
"""
import json
import os

import numpy as np

OUT = os.path.join(os.path.dirname(__file__), "..", "crates", "metrics", "tests", "fixtures")
RATE, FPS, FLOOR = 8000, 25, -100.0
BELOW, MIN_FRAMES, MARGIN, MAX_LAG = 30.0, 6, 2, 4


def frame_db(a, frames):
    out = []
    for f in range(frames):
        lo, hi = min(f * RATE // FPS, len(a)), min((f + 1) * RATE // FPS, len(a))
        if hi <= lo:
            out.append(FLOOR)
            continue
        rms = np.sqrt(np.mean(a[lo:hi].astype(np.float64) ** 2))
        out.append(max(20 * np.log10(max(rms, 1e-300)), FLOOR))
    return np.array(out)


def quiet_level(db):
    s = np.sort(db)
    i = min(max(int(np.ceil(0.95 * len(s))), 1), len(s)) - 1
    return s[i] - BELOW


def pauses(db):
    level = quiet_level(db)
    quiet = db < level
    out = np.zeros(len(db), bool)
    f = 0
    while f < len(db):
        if not quiet[f]:
            f += 1
            continue
        start = f
        while f < len(db) and quiet[f]:
            f += 1
        if f - start >= MIN_FRAMES:
            out[start + MARGIN: max(f - MARGIN, 0)] = True
    return out


def lagged(jaw, loud):
    best = None
    n = min(len(jaw), len(loud))
    for lag in range(-MAX_LAG, MAX_LAG + 1):
        if lag >= 0:
            j, l = jaw[: n - lag], loud[lag:n]
        else:
            j, l = jaw[-lag:n], loud[: n + lag]
        r = np.corrcoef(j, l)[0, 1]
        if best is None or r > best[1]:
            best = (lag, float(r))
    return best


def main():
    rng = np.random.default_rng(5)
    t = np.arange(3 * RATE) / RATE
    gain = np.zeros_like(t)
    for start, end, level in [(0.2, 0.7, 0.3), (0.75, 1.1, 0.05), (1.12, 1.3, 0.4),
                              (1.9, 2.3, 0.2), (2.34, 2.6, 0.1)]:
        gain[(t >= start) & (t < end)] = level
    audio = gain * np.sin(2 * np.pi * 220 * t) * (1 + 0.3 * np.sin(2 * np.pi * 3 * t))
    audio += rng.normal(0, 10 ** (-62 / 20), len(t)) * (t < 2.7)  # noise floor, then zeros
    audio = audio.astype(np.float32)
    frames = 3 * FPS + 2  # two frames past the audio's end
    db = frame_db(audio, frames)
    env = np.maximum(db, quiet_level(db))
    jaw = np.concatenate([env[2:], env[-2:]]) * 0.001 + rng.normal(0, 0.002, frames)
    lag, r = lagged(jaw, env)
    os.makedirs(OUT, exist_ok=True)
    np.savez(os.path.join(OUT, "loudness_case.npz"), audio=audio, jaw=jaw)
    with open(os.path.join(OUT, "loudness_expected.json"), "w") as f:
        json.dump(dict(rate=RATE, fps=FPS, frames=frames, below_speech_db=BELOW,
                       min_frames=MIN_FRAMES, margin=MARGIN, max_lag=MAX_LAG,
                       db=db.tolist(), quiet_level=float(quiet_level(db)),
                       pauses=np.flatnonzero(pauses(db)).tolist(), envelope=env.tolist(),
                       lag=lag, r=r), f, indent=1)
    print(f"{frames} frames, {int(pauses(db).sum())} in pauses, lag {lag}, r {r:.4f}")


if __name__ == "__main__":
    main()
