"""Equation index: which code implements each equation of Tormos et al. 2018 (T18, the seed paper).

The index is built from the package's own text: every docstring (read with `ast`) and every ``#``
comment (read with `tokenize`) is searched for bracketed references ``[T18 ...]``. Accepted forms of an
equation reference inside such a bracket:

=============================  ==============================================================
form                           equations
=============================  ==============================================================
``Eq. 21``                     21
``Eq. A.24``                   A.24 (appendix A)
``Eqs. 18-19``, ``Eqs 18–19``  18 and 19 (a range, both ends included; hyphen or en dash)
``Eqs. A.12-A.18``, ``A.12-18``  A.12 … A.18
``Eqs. 12-14, 16``             12, 13, 14, 16 (a comma list of numbers and ranges)
=============================  ==============================================================

``Eq``/``Eqs`` with or without the dot. The list ends at the first item that is not a number or range, so
free text may follow (``[T18 Eq. 57, docs/errata.md #7]``, ``[T18 §4.5, Eqs 52–59, Table 6]``). Other
T18 references (``Table 4``, ``Fig. 6``, ``App. A.2``, ``§4.2``) are not equation references and are
ignored. An equation inside a range counts as implemented; if it also has a reason (a range such as
``Eqs 52–59`` spans the replaced Eqs 54–55), the reason stands and both are shown. An ``Eq`` group
that names no number, a reversed range, a range across the main text and the appendix, or an equation
the paper does not have is reported as malformed (the index test fails).

The paper numbers Eqs. 1–65 in the text and A.1–A.26 in Appendix A (checked against the seed text). A
reference in a docstring or comment marks the innermost enclosing function or class (or ``<module>``) as
implementing the equation; this module's own docstring is not scanned. Equations deliberately not
implemented carry a reason in ``docs/equations_unimplemented.toml``.

``python -m mechloss_casadi.equations`` writes ``docs/equations.md``; ``--check`` only compares.
"""

from __future__ import annotations

import ast
import io
import re
import tokenize
import tomllib
from dataclasses import dataclass, field
from pathlib import Path

from .errors import SpecError
from .files import generated_document

PACKAGE_DIR = Path(__file__).resolve().parent
REPO_DIR = PACKAGE_DIR.parent
MARKDOWN_PATH = REPO_DIR / "docs" / "equations.md"
UNIMPLEMENTED_PATH = REPO_DIR / "docs" / "equations_unimplemented.toml"
REGENERATE = "python -m mechloss_casadi.equations"

