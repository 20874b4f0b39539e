"""CasADi functions compiled to C once and cached on disk, keyed by their generated source.

The formation NLP's constraints, Lagrangian Hessian and constraint Jacobian, and the
window's affine maps and screening checks, run in CasADi's virtual machines; compiled by a C
compiler they run several times faster (benchmarks/planner_speed.py ``--codegen``).
Compiling the functions of one window shape takes a few seconds, so the shared library is
kept under :func:`cache_dir` with the SHA-256 of the C source, the compiler flags and the
CasADi version in its name: the same problem structure (vehicles, offset, sample slots,
fixed coefficients) compiles once per machine, not once per run. Without a compiler (one
warning a process), or when compiling fails, :func:`compiled` returns None and the caller
keeps the SX function.
"""

from __future__ import annotations

import functools
import hashlib
import os
import shutil
import subprocess
import warnings
from pathlib import Path

CC = os.environ.get("CC", "cc")
"""The C compiler (``$CC``, default ``cc``)."""
CFLAGS = ("-O1", "-shared", "-fPIC")
"""Flags: -O1 compiles the large straight-line code in a fraction of -O2's time."""


def cache_dir() -> Path:
    """Where compiled libraries live: ``$GRAINCART_CACHE/codegen`` (default
    ``~/.cache/graincart/codegen``)."""
    root = os.environ.get("GRAINCART_CACHE") or Path.home() / ".cache" / "graincart"
    return Path(root) / "codegen"


@functools.cache
def _warn_no_compiler(cc: str) -> None:
    """Say once per process (and compiler) that codegen stays interpreted."""
    warnings.warn(
        f"codegen: no C compiler {cc!r}: the planner's functions stay interpreted "
        "(slower; set $CC to a C compiler)",
        stacklevel=3,
    )


def compiled(function, timeout_s: float = 600.0):
    """``function`` (a CasADi Function) compiled to a shared library, loaded as an external
    Function of the same name and signature; None when no compiler is found or compiling
    fails (a warning says why). A library already in the cache for the same source is
    loaded without compiling."""
    import casadi as ca

    name = function.name()
    gen = ca.CodeGenerator(f"{name}.c", {"with_header": False})
    gen.add(function)
    source = gen.dump()
    key = hashlib.sha256("\n".join([source, CC, *CFLAGS, ca.__version__]).encode())
    folder = cache_dir()
    library = folder / f"{name}_{key.hexdigest()[:20]}.so"
    if not library.exists():
        if shutil.which(CC) is None:
            _warn_no_compiler(CC)
            return None
        folder.mkdir(parents=True, exist_ok=True)
        stem = library.with_suffix(f".{os.getpid()}")
        c_file, tmp = stem.with_suffix(stem.suffix + ".c"), stem.with_suffix(stem.suffix + ".so")
        c_file.write_text(source)
        try:
            subprocess.run(
                [CC, *CFLAGS, str(c_file), "-o", str(tmp), "-lm"],
                check=True,
                capture_output=True,
                timeout=timeout_s,
            )
            tmp.replace(library)  # atomic: a concurrent run sees the whole library or none
        except (OSError, subprocess.SubprocessError) as err:
            warnings.warn(
                f"codegen: compiling {name} failed ({err}): stays interpreted", stacklevel=2
            )
            return None
        finally:
            c_file.unlink(missing_ok=True)
            tmp.unlink(missing_ok=True)
    return ca.external(name, str(library))
