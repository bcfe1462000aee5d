"""What a golden hash depends on besides our code: the CPU, the numerical libraries, libc.

Bit-for-bit reproducibility holds for a seed *on one platform*: numpy's SIMD kernels (chosen
by the CPU's features at run time), glibc's libm (FMA variants chosen by ifunc) and numba/LLVM's
code generation may round a transcendental function's last bit differently on another CPU or
library release. Measured: on 2026-12-22 an AMD EPYC (AVX2, no AVX-512) with numpy 2.4.6 and
numba 0.68.1 reproduced every golden's behaviour (ticks, time, completion, collisions, LOA
switches, path length to 0.1 mm) but not one golden's hash, with our code unchanged.

So a golden file keeps, per case, the hash of each platform it was recorded on; a case is
checked bit for bit where the platform is known, and on an unknown platform its behaviour
summary is checked and the missing bit-level check is reported (record it with
``--add-platform`` once the summary matches and no code changed).
"""

from __future__ import annotations

import platform
from importlib import metadata
from typing import Any

LIBRARIES = ("numpy", "numba", "llvmlite", "scipy", "scikit-image")


def _cpu_model() -> str:
    try:
        with open("/proc/cpuinfo", encoding="utf-8") as f:
            for line in f:
                if line.startswith("model name"):
                    return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def _simd() -> list[str]:
    try:
        from numpy._core._multiarray_umath import __cpu_features__ as feats
    except ImportError:  # pragma: no cover - numpy layout changed
        return []
    return sorted(k for k, v in feats.items() if v)


def fingerprint() -> dict[str, Any]:
    """The platform a hash was computed on (compared as a whole)."""
    libs = {}
    for name in LIBRARIES:
        try:
            libs[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            libs[name] = None
    return {"machine": platform.machine(), "cpu": _cpu_model(), "simd": _simd(),
            "libc": "-".join(platform.libc_ver()), "python": platform.python_version(),
            "libraries": libs}


def accepted(entry: dict[str, Any]) -> list[tuple[str, dict[str, Any] | None]]:
    """(hash, platform or None when not recorded) pairs a golden entry accepts."""
    out: list[tuple[str, dict[str, Any] | None]] = [(entry["sha256"], entry.get("platform"))]
    out += [(v["sha256"], v["platform"]) for v in entry.get("variants", [])]
    return out


def known_platform(entry: dict[str, Any], here: dict[str, Any]) -> bool:
    """Whether ``entry`` holds a hash recorded on exactly this platform."""
    return any(p == here for _, p in accepted(entry))


def add_variant(entry: dict[str, Any], sha256: str, here: dict[str, Any]) -> None:
    """Record this platform's hash beside the others (replacing an older one of it)."""
    keep = [v for v in entry.get("variants", []) if v["platform"] != here]
    entry["variants"] = [*keep, {"sha256": sha256, "platform": here}]
