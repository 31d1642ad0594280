"""Numba, where it is installed: the one guarded import of the compiled kernels.

The kernel modules (``hdd_plant.kernels``, ``hdd_controller.kernels``, ``hdd_nn.kernels``,
``hdd_studies.kernels``) decorate their functions with :func:`njit` from here. With numba
installed that is ``numba.njit(cache=True)`` (never ``fastmath``: the kernels must round as the
Python reference does); without it the decorator returns the function unchanged, so the modules
still import and :data:`AVAILABLE` tells the engine selection (:mod:`hdd_studies.engine`) to use
the Python engine.

Compiled code is cached on disk (``cache=True``), in ``$NUMBA_CACHE_DIR/hdd-servo-KEY`` (or,
without ``NUMBA_CACHE_DIR``, ``$XDG_CACHE_HOME`` or ``~/.cache``, else the temporary
directory), where KEY hashes the kernel modules' sources and numba's version. Numba checks only
the file of the function it compiled, not the modules it calls (a changed
``hdd_plant/kernels.py`` would leave a loop of ``hdd_studies/kernels.py`` stale); a new KEY for
any change of any kernel module rules that out. A directory that cannot be written is skipped
(the next one is tried); with none, the kernels compile in every process (:data:`CACHE_DIR` is
then None). The parallel loops run on a fork-safe threading layer (TBB where it is installed,
else numba's workqueue; ``NUMBA_THREADING_LAYER`` overrides). No ROS imports.
"""

from __future__ import annotations

import hashlib
import importlib.metadata
import importlib.util
import os
import tempfile
from pathlib import Path

__all__ = ['AVAILABLE', 'CACHE_DIR', 'DGEMV', 'KERNEL_PACKAGES', 'UNAVAILABLE_REASON', 'njit',
           'prange']

KERNEL_PACKAGES = ('hdd_plant', 'hdd_controller', 'hdd_nn', 'hdd_studies')
"""The packages whose ``kernels.py`` holds compiled kernels (their sources key the cache)."""


def _sources_key() -> str:
    """Hash of this module, every ``kernels.py`` of :data:`KERNEL_PACKAGES` and numba's
    version (found without importing the packages)."""
    h = hashlib.sha256(Path(__file__).read_bytes())
    try:
        h.update(importlib.metadata.version('numba').encode())
    except importlib.metadata.PackageNotFoundError:
        pass
    for pkg in KERNEL_PACKAGES:
        spec = importlib.util.find_spec(pkg)
        for loc in (spec.submodule_search_locations or []) if spec is not None else []:
            f = Path(loc) / 'kernels.py'
            if f.is_file():
                h.update(f.read_bytes())
    return h.hexdigest()[:16]


def _usable(target: Path) -> bool:
    """Whether ``target`` exists or can be made, and a file can be written in it."""
    try:
        target.mkdir(parents=True, exist_ok=True)
        with tempfile.NamedTemporaryFile(dir=target):
            pass
    except OSError:
        return False
    return True


def _cache_dir() -> str | None:
    """The cache directory of this KEY (module docstring), set as ``NUMBA_CACHE_DIR``; None if
    no candidate can be written."""
    name = f'hdd-servo-{_sources_key()}'
    given = os.environ.get('NUMBA_CACHE_DIR', '')
    if given and Path(given).name == name:  # a parent process's choice
        return given if _usable(Path(given)) else None
    home = os.environ.get('XDG_CACHE_HOME') or os.path.join(os.path.expanduser('~'), '.cache')
    for base in (given, home, tempfile.gettempdir()):
        if base and _usable(Path(base) / name):
            os.environ['NUMBA_CACHE_DIR'] = str(Path(base) / name)
            return os.environ['NUMBA_CACHE_DIR']
    return None


def _identity_njit(*args, **kwargs):
    if len(args) == 1 and callable(args[0]) and not kwargs:
        return args[0]
    return lambda f: f


CACHE_DIR = None
"""Where the compiled kernels are cached (None: nowhere, or numba is not installed)."""
try:
    import numba
except ImportError as exc:  # numba is optional: the Python engine runs everything
    AVAILABLE = False
    UNAVAILABLE_REASON = f'numba is not importable ({exc})'
else:
    AVAILABLE = True
    UNAVAILABLE_REASON = ''
    CACHE_DIR = _cache_dir()
    numba.config.CACHE_DIR = CACHE_DIR or ''
    # The studies fork workers (the spin-stand study's second process); a child forked after
    # a parallel kernel ran on GNU OpenMP (numba's first choice) is terminated. In the
    # environment, not only numba.config: numba re-reads its configuration when it compiles.
    if not os.environ.get('NUMBA_THREADING_LAYER'):
        os.environ['NUMBA_THREADING_LAYER'] = 'forksafe'
        numba.config.THREADING_LAYER = 'forksafe'

DGEMV_SYMBOL = 'hdd_servo_scipy_dgemv'
DGEMV = None
"""``numba.types.ExternalFunction`` of scipy's Fortran ``dgemv`` (every argument a pointer:
trans, m, n, alpha, a, lda, x, incx, beta, y, incy), or None without numba or that capsule."""


def _capsule_address(capsule) -> int:
    import ctypes

    name = ctypes.pythonapi.PyCapsule_GetName
    name.restype, name.argtypes = ctypes.c_char_p, [ctypes.py_object]
    pointer = ctypes.pythonapi.PyCapsule_GetPointer
    pointer.restype, pointer.argtypes = ctypes.c_void_p, [ctypes.py_object, ctypes.c_char_p]
    return pointer(capsule, name(capsule))


if AVAILABLE:
    try:
        import llvmlite.binding
        from scipy.linalg import cython_blas
    except ImportError:  # numpy.dot's path stays (the same routine, numba's checks around it)
        pass
    else:
        llvmlite.binding.add_symbol(DGEMV_SYMBOL,
                                    _capsule_address(cython_blas.__pyx_capi__['dgemv']))
        _P = numba.types.voidptr
        DGEMV = numba.types.ExternalFunction(DGEMV_SYMBOL, numba.types.void(*[_P] * 11))

    def njit(*args, **kwargs):
        """``numba.njit`` with ``cache=True`` where a cache directory could be set up (and
        no fastmath)."""
        kwargs.setdefault('cache', CACHE_DIR is not None)
        if kwargs.get('fastmath'):
            raise ValueError('the kernels must not use fastmath')
        return numba.njit(*args, **kwargs)

    prange = numba.prange
else:
    njit = _identity_njit
    prange = range
