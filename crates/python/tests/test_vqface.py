"""The vqface wheel: metrics against an independent NumPy reference and the Rust CLI,
Model.generate against `cli generate` bit for bit, the FLAME layer, bad inputs, the README.

Run by tools/test.sh (tools/python_test.sh): VQFACE_CLI names the `cli` binary of the same
build, VQFACE_ROOT the checkout.
"""

import json
import os
import pathlib
import re
import subprocess

import numpy as np
import pytest

import vqface

ROOT = pathlib.Path(os.environ.get("VQFACE_ROOT", pathlib.Path(__file__).parents[3]))
CLI = os.environ.get("VQFACE_CLI", str(ROOT / "target/release/cli"))
DATA = ROOT / "data"
AUDIO = DATA / "synthetic_talking_corpus/audio/MS01_front_angry_level1_026.flac"


def indices(name):
    return [int(x) for x in (DATA / f"synthetic_flame_head_{name}.txt").read_text().split()]


LIPS, UPPER = indices("lips"), indices("upper_face")


# --- an independent reference of SPEC §6, float64 NumPy -------------------------------------
def ref_mve(gt, pred):
    return np.linalg.norm(gt.astype(np.float64) - pred, axis=-1).mean()


def ref_lve(gt, pred, lips):
    d = ((gt.astype(np.float64)[:, lips] - pred[:, lips]) ** 2).sum(-1)
    return d.max(axis=1).mean()


def ref_fdd_pooled(gt, pred, template, upper):
    g = gt.astype(np.float64)[:, upper] - template[upper]
    p = pred.astype(np.float64)[:, upper] - template[upper]
    return np.abs(g.std(axis=0) - p.std(axis=0)).mean()


def ref_fdd_sequence(gt, pred, template, upper):
    g = ((gt.astype(np.float64)[:, upper] - template[upper]) ** 2).sum(-1).std(axis=0)
    p = ((pred.astype(np.float64)[:, upper] - template[upper]) ** 2).sum(-1).std(axis=0)
    return (g - p).mean()


def ref_mee(gt, samples, lips):
    return ref_lve(gt, samples.astype(np.float64).mean(axis=0), lips)


def ref_ce(gt, samples, lips):
    return min(ref_lve(gt, s, lips) for s in samples)


@pytest.fixture(scope="module")
def head():
    return vqface.Flame()


@pytest.fixture(scope="module")
def clips(head):
    """Ground truth and four samples: FLAME sequences of random parameters (metres)."""
    rng = np.random.default_rng(7)
    t = 30
    p = rng.normal(0, 0.5, (5, t, 103)).astype(np.float32)
    p[..., 100:] *= 0.1
    v = np.stack([head.vertices(x) for x in p])
    return v[0], v[1:]


def close(a, b, rel):
    assert abs(a - b) <= rel * max(abs(a), abs(b)), (a, b)


def test_metrics_match_an_independent_numpy_reference(head, clips):
    gt, samples = clips
    template = head.vertices(np.zeros((1, 103), np.float32))[0]
    pred = samples[0]
    close(vqface.metrics.mve(gt, pred), ref_mve(gt, pred), 1e-12)
    close(vqface.metrics.lve(gt, pred, LIPS), ref_lve(gt, pred, LIPS), 1e-12)
    close(vqface.metrics.fdd(gt, pred, template, UPPER), ref_fdd_pooled(gt, pred, template, UPPER), 1e-9)
    close(
        vqface.metrics.fdd(gt, pred, template, UPPER, variant="sequence"),
        ref_fdd_sequence(gt, pred, template, UPPER),
        1e-9,
    )
    close(vqface.metrics.mee(gt, samples, LIPS), ref_mee(gt, samples, LIPS), 1e-6)
    close(vqface.metrics.ce(gt, samples, LIPS), ref_ce(gt, samples, LIPS), 1e-12)
    d = vqface.metrics.diversity(samples, seed=3)
    pairs = [ref_mve(a, b) for a in samples for b in samples]
    assert min(pairs) <= d <= max(pairs) and d > 0


