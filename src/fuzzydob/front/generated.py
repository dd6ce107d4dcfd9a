"""The package's generated files, written from their sources: ``python -m fuzzydob.front.generated``.

``engine/solvers/_generic.py``, the generic right-hand side (:func:`fuzzydob.engine.generic.source`),
and ``engine/solvers/_builtin_roles.py``, the wrappers of the built-in components' kernels for it
(:func:`builtin_source`), which needs the paper's loops to find those kernels: so it is written
here, above the layers it reads, and not by the engine.  A test checks that both are current.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np

from .. import paper
from .._version import __version__
from ..closed_loop import ClosedLoop
from ..engine import cache, codegen
from ..engine.generic import (BUILTIN_PATH, OPTIONS_LINE, PATH, ROLE_ABI, _sources_digest, _wrapper_name,
                              abi_arguments, source)
from ..system.base import Sized
from ..system.controller import AdaptiveFuzzyController
from ..system.disturbances import SinusoidalDisturbance
from ..system.actuator import Actuator
from ..system.dob import OBSERVERS, ExtendedStateObserver
from ..system.filtered_error import FilteredError
from ..system.plants import LinearPlant
from ..system.sensing.high_gain import HighGainObserver


def _canonical_loops() -> list:
    """Loops whose components hold every built-in kernel of the roles of :data:`fuzzydob.engine.generic.ROLE_ABI`."""
    loops = [paper.paper_example(ex, observer=obs, kdot=kdot)
             for ex in (1, 2) for obs in OBSERVERS for kdot in ("exact", "levant") if kdot == "exact" or obs == "state-gain"]
    base = loops[0]
    loops.append(ClosedLoop(**{**base.__dict__, "disturbance": paper.remark2_case1(), "x0": base.x0}))
    loops.append(ClosedLoop(**{**base.__dict__, "disturbance": paper.remark2_case2(), "x0": base.x0}))
    smooth = ClosedLoop(plant=LinearPlant(a=(-0.5, -0.6), b=1.2, a0=0.1), disturbance=SinusoidalDisturbance(),
                        observer=base.observer, x0=(0.3, 0.6), controller=AdaptiveFuzzyController(c1=2.0, gamma=1.0, Gamma=1.5),
                        filtered_error=FilteredError.from_q(1.5, 2))
    loops.append(smooth)
    loops.append(dataclasses.replace(smooth, controller=AdaptiveFuzzyController(c1=2.0, gamma=1.0, Gamma=2.0 * np.eye(5))))
    for Gamma in (1.5, 2.0 * np.eye(5)):  # the projection of (9) onto a ball
        loops.append(dataclasses.replace(smooth, controller=AdaptiveFuzzyController(c1=2.0, gamma=1.0, Gamma=Gamma, W_max=1.0)))
    # output feedback, the ESO both ways, an actuator with every stage and the anti-windup system
    loops.append(paper.paper_example(1, observer="eso"))
    loops.append(dataclasses.replace(paper.paper_example(2, observer="eso"),
                                     observer=ExtendedStateObserver(omega_o=9.0, n=2, states="measured")))
    loops += [dataclasses.replace(base, state_observer=HighGainObserver(epsilon=0.1, saturation=saturation))
              for saturation in (None, 2.0)]
    actuator = Actuator(u_max=20.0, tau=0.05, rate_max=200.0, dead_zone=(-0.1, 0.1), quantum=0.01)
    loops.append(dataclasses.replace(base, actuator=actuator,
                                     controller=dataclasses.replace(base.controller, anti_windup=True)))
    return loops


def _builtin_kernels() -> dict:
    """``{(role, module, name): kernel}`` of every built-in kernel without a shape, in a fixed order."""
    found = {}
    for loop in _canonical_loops():
        for role, kernel in codegen.structure(loop).items():
            if role in ROLE_ABI and not isinstance(kernel, Sized):
                fn = kernel.py_func
                found.setdefault((role, fn.__module__, fn.__name__), kernel)
    return dict(sorted(found.items()))


def builtin_source() -> str:
    """The source of ``solvers/_builtin_roles.py``: a wrapper for each built-in kernel, compiled
    lazily (numba's cache beside the package), casting results to the role's floats."""
    kernels = _builtin_kernels()
    # the kernels call helpers of other files: every file of system/ decides them
    files = sorted(p.relative_to(cache.PACKAGE_ROOT).as_posix() for p in (cache.PACKAGE_ROOT / "system").rglob("*.py"))
    files += ["layout.py", "engine/generic.py"]
    imports, defs, table = [], [], []
    for i, ((role, module, name), kernel) in enumerate(kernels.items()):
        imports.append(f"from {module} import {name} as _k{i}")
        result = ROLE_ABI[role][1]
        params, passed = abi_arguments(role)
        call = f"_k{i}({', '.join(passed)})"
        body = {"-": f"    {call}", "f": f"    return float({call})",
                "ff": f"    a, b = {call}\n    return float(a), float(b)"}[result]
        wname = _wrapper_name(role, module, name)
        defs.append(f"@njit(**_OPTIONS)\ndef {wname}({', '.join(params)}):\n{body}\n")
        table.append(f"    ({role!r}, {module!r}, {name!r}): {wname},\n")
    return (f"# The built-in components' kernels for the generic right-hand side, generated by fuzzydob {__version__}\n"
            "# (python -m fuzzydob.front.generated writes it; a test checks it is current); do not edit.  Each wrapper\n"
            "# compiles at its first use, for its role's signature, once per installation.  numba does not see an\n"
            "# edit to a kernel it calls, so the package uses this file only while DIGEST is that of FILES.\n"
            f"DIGEST = {_sources_digest(files)!r}\n"
            f"FILES = {tuple(files)!r}\n\n"
            "from numba import carray, njit\n\n" + "\n".join(imports) + "\n\n"
            + OPTIONS_LINE + "\n\n" + "\n\n".join(defs) + "\n\n#: (role, the kernel's module, its name) -> its wrapper\nWRAPPERS = {\n"
            + "".join(table) + "}\n")


def write() -> tuple[Path, Path]:
    """Write ``engine/solvers/_generic.py`` and ``engine/solvers/_builtin_roles.py`` from their sources."""
    PATH.write_text(source(), encoding="utf-8")
    BUILTIN_PATH.write_text(builtin_source(), encoding="utf-8")
    return PATH, BUILTIN_PATH


if __name__ == "__main__":
    print(*write(), sep="\n")
