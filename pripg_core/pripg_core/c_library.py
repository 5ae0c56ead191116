"""Build and load the project's compiled C helpers (ctypes, no Python C API).

Two hot paths are one C file each: the Go2 control tick (pripg_sim_node/pripg_sim_node/csrc/go2_tick.c,
go2_tick.py) and the SAC update (pripg_learner_node/algorithms/fast/csrc/sac_update.c, fast/kernel.py). A
CLibrary compiles its file with the C compiler ($CC, default gcc) into $PRIPG_BUILD_DIR
(default ~/.cache/pripg_rl) under a name hashed from the source, the compile command and a
version string of what it is built against, so a stale build never loads; the build goes to a
temporary name and is renamed, so a killed or concurrent build never leaves half a file.
"""

from __future__ import annotations

import argparse
import ctypes
import hashlib
import os
import platform
import shlex
import subprocess
import sys
import tempfile
from collections.abc import Callable
from pathlib import Path


def build_dir() -> Path:
    return Path(os.environ.get("PRIPG_BUILD_DIR", Path.home() / ".cache" / "pripg_rl"))


def compiler() -> list[str]:
    return shlex.split(os.environ.get("CC", "gcc"))


def arch_flags() -> list[str]:
    """x86-64-v3 (AVX2 + FMA, 2013 on) rather than -march=native: a build in a Docker image
    must run on other machines too."""
    return ["-march=x86-64-v3"] if platform.machine() in ("x86_64", "AMD64") else []


X86_64_V3 = ("avx", "avx2", "bmi1", "bmi2", "f16c", "fma", "movbe")  # /proc/cpuinfo flags


def missing_cpu_features() -> list[str]:
    """The x86-64-v3 features (arch_flags) this CPU lacks: a build would die of SIGILL here.
    Empty off x86 or where /proc/cpuinfo cannot be read."""
    if not arch_flags():
        return []
    try:
        text = Path("/proc/cpuinfo").read_text()
    except OSError:
        return []
    flags = next((line.split(":", 1)[1].split() for line in text.splitlines()
                  if line.startswith("flags")), None)
    return [] if flags is None else [f for f in X86_64_V3 if f not in flags]


class CLibrary:
    """One C file as a shared library.

    flags(output) -> the compile command's arguments after the compiler (source and output
    included); configure(lib) sets the ctypes signatures; build_hint is the command that
    builds it, for the load error.
    """

    def __init__(self, name: str, source: Path, flags: Callable[[Path], list[str]],
                 version: str, configure: Callable[[ctypes.CDLL], None], build_hint: str) -> None:
        self.name, self.source, self.flags, self.version = name, Path(source), flags, version
        self.configure, self.build_hint = configure, build_hint
        self._lib: ctypes.CDLL | None = None
        self._error: str | None = None

    def compile_command(self, output: Path) -> list[str]:
        return [*compiler(), *self.flags(output)]

    def path(self) -> Path:
        h = hashlib.sha256(self.source.read_bytes())
        h.update(self.version.encode())
        h.update(" ".join(self.compile_command(Path("x"))).encode())
        return build_dir() / f"{self.name}_{h.hexdigest()[:12]}.so"

    def build(self, verbose: bool = False) -> Path:
        """Compile unless this exact build exists; returns its path. RuntimeError with the
        compiler's last lines on failure."""
        target = self.path()
        if target.exists():
            return target
        target.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(dir=target.parent, prefix=target.stem + ".", suffix=".tmp")
        os.close(fd)
        tmp_path = Path(tmp)
        cmd = self.compile_command(tmp_path)
        if verbose:
            print(" ".join(shlex.quote(c) for c in cmd), flush=True)
        try:
            proc = subprocess.run(cmd, capture_output=True, text=True)
            if proc.returncode != 0:
                tail = "\n".join((proc.stderr or proc.stdout).strip().splitlines()[-15:])
                raise RuntimeError(f"building {self.source.name} failed (exit "
                                   f"{proc.returncode}):\n{tail}")
            os.replace(tmp_path, target)
        finally:
            tmp_path.unlink(missing_ok=True)
        return target

    def load(self) -> ctypes.CDLL | None:
        """The library, or None (not built or does not load; load_error() says why)."""
        if self._lib is not None or self._error is not None:
            return self._lib
        missing = missing_cpu_features()
        if missing:
            self._error = f"this CPU lacks {', '.join(missing)} (the build targets x86-64-v3)"
            return None
        try:
            path = self.path()
        except (OSError, RuntimeError) as exc:  # the source or what it builds against is missing
            self._error = str(exc)
            return None
        if not path.exists():
            self._error = f"not built ({path}); build it with: {self.build_hint}"
            return None
        try:
            lib = ctypes.CDLL(str(path))
            self.configure(lib)
        except (OSError, AttributeError) as exc:
            self._error = f"{path} does not load: {exc}"
            return None
        self._lib = lib
        return lib

    def load_error(self) -> str | None:
        return self._error

    def main(self, description: str, argv: list[str] | None = None) -> None:
        """The module's command line: build (or only --check) and load."""
        p = argparse.ArgumentParser(description=description)
        p.add_argument("--check", action="store_true", help="only check that the build loads")
        p.add_argument("--verbose", action="store_true")
        args = p.parse_args(argv)
        if not args.check:
            try:
                print(f"built {self.build(args.verbose)}")
            except (RuntimeError, OSError) as exc:
                sys.exit(f"error: {exc}")
        if self.load() is None:
            sys.exit(f"error: {self.name}: {self.load_error()}")
        print(f"loads: {self.path()}")
