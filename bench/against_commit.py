"""Any bench of this folder run on another commit and on this checkout, in turns, with the ratio of every figure.

    python bench/against_commit.py e4b1531 -- bench/policy_speed.py --presets small paper --sizes 64 --threads 1 --repeats 3
    python bench/against_commit.py e4b1531 --rounds 3 -- bench/env_throughput.py --sizes 64 --frames 1000 --rounds 1

The other commit is checked out once into a temporary git worktree; each round runs the command there (its own
bench script and package, ``PYTHONPATH`` set to it, checked) and then here. The outputs are lined up line by line by
their words (a line's numbers replaced by ``#``): each line that both give is printed as this checkout gives it
(the median of its rounds), followed by ``| x<ratio>`` per number (this checkout / the other commit, medians). A ratio
below 1 on a time, or above 1 on a rate, is this checkout being faster. Lines only one side prints are listed apart.
This is how "not worse than before by more than noise" is measured: both sides in one run, under the same load.
"""

from __future__ import annotations

import argparse
import os
import re
import signal
import statistics
import subprocess
import sys
import tempfile
from collections import defaultdict
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
LOG_LINE = re.compile(r"^\W*\d{4}-\d\d-\d\d[ T]\d\d:\d\d")
NUMBER = re.compile(r"-?\d+(?:\.\d+)?(?:e[-+]?\d+)?")


def skeleton(line: str) -> str:
    """A line's words, its numbers replaced by ``#`` (how the two sides' lines are matched).

    Examples:
        >>> skeleton(" small    64    0.531  1.2x")
        'small # # #x'
    """
    return NUMBER.sub("#", " ".join(line.split()))


def numbers(line: str) -> list[float]:
    """Every number in ``line``, in order.

    Examples:
        >>> numbers("small 64 0.531 1e-3")
        [64.0, 0.531, 0.001]
    """
    return [float(x) for x in NUMBER.findall(line)]


def run(command: list[str], tree: Path) -> list[str]:
    """The command's stdout lines, run in ``tree`` with its package first on the path."""
    env = {**os.environ, "PYTHONPATH": str(tree) + os.pathsep + os.environ.get("PYTHONPATH", "")}
    out = subprocess.run([sys.executable, *command], cwd=tree, env=env, capture_output=True, text=True)
    if out.returncode:
        raise SystemExit(f"{' '.join(command)} failed in {tree} (exit {out.returncode}):\n{out.stderr[-2000:]}")
    # the figures, not log records (a library logging to stdout: a timestamp, colour codes)
    return [line for line in out.stdout.splitlines() if line.strip() and "\x1b[" not in line and not LOG_LINE.match(line)]


def check_package(tree: Path) -> None:
    """Refuses to go on when ``tree``'s python does not import its own ``torchrl_vg`` (an editable install elsewhere first)."""
    found = run(["-c", "import torchrl_vg, pathlib; print(pathlib.Path(torchrl_vg.__file__).resolve().parent.parent)"], tree)[-1]
    if Path(found) != tree.resolve():
        raise SystemExit(f"in {tree} python imports torchrl_vg from {found}: the comparison would run one package twice")


def compare(other: dict[str, list[list[float]]], here: dict[str, list[list[float]]], lines: dict[str, str]) -> list[str]:
    """The report's lines: each shared line as this checkout prints it (medians), with this / other per number."""
    report, only = [], []
    for key, line in lines.items():
        if key not in other or key not in here:
            only.append(f"  ({'here' if key in here else 'other commit'} only) {line}")
            continue
        mine = [statistics.median(v) for v in zip(*here[key])]
        theirs = [statistics.median(v) for v in zip(*other[key])]
        ratios = [f"x{a / b:.2f}" if b else "-" for a, b in zip(mine, theirs)]
        values = iter(mine)  # this checkout's medians in place of one round's numbers
        text = NUMBER.sub(lambda m: f"{next(values):g}", line)
        report.append(f"{text}   | {' '.join(ratios)}")
    return report + only


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("commit", help="the commit to compare with (anything git rev-parse takes)")
    parser.add_argument("--rounds", type=int, default=2, help="turns of (other commit, this checkout)")
    argv = sys.argv[1:]
    cut = argv.index("--") if "--" in argv else len(argv)
    args, command = parser.parse_args(argv[:cut]), argv[cut + 1:]  # after --: the bench and its own arguments
    if not command or not command[0].startswith("bench/"):
        parser.error(f"give the bench to run after --, e.g. -- bench/policy_speed.py --sizes 64 (got {command or 'nothing'})")
    signal.signal(signal.SIGTERM, lambda *_: sys.exit(143))  # a kill still removes the worktree (the finally below)
    with tempfile.TemporaryDirectory() as tmp:
        tree = Path(tmp) / "tree"
        try:
            subprocess.run(["git", "-C", str(ROOT), "worktree", "add", "--detach", "-q", str(tree), args.commit], check=True)
            check_package(tree)
            check_package(ROOT)
            sides: dict[str, dict[str, list[list[float]]]] = {"other": defaultdict(list), "here": defaultdict(list)}
            lines: dict[str, str] = {}
            for r in range(args.rounds):
                for side, where in (("other", tree), ("here", ROOT)):
                    print(f"round {r + 1}/{args.rounds}: {side} ({args.commit if side == 'other' else 'this checkout'})", flush=True)
                    seen: dict[str, int] = defaultdict(int)
                    for line in run(command, where):
                        if NUMBER.search(line):  # keyed by its words and their occurrence (rows that differ by a size only)
                            key = f"{skeleton(line)} [{seen[skeleton(line)]}]"
                            seen[skeleton(line)] += 1
                            sides[side][key].append(numbers(line))
                            if side == "here" or key not in lines:
                                lines[key] = line
            print(f"\n{' '.join(command)}: this checkout (medians of {args.rounds} rounds) | this / {args.commit} per number")
            print("\n".join(compare(sides["other"], sides["here"], lines)))
        finally:
            subprocess.run(["git", "-C", str(ROOT), "worktree", "remove", "--force", str(tree)], check=False, capture_output=True)
            subprocess.run(["git", "-C", str(ROOT), "worktree", "prune"], check=False)  # a worktree cut short while being added


if __name__ == "__main__":
    main()
