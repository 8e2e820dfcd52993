#!/usr/bin/env python3
"""The documentation and `skyreg COMMAND --help` agree: every option a command's help lists is
written somewhere in README.md or docs/, and every option on a documented `skyreg COMMAND ...` line
(in a code block) is one that command's help lists. Also: README.md stays under 15 KB and links every
docs page, and every relative link points to a file. Usage: check_docs.py SKYREG SOURCE_DIR"""
import glob
import os
import re
import subprocess
import sys

skyreg, src = sys.argv[1], sys.argv[2]
commands = ["gps", "eval", "eval-merge", "info", "synth", "intrinsics", "register", "bench", "build",
            "model run", "model info", "model convert", "train"]
pages = sorted(glob.glob(os.path.join(src, "docs", "*.md")) + glob.glob(os.path.join(src, "docs", "notes", "*.md")))
readme = os.path.join(src, "README.md")
texts = {p: open(p, encoding="utf-8").read() for p in [readme] + pages}
everything = "\n".join(texts.values())
problems = []
option = re.compile(r"(?<![\w-])--[a-z][a-z0-9-]*")


def help_options(cmd):
    out = subprocess.run([skyreg] + cmd.split() + ["--help"], capture_output=True, text=True, check=True).stdout
    return {o for o in option.findall(out) if o != "--help"}


helps = {c: help_options(c) for c in commands}
for c, opts in helps.items():
    for o in sorted(opts):
        if not re.search(re.escape(o) + r"(?![\w-])", everything):
            problems.append(f"skyreg {c}: {o} is in --help but in no page of README.md or docs/")

# Documented command lines: in ``` blocks, a line starting with `skyreg CMD` and the indented lines
# continuing it (after a trailing backslash, or a synopsis's indented option lines).
for path, text in texts.items():
    in_block, current = False, None
    for line in text.split("\n"):
        if line.startswith("```"):
            in_block, current = not in_block, None
            continue
        if not in_block:
            continue
        m = re.match(r"skyreg (model \w+|[a-z-]+)", line)
        if m:
            current = m.group(1) if m.group(1) in helps else None
            if current is None and not m.group(1).startswith("model"):
                problems.append(f"{os.path.relpath(path, src)}: unknown command 'skyreg {m.group(1)}'")
        elif not line.startswith(" "):
            current = None
        if current:
            code = line.split("#")[0]
            for o in option.findall(code):
                if o not in helps[current]:
                    problems.append(f"{os.path.relpath(path, src)}: skyreg {current} has no option {o} ({line.strip()[:60]})")

size = os.path.getsize(readme)
if size >= 15 * 1024:
    problems.append(f"README.md is {size} bytes, over 15 KB")
for p in pages:
    rel = os.path.relpath(p, src)
    if rel.startswith("docs/notes/"):
        rel = "docs/notes/"
    if f"({rel})" not in texts[readme] and f"({rel}" not in texts[readme]:
        problems.append(f"README.md does not link {rel}")

# Every relative link points to a file that exists.
for path, text in texts.items():
    for target in re.findall(r"\]\(([^)#\s]+)", text):
        if "://" in target:
            continue
        if not os.path.exists(os.path.join(os.path.dirname(path), target)):
            problems.append(f"{os.path.relpath(path, src)}: link to {target}, which does not exist")

for p in problems:
    print(p)
print(f"{len(problems)} problems; {sum(map(len, helps.values()))} options of {len(commands)} commands checked")
sys.exit(1 if problems else 0)