#: every numbered equation of T18 → what it is (short)
EQUATIONS: dict[str, str] = {
    "1": "Mechanical losses N_m = N_fr + N_a + N_p",
    "2": "Friction losses N_fr = N_fr,pis + N_fr,bear + N_fr,valv",
    "3": "Auxiliary consumption N_a = N_cool + N_oil + N_f",
    "4": "Duty parameter (Sommerfeld number) S = μω/σ",
    "5": "Ring normal force F_N,ri = F_g,ri + F_m,ri",
    "6": "Ring gas force F_g,ri = p_ri A_ri",
    "7": "Ring mounting force from the tangential force, F_m = 2π F_t",
    "8": "Ring mounting force from the diametral force, F_m = 0.9π F_d",
    "9": "Ring duty parameter S_ri = πDμ v / F_N,ri",
    "10": "Ring hydrodynamic friction ln f = m ln S + ln B",
    "11": "Ring mixed friction f = f_0 (1 − S/S_cr) + f_cr S/S_cr",
    "12": "Skirt duty parameter S_s = μ v / (p_c,s L_s)",
    "13": "Skirt contact pressure p_c,s = F_N,s / (πD L_s)",
    "14": "Skirt friction coefficient f_s = 2.5 √S_s",
    "15": "Ring friction force F_fr,ri = f_ri F_N,ri",
    "16": "Skirt friction force F_fr,s = f_s F_N,s",
    "17": "Piston-pack friction power (cycle integral)",
    "18": "Journal-bearing friction force: shear, pressure and translatory terms",
    "19": "Taylor's film integral J_1^00 = 2π/√(1 − ε²)",
    "20": "Bearing friction force with v_o = 0, as printed",
    "21": "Ocvirk short-bearing load–eccentricity relation",
    "22": "Attitude angle φ = atan(π√(1 − ε²)/(4ε))",
    "23": "Bearing friction power (cycle integral over all bearings)",
    "24": "Dowson–Higginson film thickness H = 2.65 U^0.7 G^0.54 W^−0.13",
    "25": "Speed parameter U = μ v_e / (E_c R_c)",
    "26": "Materials parameter G = α_c E_c",
    "27": "Load parameter W = F_N / (E_c R_c L_cam)",
    "28": "Effective elastic modulus 1/E_c = ½[(1 − ν²)/E]_cam + ½[(1 − ν²)/E]_fol",
    "29": "Cam friction F_fr = F_b + F_v",
    "30": "Boundary friction F_b = τ_0 A_a + k_m P_a",
    "31": "Asperity contact area A_a (Greenwood–Tripp)",
    "32": "Asperity load P_a (Greenwood–Tripp)",
    "33": "Hertzian contact area A = 2 b L_cam",
    "34": "Hertzian half-width b",
    "35": "Gaussian statistical function F_n(λ)",
    "36": "Curve fit of F_2(λ)",
    "37": "Curve fit of F_5/2(λ)",
    "38": "Tappet viscous friction F_v = τ (A − A_a)",
    "39": "Newtonian shear stress τ = μ_c v_s / h_0",
    "40": "Eyring-limited shear stress τ = τ_0 + κ p_c",
    "41": "Film pressure p_c = (F_N − P_a)/(A − A_a)",
    "42": "Barus viscosity μ_c = μ exp(α_c p_c)",
    "43": "Roller rolling traction (Goksem–Hargreaves)",
    "44": "Roller speed parameter U",
    "45": "Roller materials parameter G",
    "46": "Roller load parameter W",
    "47": "Valve-train friction power (cycle integral, intake and exhaust)",
    "48": "Coolant pump power N_cool = Δp V̇ / η",
    "49": "Coolant circuit pressure drop Δp = k_1 V̇²",
    "50": "Coolant flow V̇ = k_2 n",
    "51": "Coolant pump power N_cool = k_1 k_2³ n³ / η",
    "52": "Oil pump power N_oil = Δp V̇ / η",
    "53": "Oil flow V̇ = k_1 n",
    "54": "Darcy–Weisbach pressure drop, as printed",
    "55": "Moody pipe friction factor, as printed",
    "56": "Simplified pipe friction factor f = (k_3′ μ / V̇)^k_3",
    "57": "Oil pressure below the relief setting",
    "58": "Oil pump power at the relief pressure",
    "59": "Oil pump power below the relief pressure",
    "60": "Fuel pump power N_f = V̇ Δp / η",
    "61": "Fuel pump power of a conventional pump (V̇ ∝ n)",
    "62": "Fuel pump power from motoring tests, 2πn M_e − N_f,0",
    "63": "Fuel pump flow V̇ = k_1 ṁ_f^k_2",
    "64": "Fuel pump power of a volume-controlled pump",
    "65": "Calibration: measured N_fr + N_a = Σ k_i N_i",
    "A.1": "Cam/tappet contact-point speed v_a",
    "A.2": "Horizontal contact-point speed v_x,a = ω_c (R_0 + h)",
    "A.3": "Vertical contact-point speed v_y,a = ω_c x_a",
    "A.4": "Follower acceleration a_v = ω_c² d²h/dβ²",
    "A.5": "Contact-point offset x_a = dh/dβ",
    "A.6": "Contact-point speed relative to the tappet v_t",
    "A.7": "Cam/tappet contact velocity v_c = v_s + v_t",
    "A.8": "Cam radius of curvature R_c = R_0 + h + d²h/dβ²",
    "A.9": "Flat-tappet entrainment velocity v_e",
    "A.10": "Roller contact velocity v_c = ω_f R_f",
    "A.11": "Roller contact velocity v_c = ω_c ab",
    "A.12": "Roller geometry: segment ab′",
    "A.13": "Roller geometry: segment bb′ = o_c b tan φ",
    "A.14": "Roller geometry: o_c b = o_c b′ cos φ",
    "A.15": "Roller geometry: o_c b′ = e + (h_of,0 + h) tan φ",
    "A.16": "Roller geometry: o_c b expanded",
    "A.17": "Roller geometry: bb′ expanded",
    "A.18": "Roller geometry: distance ab from the contact point to the pole",
    "A.19": "Roller lift velocity v_b′ = ω_c o_c b′",
    "A.20": "Roller geometry: o_c b′ = dh/dβ",
    "A.21": "Roller geometry: dh/dβ = e + (h_of,0 + h) tan φ",
    "A.22": "Pressure angle φ",
    "A.23": "Roller entrainment velocity v_e = v_c",
    "A.24": "Roller-follower normal force",
    "A.25": "Valve spring force F_k = F_k,0 + k_s h",
    "A.26": "Flat-tappet normal force",
}

_BRACKET = re.compile(r"\[T18\b([^\]]*)\]")
_ITEM = r"(?:A\.)?\d+(?:\s*[-–]\s*(?:A\.)?\d+)?(?!\w)"
_GROUP = re.compile(rf"\bEqs?\b\.?\s*({_ITEM}(?:\s*,\s*{_ITEM})*)?")
_COMMENT_HINT = re.compile(r"#[^\n]*\[T18")
_RANGE = re.compile(r"(A\.)?(\d+)(?:\s*[-–]\s*(A\.)?(\d+))?")


