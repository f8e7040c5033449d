"""cffi (API mode) build of the C library into ``teleolearn.rprop._rprop``.

Run by ``pip install -e .`` and ``setup.py build_ext --inplace`` through
setup.py's ``cffi_modules``. The C sources are compiled into the extension.

Flags: ``-O3 -ffp-contract=fast`` plus the best ``-march`` this machine can
run: ``native`` if a probe compiled with it runs here (and every ISA
extension the compiler enabled is reported usable by the CPU and OS), else
``x86-64-v3``, else ``x86-64-v2``, else no ``-march`` (portable). Set
``TELEOLEARN_RPROP_MARCH`` to force one (``portable`` for none), e.g. when
building for other machines.
"""

from __future__ import annotations

import os
import re
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

from cffi import FFI

HERE = Path(__file__).resolve().parent
HEADER = HERE / "rprop.h"
SOURCES = [HERE / "src" / "rprop.c"]
DEPENDS = [HEADER, HERE / "src" / "kernel.h"]

PORTABLE_FLAGS = ["-O2", "-ffp-contract=off"]  # the reference build the tests compare against


def cdef_source() -> str:
    """The declarations between the CDEF markers of rprop.h (no preprocessor lines)."""
    text = HEADER.read_text()
    m = re.search(r"/\* CDEF BEGIN.*?\*/(.*)/\* CDEF END \*/", text, re.S)
    if not m:
        raise RuntimeError("rprop.h has no CDEF BEGIN/END section")
    body = re.sub(r"/\*.*?\*/", "", m.group(1), flags=re.S)
    return body


_PROBE = r"""
#include <stdio.h>
typedef float v16 __attribute__((vector_size(64)));
int main(void) {
    __builtin_cpu_init();
    int ok = 1;
#define CHECK(m, f) if (m && !__builtin_cpu_supports(f)) { printf("missing %s\n", f); ok = 0; }
#ifdef __SSE4_2__
    CHECK(1, "sse4.2")
#endif
#ifdef __AVX__
    CHECK(1, "avx")
#endif
#ifdef __AVX2__
    CHECK(1, "avx2")
#endif
#ifdef __FMA__
    CHECK(1, "fma")
#endif
#ifdef __AVX512F__
    CHECK(1, "avx512f")
#endif
#ifdef __AVX512BW__
    CHECK(1, "avx512bw")
#endif
#ifdef __AVX512DQ__
    CHECK(1, "avx512dq")
#endif
#ifdef __AVX512VL__
    CHECK(1, "avx512vl")
#endif
    volatile float s = 1.5f;
    v16 a = (v16){0} + s, b = a * a + a;
    float t = 0;
    for (int i = 0; i < 16; i++) t += b[i];
    if (t != 16 * 3.75f) ok = 0;
    return ok ? 0 : 1;
}
"""


def _compiler() -> str:
    return os.environ.get("CC") or shutil.which("cc") or shutil.which("gcc") or "cc"


def _probe(march: str) -> bool:
    cc = _compiler()
    with tempfile.TemporaryDirectory() as d:
        src, exe = Path(d, "probe.c"), Path(d, "probe")
        src.write_text(_PROBE)
        try:
            r = subprocess.run([cc, "-O2", f"-march={march}", str(src), "-o", str(exe)],
                               capture_output=True, timeout=120)
            if r.returncode != 0:
                return False
            return subprocess.run([str(exe)], capture_output=True, timeout=60).returncode == 0
        except (OSError, subprocess.SubprocessError):
            return False


def choose_march() -> str | None:
    forced = os.environ.get("TELEOLEARN_RPROP_MARCH", "").strip()
    if forced:
        return None if forced == "portable" else forced
    for march in ("native", "x86-64-v3", "x86-64-v2"):
        if _probe(march):
            return march
    return None


def fast_flags() -> list[str]:
    march = choose_march()
    flags = ["-O3", "-ffp-contract=fast", "-fno-math-errno", "-std=gnu11", "-pthread"]
    if march:
        flags.append(f"-march={march}")
    return flags


def _describe(flags: list[str]) -> str:
    return " ".join(f for f in flags if f not in ("-std=gnu11", "-pthread"))


def make_builder(absolute: bool = False) -> FFI:
    ffi = FFI()
    ffi.cdef(cdef_source())
    flags = fast_flags()
    print(f"teleolearn.rprop: compiling with {' '.join(flags)}", file=sys.stderr)
    cwd = Path.cwd()
    ffi.set_source(
        "teleolearn.rprop._rprop",
        '#include "rprop.h"',
        sources=[str(p) if absolute or not p.is_relative_to(cwd) else str(p.relative_to(cwd)) for p in SOURCES],
        include_dirs=[str(HERE)],
        depends=[str(p) for p in DEPENDS],
        extra_compile_args=flags + [f'-DRP_BUILD_FLAGS="{_describe(flags)}"'],
        extra_link_args=["-pthread"],
        libraries=["m"],
    )
    return ffi


INPLACE = HERE / "python" / "_rprop.abi3.so"  # where `pip install -e .` puts it too


def build_inplace(force: bool = False) -> Path:
    """Rebuild libs/rprop_c/python/_rprop.abi3.so if a source is newer (what `make install` runs).

    Needs only cffi and a C compiler, not setuptools' pyproject parsing."""
    deps = [HEADER, *SOURCES, *DEPENDS, Path(__file__).resolve()]
    if (not force and INPLACE.exists()
            and max(p.stat().st_mtime for p in deps) <= INPLACE.stat().st_mtime):
        print(f"teleolearn.rprop: {INPLACE.name} is up to date", file=sys.stderr)
        return INPLACE
    ffi = make_builder(absolute=True)
    with tempfile.TemporaryDirectory() as d:
        built = Path(ffi.compile(tmpdir=d, target="_rprop.abi3.so", verbose=False))
        tmp = INPLACE.with_name(INPLACE.name + ".tmp")
        shutil.copy2(built, tmp)
        os.replace(tmp, INPLACE)
    print(f"teleolearn.rprop: built {INPLACE}", file=sys.stderr)
    return INPLACE


if __name__ == "__main__":
    build_inplace(force="--force" in sys.argv[1:])
else:  # setuptools (setup.py cffi_modules) reads this
    ffibuilder = make_builder()
