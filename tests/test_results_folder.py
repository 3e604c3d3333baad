"""Results folders never destroy data: only a folder mechloss wrote is replaced; anything else is refused with
one line; interrupted runs (SIGINT, SIGTERM, kill -9) leave every folder as it was."""

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from mechloss_casadi.cli import main
from mechloss_casadi.report import MARKER, results_folder

RUN = ["run", "--samples", "36"]


def _snapshot(folder: Path) -> dict[str, bytes]:
    return {str(p.relative_to(folder)): p.read_bytes() for p in sorted(folder.rglob("*")) if p.is_file()}


def _one_error_line(capsys, *words: str) -> str:
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and "Traceback" not in err, err
    assert err.startswith("mechloss: error: "), err
    for word in words:
        assert word in err, err
    return err


def _user_folder(path: Path) -> dict[str, bytes]:
    path.mkdir(parents=True, exist_ok=True)
    (path / "thesis.docx").write_bytes(b"four years of work")
    (path / "data").mkdir(exist_ok=True)
    (path / "data" / "bench.csv").write_text("speed_rpm\n1000\n")
    return _snapshot(path)


def _hidden(parent: Path) -> list[str]:
    return sorted(p.name for p in parent.iterdir() if p.name.startswith("."))


def test_out_dot_is_refused_and_the_current_folder_untouched(tmp_path, monkeypatch, capsys):
    before = _user_folder(tmp_path / "work")
    monkeypatch.chdir(tmp_path / "work")
    assert main([*RUN, "--out", "."]) == 2
    _one_error_line(capsys, "current folder", "--out")
    assert _snapshot(tmp_path / "work") == before and _hidden(tmp_path / "work") == []


def test_a_parent_of_the_current_folder_is_refused(tmp_path, monkeypatch, capsys):
    (tmp_path / "a" / "b").mkdir(parents=True)
    monkeypatch.chdir(tmp_path / "a" / "b")
    assert main([*RUN, "--out", str(tmp_path / "a"), "--force"]) == 2
    _one_error_line(capsys, "current folder or contains it")
    assert (tmp_path / "a" / "b").is_dir()


def test_home_folder_is_refused_even_with_force(tmp_path, monkeypatch, capsys):
    home = tmp_path / "home"
    before = _user_folder(home)
    (home / MARKER).write_text('tool = "mechloss_casadi"\nfiles = []\n')     # not even a marker makes ~ replaceable
    monkeypatch.setenv("HOME", str(home))
    assert main(["evaluate", "--engine", "tormos2018", "--points", "none.csv", "--out", "~", "--force"]) == 2
    _one_error_line(capsys, "home folder")
    assert {k: v for k, v in _snapshot(home).items() if k != MARKER} == before


def test_a_folder_with_a_users_files_is_refused_even_with_force(tmp_path, capsys):
    before = _user_folder(tmp_path / "results")
    for extra in ([], ["--force"]):
        assert main([*RUN, "--out", str(tmp_path / "results"), *extra]) == 2
        _one_error_line(capsys, "did not write", "data", "thesis.docx", "choose another --out")
    assert _snapshot(tmp_path / "results") == before and _hidden(tmp_path) == []


@pytest.mark.parametrize("command", [["export-c"], [*RUN], ["export-fmu"]])
def test_an_existing_file_is_refused(tmp_path, capsys, command):
    target = tmp_path / "notes.txt"
    target.write_text("my notes")
    assert main([*command, "--out", str(target)]) == 2
    _one_error_line(capsys, str(target), "did not write" if command == ["export-fmu"] else "existing file")
    assert target.read_text() == "my notes" and sorted(p.name for p in tmp_path.iterdir()) == ["notes.txt"]


def test_export_fmu_into_a_folder_is_refused(tmp_path, capsys):
    assert main(["export-fmu", "--out", str(tmp_path)]) == 2
    _one_error_line(capsys, "is a folder", "model.fmu")


def test_unwritable_out_is_one_line(tmp_path, capsys):
    blocker = tmp_path / "file"
    blocker.write_text("x")
    assert main([*RUN, "--out", str(blocker / "sub" / "results")]) != 0
    _one_error_line(capsys, str(blocker))


def test_a_mechloss_folder_is_replaced_and_force_covers_the_users_extra_file(tmp_path, capsys):
    out = tmp_path / "results"
    first = _old_results(out)
    assert MARKER in first and "summary.md" in first
    with results_folder(out) as folder:                      # a rerun replaces its own folder
        (folder / "other.csv").write_text("x_m\n1\n")
    assert sorted(_snapshot(out)) == [MARKER, "other.csv"]
    (out / "my_notes.md").write_text("keep me")
    points = tmp_path / "points.csv"
    points.write_text("speed_rpm,load_pct\n2000,50\n")
    evaluate = ["evaluate", "--engine", "tormos2018", "--points", str(points), "--samples", "36", "--out", str(out)]
    assert main(evaluate) == 2
    _one_error_line(capsys, "my_notes.md", "--force")
    assert (out / "my_notes.md").read_text() == "keep me"
    assert main([*evaluate, "--force"]) == 0
    assert not (out / "my_notes.md").exists() and (out / "summary.md").exists()
    assert _hidden(tmp_path) == []


def test_an_empty_folder_is_used(tmp_path):
    (tmp_path / "results").mkdir()
    with results_folder(tmp_path / "results") as folder:
        (folder / "a.csv").write_text("x_m\n1\n")
    assert sorted(p.name for p in (tmp_path / "results").iterdir()) == [MARKER, "a.csv"]