@dataclass(frozen=True)
class Reference:
    """One equation cited at one place: ``module:qualname`` (line for messages)."""

    equation: str
    module: str
    qualname: str
    line: int
    in_range: bool = False  # cited only as part of a range such as "Eqs 52–59"

    @property
    def where(self) -> str:
        return f"{self.module}:{self.qualname}"


@dataclass(frozen=True)
class Malformed:
    """A ``[T18 Eq...]`` reference that does not parse or names an equation the paper does not have."""

    text: str
    problem: str
    module: str
    line: int


def _expand(item: str) -> list[tuple[str, bool]]:
    """``'18–19'`` → 18, 19; ``'A.12-18'`` → A.12 … A.18, each flagged "from a range"; SpecError if bad."""
    m = _RANGE.fullmatch(item.strip())
    first_app, first, last_app, last = m.groups()
    prefix = "A." if first_app else ""
    if last is None:
        ids = [prefix + first]
        in_range = False
    else:
        if last_app and not first_app:
            raise SpecError(f"range {item!r} runs from the main text into the appendix")
        if int(last) < int(first):
            raise SpecError(f"range {item!r} is reversed")
        ids = [f"{prefix}{k}" for k in range(int(first), int(last) + 1)]
        in_range = len(ids) > 1
    unknown = [i for i in ids if i not in EQUATIONS]
    if unknown:
        raise SpecError(f"equation(s) {unknown} do not exist in T18 (Eqs. 1-65, A.1-A.26)")
    return [(i, in_range) for i in ids]


def parse_references(text: str) -> tuple[list[tuple[str, bool]], list[tuple[str, str]]]:
    """Equations cited in ``text`` as (equation, cited only within a range), in order with repeats, and
    the malformed references as (text, problem)."""
    found, bad = [], []
    for bracket in _BRACKET.finditer(text):
        for group in _GROUP.finditer(bracket.group(1)):
            if group.group(1) is None:
                bad.append((bracket.group(0), "'Eq' not followed by an equation number"))
                continue
            try:
                for item in group.group(1).split(","):
                    found.extend(_expand(item))
            except SpecError as exc:
                bad.append((bracket.group(0), str(exc)))
    return found, bad


def _scopes(tree: ast.Module) -> list[tuple[int, int, str, ast.AST]]:
    """(first line, last line, qualname, node) of every function and class, outermost first.

    Walks statement lists only (bodies of compound statements), not expressions: a def or class can only
    appear there, and skipping expressions makes the scan ~10x faster.
    """
    out = []

    def visit(statements: list[ast.stmt], prefix: str) -> None:
        for node in statements:
            name = prefix
            if isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef | ast.ClassDef):
                name = prefix + node.name
                out.append((node.lineno, node.end_lineno, name, node))
                name += "."
            for attr in ("body", "orelse", "finalbody", "handlers", "cases"):
                block = getattr(node, attr, None)
                if isinstance(block, list):
                    visit(block, name)

    visit(tree.body, "")
    return out


def _texts(source: str) -> list[tuple[str, int, str | None]]:
    """(text, line, owner qualname or None) of every docstring and comment of a module's source."""
    if "[T18" not in source:
        return []
    tree = ast.parse(source)
    scopes = _scopes(tree)
    texts = []
    for node, name in [(tree, "<module>")] + [(s[3], s[2]) for s in scopes]:
        doc = ast.get_docstring(node, clean=False)
        if doc is not None:
            texts.append((doc, node.body[0].lineno, name))
    if _COMMENT_HINT.search(source):  # tokenize (slow) only where a comment may cite T18
        for tok in tokenize.generate_tokens(io.StringIO(source).readline):
            if tok.type == tokenize.COMMENT:
                texts.append((tok.string, tok.start[0], None))
    return [(text, line, owner or _innermost(scopes, line)) for text, line, owner in texts]


def _innermost(scopes: list[tuple[int, int, str, ast.AST]], line: int) -> str:
    inside = [s for s in scopes if s[0] <= line <= s[1]]
    return max(inside, key=lambda s: s[0])[2] if inside else "<module>"


