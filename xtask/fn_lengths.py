"""The longest functions of the workspace, in lines from `fn` to its closing brace.

`python3 xtask/fn_lengths.py [N] [--over L]`: the N longest (default 15), or every one
over L lines. Library crates are `crates/*/src` but `flow-cli`; the binaries
(`flow-cli`, `xtask`, `xtask/lab`) are listed apart. A function ends at the first line holding only
`}` at its own indentation (rustfmt's layout).
"""
import glob
import re
import sys

FN = re.compile(r"^(\s*)(pub(\([^)]*\))? )?(const )?(async )?(unsafe )?fn (\w+)")


def lengths(path):
    lines = open(path).read().split("\n")
    out = []
    for i, line in enumerate(lines):
        m = FN.match(line)
        if not m:
            continue
        indent = m.group(1)
        j = i
        while j < len(lines) and not lines[j].rstrip().endswith(("{", ";")):
            j += 1
        if j == len(lines) or lines[j].rstrip().endswith(";"):
            continue  # a declaration without a body
        k = j + 1
        while k < len(lines) and lines[k] != indent + "}":
            k += 1
        out.append((k - i + 1, path, m.group(7)))
    return out


def main():
    args = sys.argv[1:]
    over = None
    if "--over" in args:
        over = int(args[args.index("--over") + 1])
        del args[args.index("--over"):args.index("--over") + 2]
    top = int(args[0]) if args else 15
    files = glob.glob("crates/*/src/**/*.rs", recursive=True) + glob.glob("xtask/**/src/**/*.rs", recursive=True)
    found = sorted((f for p in files for f in lengths(p)), reverse=True)
    binary = lambda p: p.startswith(("crates/flow-cli/", "xtask/"))
    for title, keep in [("library", lambda p: not binary(p)), ("binaries", binary)]:
        rows = [f for f in found if keep(f[1])]
        rows = [f for f in rows if f[0] > over] if over is not None else rows[:top]
        print(f"{title}:")
        for n, path, name in rows:
            print(f"  {n:4} {path} {name}")


if __name__ == "__main__":
    main()
