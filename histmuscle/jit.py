"""CasADi functions compiled to C once and kept on disk (the compiled jumper, the collocation's
point derivatives).

CasADi's JIT writes the generated C, compiles it with gcc (``-O1``: 10-90 s for our functions)
and loads the shared object; here the result is saved with the compiled code embedded
(``jit_serialize: embed``) under :func:`jit_cache_dir`, keyed by the serialised graph, the
options and the CasADi version, so that only the first process compiles.
"""

from __future__ import annotations

import hashlib
import os
import tempfile
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path

import casadi as ca

__all__ = ["jit_cache_dir", "jit_cached", "jit_function"]


def jit_cache_dir() -> Path:
    """Where JIT-compiled functions (the compiled jumper's, the collocation's) are kept:
    ``$HISTMUSCLE_JIT_CACHE`` or ``~/.cache/histmuscle/jit`` (safe to delete)."""
    env = os.environ.get("HISTMUSCLE_JIT_CACHE")
    return Path(env) if env else Path.home() / ".cache" / "histmuscle" / "jit"


# cleanups off: sources, objects and libraries live in the scratch directory (_scratch_cwd),
# removed at once (a loaded library stays mapped); CasADi would try again later, and warn
_JIT_OPTIONS = {
    "jit": True,
    "compiler": "shell",
    "jit_serialize": "embed",
    "jit_cleanup": False,
    "jit_options": {"flags": ["-O1"], "verbose": False, "cleanup": False},
}


@contextmanager
def _scratch_cwd() -> Iterator[None]:
    """CasADi's JIT writes C sources, and unpacks the shared objects of loaded functions, into
    the working directory: let it do so in a temporary one (a process-wide chdir, restored)."""
    old = os.getcwd()
    with tempfile.TemporaryDirectory(prefix="histmuscle_jit_") as scratch:
        os.chdir(scratch)
        try:
            yield
        finally:
            os.chdir(old)


def jit_cached(name: str, material: str, build: Callable[[dict], ca.Function]) -> ca.Function:
    """``build(jit options)`` (CasADi compiles the generated C with gcc -O1: ~10-20 s for a
    function), kept on disk with the compiled code embedded and loaded from there by later
    processes; keyed by ``material`` (the serialised graph and
    options) and the CasADi version."""
    # the JIT options too: a function loaded from the cache keeps the options it was built with
    # (e.g. where its shared object is unpacked)
    tag = f"{material}|{_JIT_OPTIONS!r}|{ca.__version__}"
    key = hashlib.sha256(tag.encode()).hexdigest()[:32]
    path = (jit_cache_dir() / f"{name}_{key}.casadi").absolute()
    with _scratch_cwd():
        if path.exists():
            try:
                return ca.Function.load(str(path))
            except RuntimeError:  # unreadable (e.g. written by another build): compile again
                pass
        F = build(_JIT_OPTIONS)
        try:
            path.parent.mkdir(parents=True, exist_ok=True)
            tmp = path.with_name(f"{path.name}.{os.getpid()}.tmp")
            F.save(str(tmp))
            os.replace(tmp, path)  # atomic: a concurrent process sees the whole file or none
        except OSError:  # read-only home: the compiled function still serves this process
            pass
    return F


def jit_function(f: ca.Function) -> ca.Function:
    """The SX function ``f`` compiled to C (cached, see :func:`jit_cached`)."""
    args = f.sx_in()
    return jit_cached(
        f.name(),
        f.serialize(),
        lambda jo: ca.Function(f.name(), args, f.call(args), f.name_in(), f.name_out(), jo),
    )
