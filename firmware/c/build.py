"""Compile the C firmware (``firmware/c/*.c``) into the shared library the
co-simulation loads, with the host's C compiler.

Standard library only: ``setup.py`` calls :func:`build` at ``make setup`` /
``pip install`` (before numpy is installed), and :func:`firmware.c.load`
calls it on first use when the library is missing or older than its sources.

Flags: C99, ``-O2 -ffp-contract=off -fno-fast-math`` (no fused multiply-add,
no reassociation: one IEEE operation at a time in the order of the source,
as the Python float32 laws compute; the flags of ``setup.py``'s native
extensions), ``-fPIC -shared``, libm. The library embeds the SHA-256 of its
sources and flags (:func:`build_hash`), so a stale build is recognised.
The compiler is ``$CC`` or ``cc``.
"""

from __future__ import annotations

import hashlib
import os
import shutil
import subprocess
import tempfile
from pathlib import Path

__all__ = ["CBuildError", "HERE", "SOURCES", "IMAGE_SOURCES", "CFLAGS", "LIBRARY",
           "source_hash", "build_hash", "compiler",
           "build"]

HERE = Path(__file__).resolve().parent
#: the translation units, in link order
SOURCES = ("common.c", "adaptive.c", "improved.c", "baselines.c", "trajectory.c",
           "odometry.c")
HEADERS = ("omnifw.h", "internal.h")
#: the firmware image (image.c: the kernel, the ISR and the tasks around the
#: control job, on platform.h), linked into the same library; not part of the
#: control job the calibration measures, so not in :func:`source_hash`
IMAGE_SOURCES = ("image.c",)
IMAGE_HEADERS = ("image.h", "platform.h")
CFLAGS = ("-std=c99", "-O2", "-ffp-contract=off", "-fno-fast-math", "-fPIC", "-shared",
          "-Wall", "-Wextra")
#: the library's file name, next to the sources (not ``*.so``: Python would take
#: that for an extension module of the package, and pkgutil would list it)
LIBRARY = "libomnifw.so.0"


class CBuildError(RuntimeError):
    """The C firmware cannot be built (no compiler, a compile error); the
    message says what and how to fix it, on one line."""


def source_hash(folder: Path = HERE) -> str:
    """SHA-256 (hex, 16 digits) of the control job's sources, headers and
    flags: what firmware/calibration.json was measured from."""
    return _hash(folder, SOURCES + HEADERS)


def build_hash(folder: Path = HERE) -> str:
    """SHA-256 (hex, 16 digits) of everything the library is built from (the
    job's and the image's sources, headers, flags): the library embeds it."""
    return _hash(folder, SOURCES + HEADERS + IMAGE_SOURCES + IMAGE_HEADERS)


def _hash(folder: Path, names) -> str:
    h = hashlib.sha256()
    for name in names:
        h.update(name.encode() + b"\0" + (folder / name).read_bytes() + b"\0")
    h.update(" ".join(CFLAGS).encode())
    return h.hexdigest()[:16]


def compiler() -> str:
    """The host's C compiler (``$CC``, else ``cc``), or :class:`CBuildError`."""
    name = os.environ.get("CC") or "cc"
    found = shutil.which(name)
    if found is None:
        raise CBuildError(f"the C firmware needs a C compiler: {name!r} is not on PATH "
                          f"(install gcc, e.g. `apt-get install gcc`, or set CC)")
    return found


def build(out_dir: Path | None = None, *, src: Path = HERE) -> Path:
    """Compile the library into ``out_dir`` (default: next to the sources);
    return its path. Written to a temporary file and renamed, so concurrent
    builders (pytest-xdist workers) never load a half-written library."""
    out_dir = Path(out_dir) if out_dir is not None else src
    cc = compiler()
    out = out_dir / LIBRARY
    out_dir.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=".libomnifw-", suffix=".tmp", dir=out_dir)
    os.close(fd)
    cmd = [cc, *CFLAGS, f'-DOMNIFW_SOURCE_HASH="{build_hash(src)}"', "-o", tmp,
           *(str(src / s) for s in SOURCES + IMAGE_SOURCES), "-lm"]
    try:
        proc = subprocess.run(cmd, capture_output=True, text=True)
        if proc.returncode:
            first = (proc.stderr.strip().splitlines() or ["(no message)"])[0]
            raise CBuildError(f"compiling the C firmware failed (exit {proc.returncode}): "
                              f"{first}")
        os.chmod(tmp, 0o755)
        os.replace(tmp, out)
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)
    return out
