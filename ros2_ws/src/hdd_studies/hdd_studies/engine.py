"""Which engine runs the studies' loops: the compiled kernels or the Python objects.

``'compiled'`` (:mod:`hdd_studies.kernels`, numba) is the default where numba is installed,
``'python'`` (the scalar classes and their numpy batched twins, the reference) where it is not.
A caller passes ``engine=`` to :func:`hdd_studies.section5.loop.simulate` or
:func:`hdd_studies.spinstand.engine.run_batch`, or leaves it None for the process default; the
scripts' ``--engine`` flag (:func:`add_engine_argument`, :func:`engine_from_args`) sets that
default, in the environment (:data:`ENV`) so that worker processes inherit it, and says in one
line which engine runs. Loops whose parts have no kernel run on the Python engine whatever is
chosen (:mod:`hdd_studies.kernels` lists them). ``python -m hdd_studies.warm_kernels`` compiles
the kernels into their on-disk cache (``make venv`` does, so that no test or study process of a
new checkout pays the compile time). No ROS imports.
"""

from __future__ import annotations

import argparse
import os
import sys

from hdd_common import jit

__all__ = ['ENGINES', 'ENV', 'add_engine_argument', 'default_engine', 'describe',
           'engine_from_args', 'resolve', 'set_default']

ENGINES = ('python', 'compiled')
"""The engines: the Python reference and the numba kernels."""

ENV = 'HDD_SERVO_ENGINE'
"""Environment variable holding the process default (set by :func:`set_default`)."""


def default_engine() -> str:
    """The process default: :data:`ENV` if set to an engine this machine has, else
    'compiled' where numba is importable, 'python' where it is not."""
    env = os.environ.get(ENV, '')
    if env == 'python' or (env == 'compiled' and jit.AVAILABLE):
        return env
    return 'compiled' if jit.AVAILABLE else 'python'


def resolve(engine: str | None) -> str:
    """``engine``, or the default for None.

    Raises
    ------
    ValueError
        An unknown name, or 'compiled' without numba (one line saying why).
    """
    if engine is None:
        return default_engine()
    if engine not in ENGINES:
        raise ValueError(f'engine must be one of {", ".join(ENGINES)}, got {engine!r}')
    if engine == 'compiled' and not jit.AVAILABLE:
        raise ValueError(f'engine compiled needs numba: {jit.UNAVAILABLE_REASON}')
    return engine


def set_default(engine: str) -> None:
    """Make ``engine`` the default of this process and of the processes it starts."""
    os.environ[ENV] = resolve(engine)


def describe(engine: str) -> str:
    """The one line that says which engine runs (and why, for the Python one by default)."""
    if engine == 'compiled':
        import numba

        return f'engine: compiled (numba {numba.__version__})'
    if jit.AVAILABLE:
        return 'engine: python'
    return f'engine: python ({jit.UNAVAILABLE_REASON})'


def add_engine_argument(p: argparse.ArgumentParser) -> None:
    """The ``--engine {python,compiled}`` flag (default: compiled where numba is installed)."""
    p.add_argument('--engine', choices=ENGINES, default=None,
                   help='loop engine: compiled (numba kernels; the default where numba is '
                        'installed) or python (the reference objects; the default without '
                        'numba)')


def engine_from_args(p: argparse.ArgumentParser, args: argparse.Namespace,
                     stream=None) -> str:
    """Check ``--engine`` (a one-line usage error through ``p``: 'compiled' without numba),
    make it the process default, and say which engine runs in one line on ``stream``
    (default stderr)."""
    try:
        engine = resolve(args.engine)
    except ValueError as exc:
        p.error(f'--engine: {exc}')
    set_default(engine)
    print(describe(engine), file=sys.stderr if stream is None else stream, flush=True)
    return engine
