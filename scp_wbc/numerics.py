"""Which CPU code paths the numerical libraries of the loop take, and pinning them for portability.

Every numerical library in the closed loop picks its kernels by the CPU it runs on: numpy's
transcendental functions (``exp``, ``arctan2``: AVX-512 versions), OpenBLAS under numpy and
scipy (a kernel set per core type), ProxSuite (a build per instruction set, chosen at import),
torch's ATen kernels and oneDNN convolutions, MKL. Each choice rounds differently in the last
bits, and a closed loop of 60 000 controller ticks and hundreds of policy calls turns those bits
into another trajectory: the same trial, seed and code give another run log on another CPU.

``portable`` numerics pin each library to its AVX2 code path (most x86-64 CPUs since 2013-2015
has it) and route torch's convolutions through ATen and MKL rather than oneDNN, so that machines
that differ only above AVX2 (AVX-512, other OpenBLAS core types, other CPU models) run the same
kernels. The settings are environment variables the libraries read when they load,
so they must be in place before numpy, torch or ProxSuite are imported: set
``SCP_WBC_NUMERICS=portable`` in the environment, or pass ``scp-wbc --numerics portable``.
Worker processes inherit them. ``native`` (the default) leaves every library to its own choice.
"""

from __future__ import annotations

import importlib
import importlib.util
import logging
import os
import sys
import types
from typing import Any

ENV_VAR = "SCP_WBC_NUMERICS"
MODES = ("native", "portable")

#: What ``portable`` sets (each library's own variable for its instruction-set ceiling).
PORTABLE_ENV: dict[str, str] = {
    "OPENBLAS_CORETYPE": "Haswell",          # OpenBLAS (numpy's and scipy's): the AVX2 kernels
    "NPY_DISABLE_CPU_FEATURES": " ".join((  # numpy: no AVX-512 dispatch targets
        "AVX512F", "AVX512CD", "AVX512_KNL", "AVX512_KNM", "AVX512_SKX", "AVX512_CLX", "AVX512_CNL",
        "AVX512_ICL", "AVX512_SPR")),
    "ATEN_CPU_CAPABILITY": "avx2",           # torch ATen kernels
    "ONEDNN_MAX_CPU_ISA": "AVX2",            # torch's oneDNN convolutions
    "MKL_CBWR": "AVX2",                      # MKL under torch: conditional numerical reproducibility
    "MKL_ENABLE_INSTRUCTIONS": "AVX2",
}

#: Modules that read the settings when they load.
_LOADS_SETTINGS = ("numpy", "scipy", "torch", "proxsuite")

log = logging.getLogger(__name__)


class NumericsError(RuntimeError):
    """Portable numerics requested where they cannot take effect."""


def mode() -> str:
    """The requested mode (``SCP_WBC_NUMERICS``; default ``native``).

    Raises:
        NumericsError: an unknown mode.
    """
    m = os.environ.get(ENV_VAR, "native") or "native"
    if m not in MODES:
        raise NumericsError(f"{ENV_VAR}={m!r}: expected one of {list(MODES)}")
    return m


def request(m: str) -> None:
    """Ask for mode ``m`` in this process and the processes it starts; apply it now.

    Raises:
        NumericsError: unknown mode, or ``portable`` after a library that reads the settings was
            already imported (the libraries would keep their native kernels).
    """
    if m not in MODES:
        raise NumericsError(f"--numerics {m!r}: expected one of {list(MODES)}")
    if m == "native" and os.environ.get(ENV_VAR) == "portable":
        raise NumericsError(f"{ENV_VAR}=portable is set in the environment: unset it for native numerics")
    if m == "portable":
        loaded = [name for name in _LOADS_SETTINGS if name in sys.modules]
        if loaded and os.environ.get(ENV_VAR) != "portable":
            raise NumericsError(f"portable numerics must be chosen before {', '.join(loaded)} is imported: "
                                f"set {ENV_VAR}=portable in the environment")
    os.environ[ENV_VAR] = m
    apply()


def apply() -> None:
    """Put the requested mode in place (called when ``scp_wbc`` is imported); a no-op for ``native``.

    Sets :data:`PORTABLE_ENV` and makes ``import proxsuite`` load its AVX2 build. Logs a warning
    for each library that was imported before and so keeps its native kernels.

    Raises:
        NumericsError: ``portable`` on a CPU without AVX2 (read from ``/proc/cpuinfo``: x86-64 Linux).
    """
    if mode() != "portable":
        return
    if not _has_avx2():
        raise NumericsError(f"{ENV_VAR}=portable pins the AVX2 code paths, and this CPU has no AVX2")
    if any(os.environ.get(k) != v for k, v in PORTABLE_ENV.items()):  # not inherited: set them now
        for name in ("numpy", "scipy", "torch"):
            if name in sys.modules:
                log.warning("portable numerics: %s was imported before the settings; it keeps its native kernels", name)
    os.environ.update(PORTABLE_ENV)
    if "proxsuite" not in sys.modules:
        _load_proxsuite_avx2()
    elif not getattr(sys.modules["proxsuite"], "_scp_wbc_portable", False):
        log.warning("portable numerics: proxsuite was imported before the settings; it keeps its native build")


