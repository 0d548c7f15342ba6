#!/usr/bin/env python3
"""Writes the small fixtures the corpus and speech tests read (needs numpy, h5py, ffmpeg).

crates/corpus/tests/fixtures/emote/  EMOTE's 3DMEAD layout + MEAD audio, with one good clip
                                     per storage kind and one clip per failure the loader reports.
crates/speech/tests/fixtures/        a 1 kHz tone in every container/sample format we decode.

Run from the repository root: python3 tools/make_corpus_fixtures.py
"""
import json, os, shutil, subprocess
import numpy as np
import h5py

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
EMOTE = os.path.join(ROOT, "crates/corpus/tests/fixtures/emote")
SPEECH = os.path.join(ROOT, "crates/speech/tests/fixtures")


def ffmpeg(samples, rate, out, *codec, channels=1):
    data = np.asarray(samples, np.float32).tobytes()
    subprocess.run(["ffmpeg", "-v", "error", "-y", "-f", "f32le", "-ar", str(rate), "-ac", str(channels),
                    "-i", "-", *codec, "-map_metadata", "-1", "-fflags", "+bitexact", out], input=data, check=True)


def h5(path, t, seed, chunked):
    rng = np.random.default_rng(seed)
    exp = (rng.standard_normal((1, t, 100)) * 0.5).astype(np.float32)
    jaw = (np.abs(rng.standard_normal((1, t, 3))) * 0.05).astype(np.float32)
    shape = np.repeat((rng.standard_normal((1, 1, 300))).astype(np.float32), t, axis=1)
    os.makedirs(os.path.dirname(path), exist_ok=True)
    kw = dict(chunks=True, compression="gzip") if chunked else {}
    with h5py.File(path, "w") as f:
        f.create_dataset("exp", data=exp, **kw)
        f.create_dataset("jaw", data=jaw, **kw)
        f.create_dataset("shape", data=shape, **kw)
        f.create_dataset("global_pose", data=np.zeros((1, t, 3), np.float32))
        f.create_dataset("cam", data=np.zeros((1, t, 3), np.float32))
    return exp[0], jaw[0], shape[0, 0]


def voice(seconds, rate=48000, f0=180.0):
    t = np.arange(int(round(seconds * rate))) / rate
    return 0.3 * np.sin(2 * np.pi * f0 * t) * (0.6 + 0.4 * np.sin(2 * np.pi * 3 * t))


def emote():
    shutil.rmtree(EMOTE, ignore_errors=True)
    rec = os.path.join(EMOTE, "reconstructions/EMICA-MEAD_flame2020")
    mead = os.path.join(EMOTE, "mead")
    expected = {}

    def clip(subject, emotion, level, name, t, seed, seconds_per_frame, chunked=False, audio=True):
        path = os.path.join(rec, subject, "front", emotion, f"level_{level}", name, "shape_pose_cam.hdf5")
        exp, jaw, shape = h5(path, t, seed, chunked)
        if audio:
            a = os.path.join(mead, subject, "audio", emotion, f"level_{level}", f"{name}.m4a")
            os.makedirs(os.path.dirname(a), exist_ok=True)
            ffmpeg(voice(seconds_per_frame * t), 48000, a, "-c:a", "aac", "-b:a", "32k")
        return exp, jaw, shape

    for key, args in {
        "M003_front_angry_level2_001": ("M003", "angry", 2, "001", 50, 1, 0.0392, False),
        "W009_front_neutral_level1_002": ("W009", "neutral", 1, "002", 60, 2, 0.0392, True),
    }.items():
        exp, jaw, shape = clip(*args)
        face = np.concatenate([exp, jaw], axis=1)
        expected[key] = {"frames": int(face.shape[0]), "face_sum": float(face.astype(np.float64).sum()),
                         "face_first": [float(v) for v in face[0, :5]], "jaw_last": [float(v) for v in face[-1, 100:]],
                         "shape_first": [float(v) for v in shape[:3]]}
    clip("M003", "happy", 1, "003", 40, 3, 0.0392, audio=False)        # missing audio
    clip("M003", "sad", 3, "004", 50, 4, 0.030)                         # length mismatch
    bad = os.path.join(rec, "W009/front/angry/level_1/005/shape_pose_cam.hdf5")
    os.makedirs(os.path.dirname(bad), exist_ok=True)
    with open(bad, "wb") as f:                                          # corrupt HDF5
        f.write(b"\x89HDF\r\n\x1a\n" + bytes(range(200)))
    clip("M003", "joyful", 1, "006", 30, 6, 0.0392)                     # unknown emotion folder
    with open(os.path.join(EMOTE, "expected.json"), "w") as f:
        json.dump(expected, f, indent=1)


def speech():
    os.makedirs(SPEECH, exist_ok=True)
    rate = 44100
    t = np.arange(int(0.5 * rate)) / rate
    tone = 0.5 * np.sin(2 * np.pi * 1000 * t)
    stereo = np.stack([tone, tone], axis=1).reshape(-1)
    out = lambda n: os.path.join(SPEECH, n)
    ffmpeg(stereo, rate, out("tone_s16.wav"), "-c:a", "pcm_s16le", channels=2)
    ffmpeg(tone, rate, out("tone_s24.wav"), "-c:a", "pcm_s24le")
    ffmpeg(tone, rate, out("tone_s32.wav"), "-c:a", "pcm_s32le")
    ffmpeg(tone, rate, out("tone_f32.wav"), "-c:a", "pcm_f32le")
    ffmpeg(tone, rate, out("tone_u8.wav"), "-c:a", "pcm_u8")
    ffmpeg(stereo, rate, out("tone.flac"), "-c:a", "flac", channels=2)
    ffmpeg(tone, rate, out("tone.mp3"), "-c:a", "libmp3lame", "-b:a", "64k")
    ffmpeg(tone, 48000 if False else rate, out("tone.m4a"), "-c:a", "aac", "-b:a", "64k")
    ffmpeg(tone, rate, out("tone.ogg"), "-c:a", "libvorbis", "-q:a", "2")
    with open(out("not_audio.wav"), "w") as f:
        f.write("this is not audio\n")
    with open(out("empty.flac"), "wb") as f:
        pass
    full = open(out("tone_s16.wav"), "rb").read()
    with open(out("truncated.wav"), "wb") as f:
        f.write(full[:44 + 1001])


if __name__ == "__main__":
    emote()
    speech()
