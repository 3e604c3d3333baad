"""Mutation testing of the physics and calibration modules with mutmut, one module group at a time.

    python tools/mutation.py GROUP [--every K] [--workdir DIR]

GROUP is a key of `GROUPS` (or ``all``, run one after another). Each group mutates its own files and runs
only its own test files (the fast subset that exercises them; mutmut further narrows each mutant to the
tests that reach the mutated function). ``--every K`` runs every K-th mutant of the group (a fixed,
reproducible sample; 1 = all). The committed tree (``git archive HEAD``) is copied to DIR (default
/tmp/mutmut_GROUP, outside the repository), so the worktree is never touched; results are printed per
module as killed / survived / other (timeout, suspicious, segfault), and the survivors listed for
`mutmut show NAME` in DIR. docs/testing.md records the scores and the reasons for equivalent survivors.
"""

from __future__ import annotations

import argparse
import collections
import re
import shutil
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent

#: group → (files to mutate, test files that exercise them)
GROUPS: dict[str, tuple[list[str], list[str]]] = {
    "tribology": (["mechloss_casadi/tribology.py"],
                  ["tests/test_tribology.py", "tests/test_independent_valvetrain.py", "tests/test_valvetrain.py",
                   "tests/test_mutation_survivors.py"]),
    "valvetrain": (["mechloss_casadi/components/valvetrain.py"],
                   ["tests/test_valvetrain.py", "tests/test_independent_valvetrain.py",
                    "tests/test_mutation_survivors.py"]),
    "piston": (["mechloss_casadi/components/piston.py"],
               ["tests/test_piston.py", "tests/test_independent_traces.py", "tests/test_mutation_survivors.py"]),
    "bearings": (["mechloss_casadi/components/bearings.py"],
                 ["tests/test_bearings.py", "tests/test_mutation_survivors.py"]),
    "pumps": (["mechloss_casadi/components/coolant_pump.py", "mechloss_casadi/components/oil_pump.py",
               "mechloss_casadi/components/fuel_pump.py"],
              ["tests/test_pumps.py", "tests/test_auxiliaries.py", "tests/test_mutation_survivors.py"]),
    "engine": (["mechloss_casadi/engine/kinematics.py", "mechloss_casadi/engine/dynamics.py",
                "mechloss_casadi/engine/pressure.py", "mechloss_casadi/engine/blowby.py",
                "mechloss_casadi/engine/traces.py"],
               ["tests/test_kinematics.py", "tests/test_dynamics.py", "tests/test_pressure.py",
                "tests/test_blowby.py", "tests/test_independent_traces.py", "tests/test_mutation_survivors.py"]),
    "calibration": (["mechloss_casadi/calibration.py"],
                    ["tests/test_calibration.py", "tests/test_independent_calibration.py"]),
    "model": (["mechloss_casadi/model.py"],
              ["tests/test_model.py", "tests/test_independent_traces.py", "tests/test_parameters.py",
               "tests/test_mutation_survivors.py"]),
}


def _config(files: list[str], tests: list[str]) -> str:
    quote = lambda xs: "[" + ", ".join(f'"{x}"' for x in xs) + "]"  # noqa: E731
    return ("\n[tool.mutmut]\nsource_paths = [\"mechloss_casadi\"]\n"
            f"only_mutate = {quote(files)}\nalso_copy = [\"mechloss_casadi/data/\"]\n"
            "pytest_add_cli_args = [\"-p\", \"no:cacheprovider\", \"-q\"]\n"
            f"pytest_add_cli_args_test_selection = {quote(tests)}\n")


def _prepare(workdir: Path, files: list[str], tests: list[str]) -> None:
    shutil.rmtree(workdir, ignore_errors=True)
    workdir.mkdir(parents=True)
    archive = subprocess.run(["git", "-C", str(ROOT), "archive", "HEAD"], check=True, capture_output=True).stdout
    subprocess.run(["tar", "-x", "-C", str(workdir)], input=archive, check=True)
    pyproject = workdir / "pyproject.toml"
    text = re.sub(r"\n\[tool\.mutmut\].*?(?=\n\[|\Z)", "", pyproject.read_text(), flags=re.S)
    pyproject.write_text(text + _config(files, tests))


def _results(workdir: Path) -> dict[str, str]:
    out = subprocess.run(["mutmut", "results", "--all", "true"], cwd=workdir, capture_output=True, text=True).stdout
    pairs = (line.strip().rsplit(": ", 1) for line in out.splitlines() if ": " in line)
    return {name: status for name, status in pairs}


def run_group(group: str, every: int, workdir: Path) -> dict[str, collections.Counter]:
    files, tests = GROUPS[group]
    _prepare(workdir, files, tests)
    # generate the mutants and the per-test stats without running any mutant
    subprocess.run(["mutmut", "run", "__no_mutant__"], cwd=workdir, capture_output=True)
    names = sorted(_results(workdir))
    sample = names[::every]
    for i in range(0, len(sample), 200):   # keep the command line short
        subprocess.run(["mutmut", "run", *sample[i:i + 200]], cwd=workdir, capture_output=True)
    status = _results(workdir)
    counts: dict[str, collections.Counter] = collections.defaultdict(collections.Counter)
    for name in sample:
        module = name.split(".x", 1)[0]
        counts[module][status.get(name, "missing")] += 1
    print(f"# group {group}: {len(sample)} of {len(names)} mutants (every {every}), tests {tests}")
    for module, c in sorted(counts.items()):
        killed, survived = c["killed"], c["survived"]
        other = sum(c.values()) - killed - survived
        score = killed / max(killed + survived, 1)
        print(f"{module}: killed {killed}, survived {survived}, other {other} {dict(c)}; score {score:.1%}")
    for name in sample:
        if status.get(name) == "survived":
            print("  survived:", name)
    sys.stdout.flush()
    return counts


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("group", choices=[*GROUPS, "all"])
    ap.add_argument("--every", type=int, default=1, help="run every K-th mutant (default 1: all)")
    ap.add_argument("--workdir", type=Path, default=None, help="copy of the tree to mutate (default /tmp/mutmut_GROUP)")
    args = ap.parse_args(argv)
    for group in GROUPS if args.group == "all" else [args.group]:
        run_group(group, args.every, args.workdir or Path(f"/tmp/mutmut_{group}"))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
