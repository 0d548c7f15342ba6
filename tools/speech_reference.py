#!/usr/bin/env python3
"""Independent NumPy reference for Whisper's log-mel front end (no librosa, no torch).

Writes crates/speech/tests/fixtures/logmel_reference.json: a deterministic input signal
(chirp + noise, 0.3 s at 16 kHz) and its (frames, 80) log-mel.
"""
import json, os
import numpy as np

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def hz_to_mel(f):
    f = np.asarray(f, np.float64)
    f_sp, min_log_hz = 200.0 / 3, 1000.0
    mels = f / f_sp
    min_log_mel = min_log_hz / f_sp
    logstep = np.log(6.4) / 27.0
    return np.where(f >= min_log_hz, min_log_mel + np.log(np.maximum(f, 1e-12) / min_log_hz) / logstep, mels)


def mel_to_hz(m):
    m = np.asarray(m, np.float64)
    f_sp, min_log_hz = 200.0 / 3, 1000.0
    min_log_mel = min_log_hz / f_sp
    logstep = np.log(6.4) / 27.0
    return np.where(m >= min_log_mel, min_log_hz * np.exp(logstep * (m - min_log_mel)), f_sp * m)


def mel_filters(sr=16000, n_fft=400, n_mels=80):
    fftfreqs = np.fft.rfftfreq(n_fft, 1.0 / sr)
    mel_f = mel_to_hz(np.linspace(hz_to_mel(0.0), hz_to_mel(sr / 2), n_mels + 2))
    fdiff = np.diff(mel_f)
    ramps = mel_f[:, None] - fftfreqs[None, :]
    lower = -ramps[:-2] / fdiff[:-1, None]
    upper = ramps[2:] / fdiff[1:, None]
    w = np.maximum(0, np.minimum(lower, upper))
    return w * (2.0 / (mel_f[2:n_mels + 2] - mel_f[:n_mels]))[:, None]


def log_mel(audio, n_fft=400, hop=160):
    window = 0.5 - 0.5 * np.cos(2 * np.pi * np.arange(n_fft) / n_fft)
    x = np.pad(audio.astype(np.float64), n_fft // 2, mode="reflect")
    n = 1 + (len(x) - n_fft) // hop
    frames = np.stack([x[i * hop:i * hop + n_fft] * window for i in range(n)])
    power = np.abs(np.fft.rfft(frames, axis=1)) ** 2
    power = power[:-1]
    mel = power @ mel_filters().T
    log_spec = np.log10(np.maximum(mel, 1e-10))
    log_spec = np.maximum(log_spec, log_spec.max() - 8.0)
    return (log_spec + 4.0) / 4.0


if __name__ == "__main__":
    rng = np.random.default_rng(5)
    t = np.arange(4800) / 16000
    audio = (0.4 * np.sin(2 * np.pi * (200 + 3000 * t) * t) + 0.01 * rng.standard_normal(len(t))).astype(np.float32)
    out = log_mel(audio)
    path = os.path.join(ROOT, "crates/speech/tests/fixtures/logmel_reference.json")
    with open(path, "w") as f:
        json.dump({"audio": [float(v) for v in audio], "frames": int(out.shape[0]),
                   "logmel": [round(float(v), 6) for v in out.reshape(-1)]}, f)
    print(path, out.shape)