@dataclass
class EquationIndex:
    """References found in the package, malformed ones, and the reasons for unimplemented equations."""

    references: list[Reference] = field(default_factory=list)
    malformed: list[Malformed] = field(default_factory=list)
    unimplemented: dict[str, str] = field(default_factory=dict)

    def implemented_by(self, equation: str) -> list[str]:
        """``module:qualname`` of every place that cites ``equation`` (sorted, unique)."""
        return sorted({r.where for r in self.references if r.equation == equation})

    def missing(self) -> list[str]:
        """Equations with neither an implementation nor a reason."""
        return [e for e in EQUATIONS if not self.implemented_by(e) and e not in self.unimplemented]

    def stale(self) -> list[str]:
        """Equations listed as unimplemented that the package cites on their own (not only in a range
        such as "Eqs 52–59" that spans a replaced equation)."""
        direct = {r.equation for r in self.references if not r.in_range}
        return [e for e in EQUATIONS if e in self.unimplemented and e in direct]

    def _place(self, equation: str, where: str) -> str:
        """``module:qualname`` in backticks, marked "(in a range)" where it cites the equation only inside a range."""
        ranged = all(r.in_range for r in self.references if r.equation == equation and r.where == where)
        return f"`{where}`" + (" (in a range)" if ranged else "")

    def to_markdown(self) -> str:
        """The index as a markdown table (deterministic: no dates, no line numbers)."""
        done = sum(bool(self.implemented_by(e)) for e in EQUATIONS)
        lines = [
            "# Equation index — Tormos et al. 2018",
            "",
            f"Generated by `{REGENERATE}` from the package's docstrings and comments; do not edit by hand.",
            "Reasons for equations not implemented live in `docs/equations_unimplemented.toml`. A place marked",
            "\"(in a range)\" cites the equation only inside a range such as `[T18 Eqs 52–59]`.",
            "",
            f"{done} of {len(EQUATIONS)} equations implemented, {len(self.unimplemented)} not implemented "
            f"by design, {len(self.missing())} without either.",
            "",
            "| Equation | What it is | Implemented by | Not implemented because |",
            "|---|---|---|---|",
        ]
        for e in EQUATIONS:
            where = "<br>".join(self._place(e, w) for w in self.implemented_by(e)) or "—"
            reason = self.unimplemented.get(e, "").replace("|", "\\|")
            reason = reason or ("—" if where != "—" else "**missing**")
            lines.append(f"| {e} | {EQUATIONS[e].replace('|', '/')} | {where} | {reason} |")
        if self.malformed:
            lines += ["", "## Malformed references", ""]
            lines += [f"- `{m.module}` line {m.line}: `{m.text}` — {m.problem}" for m in self.malformed]
        return "\n".join(lines) + "\n"


def load_unimplemented(path: Path = UNIMPLEMENTED_PATH) -> dict[str, str]:
    """Read ``[equations]`` of the reasons file: equation → reason; unknown equations are a SpecError."""
    try:
        data = tomllib.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise SpecError(f"{path}: reasons file for unimplemented equations not found") from None
    reasons = data.get("equations", {})
    unknown = sorted(set(reasons) - set(EQUATIONS), key=str)
    tables = sorted(set(data) - {"equations"})
    if unknown or tables:
        raise SpecError(f"{path}: unknown equation(s) {unknown} or table(s) {tables}; "
                        "use [equations] with keys like \"54\" or \"A.13\"")
    empty = [e for e, r in reasons.items() if not isinstance(r, str) or not r.strip()]
    if empty:
        raise SpecError(f"{path}: equation(s) {empty} need a non-empty reason string")
    return dict(reasons)


def build_index(package_dir: Path = PACKAGE_DIR, unimplemented_path: Path = UNIMPLEMENTED_PATH,
                package: str = "mechloss_casadi") -> EquationIndex:
    """Scan every ``*.py`` under ``package_dir`` (except this module) and read the reasons file."""
    index = EquationIndex(unimplemented=load_unimplemented(unimplemented_path))
    this = Path(__file__).resolve()
    for path in sorted(package_dir.rglob("*.py")):
        if path.resolve() == this:
            continue
        rel = path.relative_to(package_dir).with_suffix("")
        parts = [package, *rel.parts]
        module = ".".join(parts[:-1] if parts[-1] == "__init__" else parts)
        for text, line, owner in _texts(path.read_text(encoding="utf-8")):
            found, bad = parse_references(text)
            index.references += [Reference(e, module, owner, line, rng) for e, rng in found]
            index.malformed += [Malformed(t, p, module, line) for t, p in bad]
    return index


def main(argv: list[str] | None = None) -> int:
    """Write docs/equations.md (or with ``--check`` report whether it is up to date); returns exit code."""
    def build() -> tuple[str, str]:
        index = build_index()
        return index.to_markdown(), (f"{len(index.references)} references, missing {index.missing()}, "
                                     f"stale reasons {index.stale()}, malformed {len(index.malformed)}")

    return generated_document(argv, prog=REGENERATE, description="Build the T18 equation index.",
                              default=MARKDOWN_PATH, build=build)


if __name__ == "__main__":
    raise SystemExit(main())