def test_metrics_equal_the_rust_cli_to_1e_12(tmp_path, head, clips):
    gt, samples = clips
    template = head.vertices(np.zeros((1, 103), np.float32))[0]
    for name, a in [("gt", gt), ("pred", samples), ("template", template)]:
        np.save(tmp_path / f"{name}.npy", a)
    for name, i in [("lips", LIPS), ("upper", UPPER)]:
        (tmp_path / f"{name}.txt").write_text("\n".join(map(str, i)))
    out = subprocess.run(
        [CLI, "metrics", "--gt", tmp_path / "gt.npy", "--pred", tmp_path / "pred.npy",
         "--template", tmp_path / "template.npy", "--lip", tmp_path / "lips.txt",
         "--upper", tmp_path / "upper.txt", "--seed", "5"],
        check=True, capture_output=True, text=True,
    ).stdout
    r = json.loads(out)
    pred = samples[0]
    close(vqface.metrics.mve(gt, pred), r["mve"], 1e-12)
    close(vqface.metrics.lve(gt, pred, LIPS), r["lve"], 1e-12)
    close(vqface.metrics.fdd(gt, pred, template, UPPER), r["fdd_pooled"], 1e-12)
    close(vqface.metrics.fdd(gt, pred, template, UPPER, "sequence"), r["fdd_sequence"], 1e-12)
    close(vqface.metrics.mee(gt, samples, LIPS), r["mee"], 1e-12)
    close(vqface.metrics.ce(gt, samples, LIPS), r["ce"], 1e-12)
    close(vqface.metrics.diversity(samples, seed=5), r["diversity"], 1e-12)


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    runs = tmp_path_factory.mktemp("runs")
    subprocess.run(
        [CLI, "train", "--preset", "tiny", "--max-clips", "20", "--epochs", "1", "--speech",
         "logmel", "--text", "hashed", "--quiet", "--runs", runs, "--name", "t"],
        check=True, capture_output=True,
    )
    return runs / "t"


@pytest.fixture(scope="module")
def model(run):
    return vqface.Model.load(run)


def write_wav(path, samples, rate):
    """16-bit PCM WAV of float samples (N, channels), as the Python standard library writes it."""
    import wave

    pcm = np.clip(np.round(samples * 32768), -32768, 32767).astype("<i2")
    with wave.open(str(path), "wb") as w:
        w.setnchannels(samples.shape[1])
        w.setsampwidth(2)
        w.setframerate(rate)
        w.writeframes(pcm.tobytes())
    return pcm.astype(np.float32) / 32768


def test_generate_equals_cli_generate_bit_for_bit(tmp_path, run):
    text = ["A man feels calm.@0", "A man feels furious.@1"]
    out = tmp_path / "gen"
    args = [CLI, "generate", "--run", run, "--audio", AUDIO, "--samples", "2", "--seed", "9",
            "--subject", "MS01", "--out", out]
    for t in text:
        args += ["--text", t]
    subprocess.run(args, check=True, capture_output=True)
    cli = np.load(out / "params.npy")
    py = vqface.Model.load(run).generate(AUDIO, text, subject="MS01", samples=2, seed=9)
    assert py.dtype == np.float32 and py.shape == cli.shape
    assert np.array_equal(py, cli)


def test_an_array_of_samples_generates_what_its_wav_file_does(tmp_path, model):
    rng = np.random.default_rng(3)
    t = np.arange(int(2.3 * 22050)) / 22050
    tone = 0.3 * np.sin(2 * np.pi * 180 * t) * (1 + np.sin(2 * np.pi * 3 * t))
    stereo = np.stack([tone, 0.5 * tone + 0.05 * rng.normal(size=t.size)], axis=1)
    samples = write_wav(tmp_path / "s.wav", stereo, 22050)
    text = ["A woman feels sad."]
    from_file = model.generate(tmp_path / "s.wav", text, samples=2, seed=4)
    from_array = model.generate(samples, text, sample_rate=22050, samples=2, seed=4)
    assert from_file.shape == (2, 57, 103)  # 2.3 s at 25 fps, the last partial frame dropped
    assert np.array_equal(from_array, from_file)
    mono = model.generate(samples[:, 0].copy(), text, sample_rate=22050, samples=2, seed=4)
    assert mono.shape == from_file.shape and not np.array_equal(mono, from_file)
    assert np.array_equal(model.vertices(from_file)[1], vqface.Flame().vertices(from_file[1]))
    assert isinstance(model, vqface.Flame) and np.array_equal(model.faces, vqface.Flame().faces)


def test_a_baseline_by_name_generates_what_cli_generate_writes(tmp_path, run, model):
    subprocess.run(
        [CLI, "train", "--model", "probtalk3d", "--preset", "tiny", "--beside", run, "--quiet"],
        check=True, capture_output=True,
    )
    out = tmp_path / "gen"
    subprocess.run(
        [CLI, "generate", "--run", run, "--audio", AUDIO, "--text", "A man is in a rage.",
         "--samples", "2", "--seed", "9", "--baseline", "probtalk3d", "--out", out],
        check=True, capture_output=True,
    )
    cli = np.load(out / "params.npy")
    py = model.generate(AUDIO, ["A man is in a rage."], samples=2, seed=9, baseline="probtalk3d")
    assert np.array_equal(py, cli)
    same = model.generate(AUDIO, ["A man."], samples=2, seed=9, baseline="probtalk3d",
                          emotion="angry:3")
    assert np.array_equal(same, cli)
    with pytest.raises(ValueError, match="not trained"):
        model.generate(AUDIO, ["A man."], baseline="codetalker")
    with pytest.raises(ValueError, match="one of faceformer"):
        model.generate(AUDIO, ["A man."], baseline="nosuch")
    with pytest.raises(ValueError, match="deterministic"):
        model.generate(AUDIO, ["A man."], baseline="faceformer", samples=2)
    with pytest.raises(ValueError, match="emotion-conditioned baseline"):
        model.generate(AUDIO, ["A man."], emotion="happy")


