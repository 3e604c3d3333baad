"""Compiled fast path: ``cycle_losses`` and its derivatives as generated C, built once and cached on disk.

`compiled_function(f)` generates C with CasADi's `CodeGenerator` for the model Function ``f``, compiles it
with the C compiler (``$CC``, else ``gcc`` or ``cc`` on ``PATH``; `FLAGS`) and loads it with
`casadi.external`. The numbers are those of CasADi's virtual machine to rounding (same graph, same
operation order; no ``-ffast-math``, which would also drop the NaN checks behind ``residual_norm``). Every
elementwise loop of the graph is vectorised (`VECTOR_MATH`): gcc's ``-fopenmp-simd`` with the transcendental
functions declared ``omp declare simd``, so exp, log, pow, expm1, log1p, erf, ... run as glibc's ``libmvec``
vector variants (≤ 4 ulp, against glibc's scalar < 1 ulp), and fmin/fmax as NaN-correct inline selects; where
``libmvec`` is absent the loops stay scalar. The library holds the value
only: numeric evaluations (`EngineLossModel.evaluate`, maps, calibration's model runs) call it, the NLPs
differentiate the symbolic graph (docs/design.md §6: generated derivatives compile for minutes and gain
little).

Cache: ``$MECHLOSS_CACHE_DIR``, else ``$XDG_CACHE_HOME/mechloss_casadi``, else ``~/.cache/mechloss_casadi``,
one ``<key>.so`` per model, the key a SHA-256 of the serialised Function (engine data, grid, free parameters
and the package's physics are all in it), CasADi's version, the compiler's version, the flags, the libmvec
functions used and the CPU (``-march=native``). A build happens in a private temporary folder of the cache and is
published by an atomic rename, so concurrent builds of one model are safe; ``<key>.sha256`` beside the library
detects a truncated or corrupted file, which is rebuilt. ``MECHLOSS_COMPILED=0`` turns the ``"auto"`` mode off.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import functools
import hashlib
import os
import platform
import shutil
import subprocess
import tempfile
import warnings
from pathlib import Path

import casadi as ca

from .errors import CompilerError, SpecError

#: Flags of every build. -fno-math-errno lets gcc inline sqrt without changing any result;
#: -fno-semantic-interposition lets it inline the generated helpers (sq, sign, ...) into the loops.
FLAGS: tuple[str, ...] = ("-O3", "-march=native", "-fno-math-errno", "-fno-semantic-interposition", "-fPIC",
                          "-shared")
CACHE_ENV = "MECHLOSS_CACHE_DIR"
SWITCH_ENV = "MECHLOSS_COMPILED"
#: Part of the cache key: bump when what goes into the library changes.
LAYOUT = 2
#: Elementary functions with vector variants in glibc's libmvec (``_ZGVbN2v_<name>``: since glibc 2.22 exp,
#: log, pow, sin, cos; since 2.35 the others), declared SIMD-callable in the builds where libmvec has them.
VECTOR_FUNCTIONS: tuple[str, ...] = ("exp", "log", "pow", "sin", "cos", "expm1", "log1p", "erf", "atan2", "tanh")
#: Those of them with two arguments (vector ABI ``...vv_<name>``).
BINARY: tuple[str, ...] = ("pow", "atan2")
#: Prepended to the generated C of a vectorised build (gcc ``-include``): NaN-correct fmin/fmax as selects
#: (the libm calls block vectorisation; C's fmin returns the other argument of a NaN, as these do).
VECTOR_MATH = """#include <math.h>
static inline double mechloss_fmin(double a, double b) { return a < b ? a : (b != b ? a : b); }
static inline double mechloss_fmax(double a, double b) { return a > b ? a : (b != b ? a : b); }
#define fmin mechloss_fmin
#define fmax mechloss_fmax
"""


def cache_dir() -> Path:
    """Folder of the compiled libraries (created on first use)."""
    root = os.environ.get(CACHE_ENV)
    if not root:
        xdg = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
        root = str(Path(xdg) / "mechloss_casadi")
    return Path(root)


def compiler() -> str | None:
    """The C compiler: ``$CC`` if it is an executable, else ``gcc`` or ``cc`` on ``PATH``; None if none."""
    for name in (os.environ.get("CC"), "gcc", "cc"):
        if name and shutil.which(name):
            return shutil.which(name)
    return None


def wanted(mode) -> bool:
    """Whether ``mode`` ("auto", True, False) asks for the compiled path; "auto" unless ``MECHLOSS_COMPILED=0``."""
    if not (isinstance(mode, bool) or mode == "auto"):
        raise SpecError(f"compiled = {mode!r}: must be 'auto', True or False")
    if mode == "auto":
        return os.environ.get(SWITCH_ENV, "1").strip().lower() not in ("0", "false", "no", "off")
    return bool(mode)


def fast_function(f: ca.Function, mode="auto", flags: tuple[str, ...] = FLAGS) -> ca.Function:
    """``f`` compiled (`compiled_function`) when ``mode`` asks for it and a compiler exists, else ``f`` itself.

    ``mode=True`` raises `CompilerError` without a working compiler; ``"auto"`` falls back to CasADi's
    virtual machine with a one-line warning."""
    if not wanted(mode):
        return f
    try:
        cc = compiler()
        if cc is None:
            raise CompilerError("no C compiler found ($CC, gcc or cc on PATH)")
        return compiled_function(f, cc, flags)
    except CompilerError as err:
        if mode is True:
            raise
        warnings.warn(f"mechloss_casadi: {err}; using CasADi's virtual machine (slower, same numbers)",
                      RuntimeWarning, stacklevel=3)
        return f


def cache_key(f: ca.Function, cc: str, flags: tuple[str, ...]) -> str:
    """SHA-256 (hex) of everything the library depends on (see the module docstring)."""
    h = hashlib.sha256()
    version = subprocess.run([cc, "--version"], capture_output=True, text=True, check=False).stdout
    for part in (f.serialize(), ca.__version__, version, " ".join(flags), " ".join(vector_functions()),
                 str(LAYOUT), platform.machine(), _cpu_flags()):
        h.update(part.encode())
        h.update(b"\0")
    return h.hexdigest()


@functools.cache
def vector_functions() -> tuple[str, ...]:
    """The `VECTOR_FUNCTIONS` that this machine's libmvec provides (empty without libmvec); looked up once."""
    try:
        mvec = ctypes.CDLL(ctypes.util.find_library("mvec") or "libmvec.so.1")
    except OSError:
        return ()
    return tuple(name for name in VECTOR_FUNCTIONS
                 if hasattr(mvec, f"_ZGVbN2v{'v' if name in BINARY else ''}_{name}"))


