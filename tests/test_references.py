"""Every cross-reference in code, data and docs points into the repository: `docs/design.md §N` to a section
that exists, `docs/errata.md #N` to an item of the errata tables, a relative markdown link to a file (and
heading) that exists, a backticked repository path to a file, and nothing to a document outside."""

import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
SUFFIXES = {".py", ".md", ".toml", ".txt", ".cfg", ".yml", ".yaml"}
SKIP = {"build", "dist", "__pycache__", "site-packages"}
DESIGN_REF = re.compile(r"docs/design\.md (§\d+)")
ERRATA_REF = re.compile(r"docs/errata\.md ((?:#N?\d+(?:, )?)+)")
#: references that lead outside the repository (spelled in pieces so that this file does not match itself)
OUTSIDE = re.compile("|".join([r"DESIGN\s*(?:§|\.md|section)", r"\.\./" + "shared", "/work/" + "shared"]))


def _files() -> list[Path]:
    """The repository's own files: not hidden folders (.git, .ci-venv, any venv), builds or installed packages."""
    return [p for p in ROOT.rglob("*") if p.is_file() and p.suffix in SUFFIXES
            and not any(part in SKIP or part.startswith(".") or part.endswith(".egg-info")
                        for part in p.relative_to(ROOT).parts[:-1])]


def _design_sections() -> set[str]:
    text = (ROOT / "docs" / "design.md").read_text(encoding="utf-8")
    return set(re.findall(r"^## (§\d+) ", text, re.MULTILINE))


def _errata_items() -> set[str]:
    text = (ROOT / "docs" / "errata.md").read_text(encoding="utf-8")
    return {f"#{m}" for m in re.findall(r"^\| (N?\d+) \|", text, re.MULTILINE)}


@pytest.fixture(scope="module")
def texts() -> dict[str, str]:
    return {str(p.relative_to(ROOT)): p.read_text(encoding="utf-8", errors="replace") for p in _files()}


def test_the_scan_sees_code_data_and_docs(texts):
    assert {"mechloss_casadi/model.py", "docs/design.md", "docs/errata.md", "README.md"} <= set(texts)
    assert len(_design_sections()) >= 6 and {"#1", "#22", "#N1"} <= _errata_items()


def test_design_and_errata_references_exist(texts):
    sections, items = _design_sections(), _errata_items()
    bad = []
    for name, text in texts.items():
        bad += [(name, ref) for ref in DESIGN_REF.findall(text) if ref not in sections]
        for group in ERRATA_REF.findall(text):
            bad += [(name, ref) for ref in re.findall(r"#N?\d+", group) if ref not in items]
    assert not bad, f"references to sections/items that do not exist: {bad}"


def test_no_reference_points_outside_the_repository(texts):
    bad = [(name, i + 1, line.strip()) for name, text in texts.items()
           for i, line in enumerate(text.splitlines()) if OUTSIDE.search(line)]
    assert not bad, f"references outside the repository: {bad}"


def test_the_checks_can_fail():
    """The patterns catch what they must: a missing section, a missing item, an outside reference."""
    design, errata = "docs/design" + ".md", "docs/errata" + ".md"     # in pieces: this file is scanned too
    assert DESIGN_REF.findall(f"see {design} §99") == ["§99"] and "§99" not in _design_sections()
    assert ERRATA_REF.findall(f"{errata} #7, #N999") == ["#7, #N999"] and "#N999" not in _errata_items()
    assert OUTSIDE.search("DESIGN " + "§6 item 3") and OUTSIDE.search("see ../" + "shared/x")


#: a relative markdown link ``[text](target)`` and a backticked repository path (`mechloss_casadi/channels.py`)
LINK = re.compile(r"\]\(([^)\s]+)\)")
REPO_PATH = re.compile(r"`((?:mechloss_casadi|tests|docs|examples|benchmarks|tools|problems)/[\w/.\-]+\."
                       r"(?:py|md|toml|csv|c|h))`")


def _anchors(text: str) -> set[str]:
    """GitHub's heading anchors of a markdown text (lower case, punctuation dropped, spaces as hyphens)."""
    return {re.sub(r"[^\w\- ]", "", m.strip().lower()).replace(" ", "-")
            for m in re.findall(r"^#+ (.*)$", text, re.MULTILINE)}


def _leads_nowhere(dest: Path, anchor: str) -> bool:
    if not dest.exists():
        return True
    return bool(anchor) and dest.suffix == ".md" and anchor not in _anchors(dest.read_text(encoding="utf-8"))


def _dangling_links(name: str, text: str) -> list[tuple[str, str]]:
    bad = []
    for target in LINK.findall(text):
        if re.match(r"[a-z]+:", target):                       # http:, https:, mailto:
            continue
        path, _, anchor = target.partition("#")
        if _leads_nowhere((ROOT / name).parent / path if path else ROOT / name, anchor):
            bad.append((name, target))
    return bad + [(name, p) for p in REPO_PATH.findall(text) if not (ROOT / p).exists()]


def test_markdown_links_and_repository_paths_lead_somewhere(texts):
    """Every relative link of the docs (file and heading anchor) and every backticked repository path exists."""
    bad = [item for name, text in texts.items() if name.endswith(".md") for item in _dangling_links(name, text)]
    assert not bad, f"links or paths that lead nowhere: {bad}"


def test_the_link_check_can_fail():
    assert _dangling_links("docs/x.md", "see [spec](spec.md#no-such-heading)") == \
        [("docs/x.md", "spec.md#no-such-heading")]
    assert _dangling_links("docs/x.md", "[a](nowhere.md) and `mechloss_casadi/nowhere.py`") == \
        [("docs/x.md", "nowhere.md"), ("docs/x.md", "mechloss_casadi/nowhere.py")]
    assert _dangling_links("docs/x.md", "[s](spec.md#operating-points-and-bench-channels) [w](https://x.org)") == []
