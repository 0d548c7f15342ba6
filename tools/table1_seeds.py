#!/usr/bin/env python3
"""Table 1 over seeds as the README shows it, from one `eval --table1 --baselines --seeds N` run.

  python3 tools/table1_seeds.py RUN [PART]     PART: test (default) or unseen

Reads RUN/table1.json and prints a Markdown table: per model, the mean ± sample std (n − 1)
over its seeds of MVE and LVE divided by the mean face's (each seed's row divided, then
averaged), the raw means of MVE, LVE, MEE and Diversity, and the seeds. The mean face is
deterministic, so one row serves every seed. Refuses a table without seed rows.
"""
import json
import math
import os
import sys

SUFFIX = {"test": "", "unseen": ", unseen voice"}


def stats(xs):
    m = sum(xs) / len(xs)
    sd = math.sqrt(sum((x - m) ** 2 for x in xs) / (len(xs) - 1)) if len(xs) > 1 else float("nan")
    return m, sd


def rows_of(table, part):
    """(model, [per-seed rows], mean row) for every model with a mean row in `part`."""
    by_name = {r["model"]: r for r in table}
    suffix = SUFFIX[part]
    out = []
    for r in table:
        key = r.get("key") or {}
        seeds = key.get("seeds")
        if not (isinstance(seeds, dict) and "MeanOf" in seeds) or key.get("part") != part:
            continue
        model = r["model"][: len(r["model"]) - len(suffix)] if suffix else r["model"]
        base = model.split(", mean of ")[0]
        own = by_name.get(base + suffix)
        stage2 = "stage-2 " if base.startswith("vqface") else ""
        others = [by_name.get(f"{base}, {stage2}seed {s}{suffix}") for s in r["spread"]["seeds"][1:]]
        if own is None or None in others:
            sys.exit(f"table1_seeds.py: {base}{suffix}: a seed's row is missing")
        out.append((base, [own] + others, r))
    return out, by_name.get("mean face" + suffix)


def main():
    if len(sys.argv) not in (2, 3) or (len(sys.argv) == 3 and sys.argv[2] not in SUFFIX):
        sys.exit(__doc__)
    run = sys.argv[1]
    part = sys.argv[2] if len(sys.argv) == 3 else "test"
    path = os.path.join(run, "table1.json")
    try:
        table = json.load(open(path))
    except (OSError, ValueError) as e:
        sys.exit(f"table1_seeds.py: {path}: {e}")
    models, mean_face = rows_of(table, part)
    if not models or mean_face is None:
        sys.exit(f"table1_seeds.py: {path}: no mean-of-seeds rows ({part}); run eval --table1 --seeds N")
    print("| model | seeds | MVE ÷ mean face | LVE ÷ mean face | MVE (m) | LVE (m²) | MEE (m²) | Diversity (m) |")
    print("|---|---|---|---|---|---|---|---|")
    cell = lambda v: "–" if v is None else f"{v:.4e}"
    order = sorted(models, key=lambda m: stats([r["lve"] / mean_face["lve"] for r in m[1]])[0])
    for base, seeds, mean in order:
        mve = stats([r["mve"] / mean_face["mve"] for r in seeds])
        lve = stats([r["lve"] / mean_face["lve"] for r in seeds])
        names = ", ".join(str(s) for s in mean["spread"]["seeds"])
        print(f"| {base} | {names} | {mve[0]:.3f} ± {mve[1]:.3f} | {lve[0]:.3f} ± {lve[1]:.3f} | "
              f"{cell(mean['mve'])} | {cell(mean['lve'])} | {cell(mean['mee'])} | {cell(mean['diversity'])} |")
    print(f"| mean face | – | 1 | 1 | {cell(mean_face['mve'])} | {cell(mean_face['lve'])} | – | – |")


if __name__ == "__main__":
    main()