def _has_avx2() -> bool:
    try:
        with open("/proc/cpuinfo") as f:
            for line in f:
                if line.startswith("flags"):
                    return " avx2 " in f" {line.split(':', 1)[1].strip()} "
    except OSError:
        pass
    return False


def _load_proxsuite_avx2() -> None:
    """Make ``proxsuite`` the package with its AVX2 build as its namespace (what its own
    ``__init__`` does with the build it picks by the CPU, AVX-512 first)."""
    spec = importlib.util.find_spec("proxsuite")
    if spec is None or not spec.submodule_search_locations:
        return
    import numpy  # noqa: F401 - loaded first, as proxsuite's own __init__ does (OpenMP linkage)

    pkg = types.ModuleType("proxsuite")
    pkg.__path__ = list(spec.submodule_search_locations)
    pkg.__file__ = spec.origin
    sys.modules["proxsuite"] = pkg
    try:
        build = importlib.import_module("proxsuite.proxsuite_pywrap_avx2")
    except ImportError:
        del sys.modules["proxsuite"]
        raise NumericsError("portable numerics: this ProxSuite has no AVX2 build (proxsuite_pywrap_avx2)") from None
    for key in dir(build):
        if not key.startswith("__"):
            setattr(pkg, key, getattr(build, key))
    pkg._scp_wbc_portable = True
    pkg._submodule = build


def report() -> dict[str, Any]:
    """The code paths in use: mode, numpy's AVX-512 dispatch, OpenBLAS core, ProxSuite build,
    torch's ATen capability and whether its oneDNN convolutions are on (imports numpy, proxsuite
    and torch, and applies :func:`configure_torch`)."""
    import ctypes
    import glob

    import numpy as np

    out: dict[str, Any] = {"mode": mode()}
    try:
        from numpy._core._multiarray_umath import __cpu_features__ as feats
        out["numpy_avx512f"] = bool(feats.get("AVX512F", False))
    except ImportError:
        out["numpy_avx512f"] = None
    out["openblas_core"] = None
    for lib in glob.glob(os.path.join(os.path.dirname(np.__file__), os.pardir, "numpy.libs", "*openblas*")):
        try:
            cdll = ctypes.CDLL(lib)
        except OSError:
            continue
        for sym in ("scipy_openblas_get_corename64_", "openblas_get_corename64_", "openblas_get_corename"):
            fn = getattr(cdll, sym, None)
            if fn is not None:
                fn.restype = ctypes.c_char_p
                out["openblas_core"] = fn().decode()
                break
    import proxsuite

    sub = getattr(proxsuite, "_submodule", None)
    out["proxsuite_build"] = getattr(sub, "__name__", "?").rsplit(".", 1)[-1]
    import torch

    configure_torch(torch)
    out["torch_cpu_capability"] = torch.backends.cpu.get_cpu_capability()
    out["torch_onednn"] = bool(torch.backends.mkldnn.enabled)
    return out


def configure_torch(torch: Any) -> None:
    """Portable mode: torch's convolutions through ATen and MKL (pinned by ``MKL_CBWR``) instead
    of oneDNN, whose kernel choice can follow the CPU model beyond its instruction set. Called
    where the policy's network is defined; a no-op for ``native``."""
    if mode() == "portable":
        torch.backends.mkldnn.enabled = False


def register(sub: Any) -> None:
    """``scp-wbc numerics``: print the code paths in use."""
    p = sub.add_parser("numerics", help="which CPU code paths numpy, OpenBLAS, ProxSuite and torch take",
                       description="Print the numerics mode (scp-wbc --numerics, SCP_WBC_NUMERICS) and the "
                                   "code path each CPU-dispatched library of the loop takes.")
    p.add_argument("--json", action="store_true", help="one JSON object")
    p.set_defaults(func=_run)


def _run(args: Any) -> int:
    import json

    r = report()
    if args.json:
        print(json.dumps(r))
    else:
        for key, value in r.items():
            print(f"{key:22s} {value}")
    return 0