def vector_header(functions: tuple[str, ...]) -> str:
    """`VECTOR_MATH` with an ``omp declare simd`` declaration of each of ``functions``."""
    return VECTOR_MATH + "".join(f"#pragma omp declare simd notinbranch\ndouble {name}(double"
                                 f"{', double' if name in BINARY else ''});\n" for name in functions)


def compiled_function(f: ca.Function, cc: str, flags: tuple[str, ...] = FLAGS) -> ca.Function:
    """``f`` as an external Function of a cached shared library, built if missing or corrupt."""
    folder = cache_dir()
    folder.mkdir(parents=True, exist_ok=True)
    key = cache_key(f, cc, flags)
    library, digest = folder / f"{key}.so", folder / f"{key}.sha256"
    if not _intact(library, digest):
        _build(f, cc, flags, folder, library, digest)
    return ca.external(f.name(), str(library))


def _intact(library: Path, digest: Path) -> bool:
    """True if the library exists and its SHA-256 is the one recorded when it was built."""
    try:
        return digest.read_text().strip() == _sha256(library)
    except OSError:
        return False


def _build(f: ca.Function, cc: str, flags: tuple[str, ...], folder: Path, library: Path, digest: Path) -> None:
    """Generate, compile and publish (atomic renames: the library first, then its checksum)."""
    with tempfile.TemporaryDirectory(dir=folder, prefix="build-") as tmp:
        gen = ca.CodeGenerator("model.c", {"with_header": False})
        gen.add(f)
        gen.generate(tmp + os.sep)
        out = Path(tmp) / "model.so"
        source = [str(Path(tmp) / "model.c"), "-o", str(out)]
        functions = vector_functions()
        run = None
        if functions:
            header = Path(tmp) / "vector_math.h"
            header.write_text(vector_header(functions))
            run = subprocess.run([cc, *flags, "-fopenmp-simd", "-include", str(header), *source, "-lmvec", "-lm",
                                  "-Wl,--no-undefined"], capture_output=True, text=True, check=False)
        if run is None or run.returncode != 0:      # no libmvec, or a compiler without these options
            run = subprocess.run([cc, *flags, *source, "-lm"], capture_output=True, text=True, check=False)
        if run.returncode != 0:
            raise CompilerError(f"compiling the model with {cc} failed (exit {run.returncode}): "
                               f"{run.stderr.strip()[-2000:]}")
        text = Path(tmp) / "model.sha256"
        text.write_text(_sha256(out))
        os.replace(out, library)
        os.replace(text, digest)


def _sha256(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        for block in iter(lambda: fh.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def _cpu_flags() -> str:
    """The CPU feature flags (what -march=native compiles for); empty where /proc/cpuinfo is absent."""
    try:
        lines = Path("/proc/cpuinfo").read_text().splitlines()
    except OSError:
        return platform.processor()
    return next((line for line in lines if line.startswith("flags")), "")
