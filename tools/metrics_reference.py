"""Independent NumPy implementation of the talking-face metrics (SPEC.md §6), written the way
the published evaluation scripts compute them, and the writer of crates/metrics' fixtures.

    python3 tools/metrics_reference.py     # rewrites crates/metrics/tests/fixtures/

The Diversity halves depend on the Rust RNG, so the fixture gives the permutation each clip
uses and the test feeds it to the Rust side's `diversity_with_order`.
"""
import json
import os

import numpy as np

OUT = os.path.join(os.path.dirname(__file__), "..", "crates", "metrics", "tests", "fixtures")


def lve_frames(gt, pred, lips):
    return np.max(np.sum((gt[:, lips] - pred[:, lips]) ** 2, axis=2), axis=1)


def fdd_sequence(gt, pred, template, upper):
    def motion_std(x):
        m = x[:, upper] - template[upper]
        return np.mean(np.std(np.sum(m ** 2, axis=2), axis=0))
    return motion_std(gt) - motion_std(pred)


def main():
    rng = np.random.default_rng(11)
    V, S = 30, 6
    template = rng.normal(0, 0.05, (V, 3))
    lips = sorted(rng.choice(V, 8, replace=False).tolist())
    upper = sorted(rng.choice(V, 10, replace=False).tolist())
    clips = []
    for T in (7, 12, 5):
        gt = template + rng.normal(0, 0.002, (T, V, 3))
        preds = gt[None] + rng.normal(0, 0.001, (S, T, V, 3))
        clips.append((gt.astype(np.float32), preds.astype(np.float32)))
    g64 = [(g.astype(np.float64), p.astype(np.float64)) for g, p in clips]
    t64 = template.astype(np.float32).astype(np.float64)

    per_clip, orders = [], []
    all_gt = np.concatenate([g for g, _ in g64])
    all_pred = np.concatenate([p[0] for _, p in g64])
    for i, (g, p) in enumerate(g64):
        order = rng.permutation(S).tolist()
        orders.append(order)
        a, b = p[order[: S // 2]], p[order[S // 2:]]
        per_clip.append(dict(
            mve=float(np.mean(np.linalg.norm(g - p[0], axis=2))),
            lve=float(np.mean(lve_frames(g, p[0], lips))),
            fdd_sequence=float(fdd_sequence(g, p[0], t64, upper)),
            mee=float(np.mean(lve_frames(g, p.mean(0), lips))),
            ce=float(min(np.mean(lve_frames(g, s, lips)) for s in p)),
            diversity=float(np.mean(np.linalg.norm(a - b, axis=3))),
        ))
    frames_lve = np.concatenate([lve_frames(g, p[0], lips) for g, p in g64])
    frames_mee = np.concatenate([lve_frames(g, p.mean(0), lips) for g, p in g64])
    std_gt = np.std(all_gt[:, upper] - t64[upper], axis=0)
    std_pred = np.std(all_pred[:, upper] - t64[upper], axis=0)
    total = dict(
        mve=float(np.mean(np.linalg.norm(all_gt - all_pred, axis=2))),
        lve=float(np.mean(frames_lve)),
        fdd_sequence=float(np.mean([c["fdd_sequence"] for c in per_clip])),
        fdd_pooled=float(np.mean(np.abs(std_gt - std_pred))),
        mee=float(np.mean(frames_mee)),
        ce=float(np.mean([c["ce"] for c in per_clip])),
        diversity=float(np.mean([c["diversity"] for c in per_clip])),
    )
    os.makedirs(OUT, exist_ok=True)
    arrays = {"template": template.astype(np.float32)}
    for i, (g, p) in enumerate(clips):
        arrays[f"gt{i}"] = g
        arrays[f"pred{i}"] = p
    np.savez(os.path.join(OUT, "metrics_case.npz"), **arrays)
    with open(os.path.join(OUT, "metrics_expected.json"), "w") as fh:
        json.dump(dict(lips=lips, upper=upper, orders=orders, clips=per_clip, total=total), fh, indent=1)
    print("wrote", sorted(os.listdir(OUT)))


if __name__ == "__main__":
    main()