def test_flame_vertices_match_cli_flame(tmp_path, head):
    p = np.zeros((3, 103), np.float32)
    p[:, 0] = [0.0, 1.0, -1.0]
    p[:, 100] = [0.0, 0.1, 0.2]
    np.save(tmp_path / "p.npy", p)
    subprocess.run([CLI, "flame", "--params", tmp_path / "p.npy", "--out", tmp_path / "v.npy"],
                   check=True, capture_output=True)
    assert np.array_equal(head.vertices(p), np.load(tmp_path / "v.npy"))
    assert head.faces.shape[1] == 3 and head.faces.max() < head.n_verts


def test_bad_inputs_raise_with_the_rust_message(tmp_path, head, run):
    gt = head.vertices(np.zeros((2, 103), np.float32))
    with pytest.raises(ValueError, match=r"shape \[2, 10, 3\]"):
        vqface.metrics.mve(gt, gt[:, :10])
    bad = gt.copy()
    bad[1, 3, 0] = np.nan
    with pytest.raises(ValueError, match="non-finite"):
        vqface.metrics.mve(gt, bad)
    with pytest.raises(ValueError, match="floating point"):
        vqface.metrics.mve(gt.astype(np.int32), gt)
    with pytest.raises(ValueError, match="out of range"):
        vqface.metrics.lve(gt, gt, [10**7])
    with pytest.raises(ValueError, match="pooled"):
        vqface.metrics.fdd(gt, gt, gt[0], UPPER, variant="median")
    with pytest.raises(ValueError, match="103"):
        head.vertices(np.zeros((2, 50), np.float32))
    with pytest.raises(FileNotFoundError, match="nowhere.pkl"):
        vqface.Flame(tmp_path / "nowhere.pkl")
    with pytest.raises(FileNotFoundError, match="run.json"):
        vqface.Model.load(tmp_path)
    model = vqface.Model.load(run)
    with pytest.raises(ValueError, match="sample_rate="):
        model.generate(np.zeros(16000, np.float32), ["A man."])
    with pytest.raises(ValueError, match="sample_rate is for an array"):
        model.generate(AUDIO, ["A man."], sample_rate=16000)
    noisy = np.zeros(16000, np.float32)
    noisy[8000] = np.inf
    with pytest.raises(ValueError, match="non-finite"):
        model.generate(noisy, ["A man."], sample_rate=16000)
    with pytest.raises(ValueError, match="shorter than one face frame"):
        model.generate(np.zeros(100, np.float32), ["A man."], sample_rate=16000)
    with pytest.raises(ValueError, match="float32 samples, not float64"):
        model.generate(np.zeros(16000, np.float64), ["A man."], sample_rate=16000)
    with pytest.raises(ValueError, match="a file path or a float32 NumPy array"):
        model.generate(3.5, ["A man."])
    with pytest.raises(FileNotFoundError, match="missing.wav"):
        model.generate(tmp_path / "missing.wav", ["A man."])
    with pytest.raises(ValueError, match="after the audio's end"):
        model.generate(AUDIO, ["calm@0", "angry@600"])
    with pytest.raises(ValueError, match="samples=0"):
        model.generate(AUDIO, ["A man."], samples=0)
    # The keyword arguments: an unknown one, or one of the wrong type, is a TypeError naming it;
    # help() shows them with their defaults.
    with pytest.raises(TypeError, match="unexpected keyword argument 'sample'"):
        model.generate(AUDIO, ["A man."], sample=2)
    with pytest.raises(TypeError, match="argument seed"):
        model.generate(AUDIO, ["A man."], seed="nine")
    sig = vqface.Model.generate.__text_signature__
    assert "samples=1" in sig and "baseline=None" in sig, sig


def test_the_readme_example_runs(run):
    readme = (ROOT / "crates/python/README.md").read_text()
    code = re.search(r"```python\n(.*?)```", readme, re.S).group(1)
    code = re.sub(r'Model\.load\("[^"]*"\)', f"Model.load({str(run)!r})", code)
    code = code.replace('"speech.wav"', repr(str(AUDIO))).replace('"WS01"', '"MS01"')
    exec(compile(code, "README.md", "exec"), {})
