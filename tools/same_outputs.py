"""Show that a change leaves the results of `mechloss run` (and `mechloss evaluate`) identical to the digit.

    python tools/same_outputs.py --before main --run tormos2018 --run inline3 \
        [--evaluate lombardini15ld500 --points FILE] [--samples N]

The ``--before`` revision is checked out into a temporary folder (``git archive``); both it and this working
tree (``python -m mechloss_casadi.cli``, each with its own package on ``PYTHONPATH``) run ``mechloss run`` for
every ``--run`` engine and ``mechloss evaluate --points`` for every ``--evaluate`` engine. Every CSV file and
``summary.md`` of the two results folders are compared byte for byte (figures are not: their files carry
matplotlib metadata). One line per compared file; exit status 1 when any differs or exists on one side only.
"""

from __future__ import annotations

import argparse
import difflib
import os
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def _mechloss(package_root: Path, args: list[str]) -> None:
    env = {**os.environ, "PYTHONPATH": str(package_root)}
    subprocess.run([sys.executable, "-m", "mechloss_casadi.cli", *args], env=env, check=True, cwd=package_root,
                   stdout=subprocess.DEVNULL)


def compare_folders(before: Path, after: Path) -> list[str]:
    """One line per CSV / summary.md file of either folder: 'same', 'DIFFERS at line N' or 'only in ...'."""
    names = sorted({p.relative_to(root) for root in (before, after) for p in root.rglob("*")
                    if p.suffix == ".csv" or p.name == "summary.md"})
    lines = []
    for name in names:
        a, b = before / name, after / name
        if not (a.exists() and b.exists()):
            lines.append(f"{name}: only in {'before' if a.exists() else 'after'}")
            continue
        if a.read_bytes() == b.read_bytes():
            lines.append(f"{name}: same")
            continue
        diff = list(difflib.unified_diff(a.read_text("utf-8").splitlines(), b.read_text("utf-8").splitlines(),
                                         lineterm="", n=0))
        lines.append(f"{name}: DIFFERS: " + " | ".join(diff[2:5]))
    return lines


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--before", required=True, help="git revision to compare against (e.g. main)")
    parser.add_argument("--run", action="append", default=[], help="engine for mechloss run (repeatable)")
    parser.add_argument("--evaluate", action="append", default=[], help="engine for mechloss evaluate (repeatable)")
    parser.add_argument("--points", help="points CSV of the --evaluate runs")
    parser.add_argument("--samples", default="720", help="crank-angle samples per cycle")
    args = parser.parse_args(argv)
    if args.evaluate and not args.points:
        parser.error("--evaluate needs --points")
    jobs = [("run", e, ["run", "--engine", e]) for e in args.run]
    jobs += [("evaluate", e, ["evaluate", "--engine", e, "--points", str(Path(args.points).resolve())])
             for e in args.evaluate]
    with tempfile.TemporaryDirectory(prefix="mechloss_same_") as tmp:
        tmp = Path(tmp)
        old = tmp / "before_source"
        old.mkdir()
        archive = subprocess.run(["git", "-C", str(ROOT), "archive", args.before], check=True, capture_output=True)
        subprocess.run(["tar", "-x", "-C", str(old)], input=archive.stdout, check=True)
        report, failed = [], False
        for kind, engine, command in jobs:
            out = {side: tmp / f"{side}_{kind}_{engine}" for side in ("before", "after")}
            for side, source in (("before", old), ("after", ROOT)):
                _mechloss(source, [*command, "--samples", args.samples, "--out", str(out[side])])
            for line in compare_folders(out["before"], out["after"]):
                failed |= not line.endswith(": same")
                report.append(f"{kind} {engine} {line}")
    print("\n".join(report))
    print("identical" if not failed else "DIFFERENT")
    return int(failed)


if __name__ == "__main__":
    sys.exit(main())