def test_error_inside_the_block_leaves_the_old_results(tmp_path):
    with results_folder(tmp_path / "r") as folder:
        (folder / "a.csv").write_text("old")
    with pytest.raises(ZeroDivisionError), results_folder(tmp_path / "r") as folder:
        (folder / "a.csv").write_text("new, half")
        _ = 1 / 0
    assert (tmp_path / "r" / "a.csv").read_text() == "old" and _hidden(tmp_path) == []


# ------------------------------------------------------------------------------------------ interruptions
_SLOW_WRITER = """
import sys, time
from pathlib import Path
from mechloss_casadi import cli, report

def slow(args):
    with report.results_folder(args.out) as folder:
        (folder / "half.csv").write_text("x")
        print("writing", flush=True)
        time.sleep(60)

cli._cmd_run = slow
sys.exit(cli.main(["run", "--out", sys.argv[1]]))
"""


def _start_slow_writer(out: Path) -> subprocess.Popen:
    proc = subprocess.Popen([sys.executable, "-c", _SLOW_WRITER, str(out)], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)
    assert proc.stdout.readline().strip() == "writing"
    return proc


def _old_results(out: Path) -> dict[str, bytes]:
    with results_folder(out) as folder:
        (folder / "summary.md").write_text("the earlier run")
    return _snapshot(out)


@pytest.mark.parametrize(("sig", "code", "word"), [(signal.SIGTERM, 143, "SIGTERM"), (signal.SIGINT, 130, "SIGINT")])
def test_signal_mid_write_one_line_and_nothing_changed(tmp_path, sig, code, word):
    out = tmp_path / "results"
    before = _old_results(out)
    proc = _start_slow_writer(out)
    proc.send_signal(sig)
    _stdout, err = proc.communicate(timeout=60)
    assert proc.returncode == code
    assert err.strip().count("\n") == 0 and word in err and "Traceback" not in err, err
    assert _snapshot(out) == before and _hidden(tmp_path) == []


def test_kill_9_mid_write_keeps_the_old_results_and_the_next_run_cleans_up(tmp_path, capsys):
    out = tmp_path / "results"
    before = _old_results(out)
    proc = _start_slow_writer(out)
    proc.kill()
    proc.communicate(timeout=60)
    assert _snapshot(out) == before
    stale = _hidden(tmp_path)
    assert len(stale) == 1 and stale[0].startswith(".results.mechloss-tmp-")
    _old_results(out)
    assert _hidden(tmp_path) == [] and "interrupted run" in capsys.readouterr().err


def test_kill_9_of_the_real_main_job_while_it_writes(tmp_path):
    out = tmp_path / "results"
    before = _old_results(out)
    proc = subprocess.Popen([sys.executable, "-m", "mechloss_casadi.cli", *RUN, "--out", str(out)],
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    deadline = time.monotonic() + 120
    while not any(p.name.startswith(".results.mechloss-tmp-") and len(list(p.iterdir())) > 3
                  for p in tmp_path.iterdir()):
        assert proc.poll() is None and time.monotonic() < deadline, "the job ended before it was caught writing"
        time.sleep(0.005)
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait(timeout=60)
    assert _snapshot(out) == before


def test_a_stale_folder_without_the_marker_is_named_not_removed(tmp_path, capsys):
    stale = tmp_path / ".results.mechloss-tmp-abc123"
    stale.mkdir()
    (stale / "something.txt").write_text("whose?")
    with results_folder(tmp_path / "results") as folder:
        (folder / "a.csv").write_text("x")
    assert (stale / "something.txt").read_text() == "whose?"
    assert str(stale) in capsys.readouterr().err


def test_sigterm_during_an_ipopt_solve_is_an_interruption_not_a_solver_failure(tmp_path):
    problem = tmp_path / "map.toml"
    problem.write_text('[problem]\nkind = "optimise"\nsamples = 72\n[points]\nids = ["all"]\n')
    out = tmp_path / "results"
    proc = subprocess.Popen([sys.executable, "-m", "mechloss_casadi.cli", "solve", str(problem), "--out", str(out)],
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    for line in proc.stderr:
        if "solving the operating-parameter NLP" in line:
            break
    time.sleep(1.0)
    proc.send_signal(signal.SIGTERM)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 143, err
    assert err.strip().splitlines()[-1] == "mechloss: interrupted (SIGTERM); nothing partial was written"
    assert "Traceback" not in err and not out.exists() and _hidden(tmp_path) == []


def _main_running(monkeypatch, command) -> None:
    """`main` with every subcommand replaced by ``command``."""
    from mechloss_casadi import cli

    parser = cli.build_parser

    def patched():
        built = parser()
        for action in built._subparsers._group_actions:
            for sub in action.choices.values():
                sub.set_defaults(func=command)
        return built

    monkeypatch.setattr(cli, "build_parser", patched)


def test_a_signal_a_library_rewraps_is_still_an_interruption(monkeypatch, capsys):
    """CasADi turns the exception the signal handler raises inside Ipopt into its own RuntimeError: with a
    signal received it is the interruption (143, one line); without one the error propagates as it is."""
    from mechloss_casadi import cli

    def interrupted(_args):
        cli._received.append(signal.SIGTERM)
        raise RuntimeError("Error in Function::call for 'loss_nlp' [IpoptInterface]: KeyboardInterrupt")

    _main_running(monkeypatch, interrupted)
    assert main(["describe"]) == 143
    assert capsys.readouterr().err.strip() == "mechloss: interrupted (SIGTERM); nothing partial was written"

    def failing(_args):
        raise RuntimeError("a bug")

    _main_running(monkeypatch, failing)
    with pytest.raises(RuntimeError, match="a bug"):
        main(["describe"])
