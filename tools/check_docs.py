"""The documentation's links: every relative link of README.md, ARCHITECTURE.md, docs/ and the
crates' READMEs names a file that exists and, with `#anchor`, a heading of it (GitHub's
anchor rule); README.md stays a five-minute read (≤ 250 lines). Run by tools/test.sh.
"""

import glob
import os
import re
import sys

MAX_README_LINES = 250


def anchors(path):
    """GitHub's anchors of a Markdown file's headings (outside code fences)."""
    out, fence = set(), False
    for line in open(path, encoding="utf-8"):
        if line.startswith("```"):
            fence = not fence
        if not fence and re.match(r"#+ ", line):
            text = re.sub(r"[^\w\- ]", "", line.lstrip("#").strip().lower())
            out.add(text.replace(" ", "-"))
    return out


def broken(files):
    """(file, link, why) of every link that does not resolve."""
    for f in files:
        text = open(f, encoding="utf-8").read()
        for m in re.finditer(r"\]\(([^)#\s]*)(#[^)\s]+)?\)", text):
            path, anchor = m.group(1), m.group(2)
            if re.match(r"[a-z]+:", path):
                continue
            target = os.path.normpath(os.path.join(os.path.dirname(f), path)) if path else f
            if not os.path.exists(target):
                yield f, m.group(0), "no such file"
            elif anchor and target.endswith(".md") and anchor[1:] not in anchors(target):
                yield f, m.group(0), f"no heading {anchor} in {target}"


def main():
    os.chdir(os.path.join(os.path.dirname(__file__), ".."))
    files = ["README.md", "ARCHITECTURE.md"] + sorted(glob.glob("docs/*.md"))
    files += sorted(glob.glob("crates/*/README.md"))
    bad = list(broken(files))
    for f, link, why in bad:
        print(f"check_docs: {f}: {link}: {why}", file=sys.stderr)
    n = sum(1 for _ in open("README.md", encoding="utf-8"))
    if n > MAX_README_LINES:
        print(f"check_docs: README.md has {n} lines (at most {MAX_README_LINES}): move detail to docs/", file=sys.stderr)
        bad.append(("README.md", "", "too long"))
    if bad:
        sys.exit(1)
    print(f"check_docs: {len(files)} files, every link resolves; README.md {n} lines")


if __name__ == "__main__":
    main()
