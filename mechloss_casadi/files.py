"""Reading a user's text files (TOML, CSV): every failure is a project error naming the file and the cause; and
the command that writes (or checks) a generated document."""

from __future__ import annotations

import argparse
import io
import sys
import tomllib
from collections.abc import Callable
from pathlib import Path

import pandas as pd

from .errors import DataError, MechlossError


def read_text(path: str | Path, what: str, error: type[MechlossError] = DataError) -> str:
    """The UTF-8 text of ``path`` (``what``: e.g. "points CSV"); ``error`` if it is missing, unreadable, not
    UTF-8 or empty."""
    path = Path(path)
    try:
        raw = path.read_bytes()
    except FileNotFoundError:
        raise error(f"{what} {path}: file not found") from None
    except IsADirectoryError:
        raise error(f"{what} {path}: is a folder, not a file") from None
    except OSError as exc:
        raise error(f"{what} {path}: cannot be read ({exc.strerror})") from None
    try:
        text = raw.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        line = raw[:exc.start].count(b"\n") + 1
        raise error(f"{what} {path}: line {line} is not UTF-8 text (byte 0x{raw[exc.start]:02x}); save the file "
                    f"as UTF-8") from None
    if not text.strip():
        raise error(f"{what} {path}: the file is empty")
    return text


def read_toml(path: str | Path, what: str, error: type[MechlossError] = DataError) -> dict:
    """The TOML document in ``path``; ``error`` naming the file (and TOML's line and column) otherwise."""
    try:
        return tomllib.loads(read_text(path, what, error))
    except tomllib.TOMLDecodeError as exc:
        raise error(f"{what} {path}: not valid TOML ({exc})") from None


def read_csv(path: str | Path, what: str, **kwargs) -> pd.DataFrame:
    """The CSV table in ``path`` (keywords go to `pandas.read_csv`); a `DataError` naming the file otherwise,
    also for a header without rows."""
    text = read_text(path, what)
    try:
        frame = pd.read_csv(io.StringIO(text), **kwargs)
    except (pd.errors.ParserError, pd.errors.EmptyDataError, ValueError) as exc:
        raise DataError(f"{what} {path}: cannot be read as CSV ({str(exc).strip()})") from None
    if frame.empty:
        raise DataError(f"{what} {path}: a header {list(frame.columns)} but no rows")
    return frame


def generated_document(argv: list[str] | None, *, prog: str, description: str, default: Path,
                       build: Callable[[], tuple[str, str]]) -> int:
    """Command line of a generated markdown file: write ``build()``'s text to ``--output`` (default
    ``default``) and print its summary, or with ``--check`` exit 1 (naming ``prog``) if the file differs."""
    parser = argparse.ArgumentParser(prog=prog, description=description)
    parser.add_argument("--check", action="store_true", help="only compare with the file; exit 1 if stale")
    parser.add_argument("--output", type=Path, default=default, help="markdown file to write")
    args = parser.parse_args(argv)
    text, summary = build()
    if args.check:
        current = args.output.read_text(encoding="utf-8") if args.output.exists() else ""
        if current != text:
            print(f"{args.output} is out of date; run: {prog}", file=sys.stderr)
            return 1
        return 0
    args.output.parent.mkdir(parents=True, exist_ok=True)
    args.output.write_text(text, encoding="utf-8")
    print(f"wrote {args.output}: {summary}")
    return 0
