#!/usr/bin/env python3
"""Build ``ros2_ws/src/hdd_interfaces`` with plain CMake and install it into this venv.

Run it with the venv's interpreter (``make venv`` does, after pip has installed the pinned
``ros-jazzy-*`` wheels): ``.venv/bin/python scripts/build_interfaces.py``. The wheels install
``share/``, ``lib/`` and ``include/`` directly under the venv prefix, so the venv itself is the
ament prefix: the package is configured against it and installed into it
(``CMAKE_INSTALL_PREFIX = sys.prefix``), after which ``import hdd_interfaces.msg`` needs no
environment variables.

Steps: check the prerequisites (exit 2 with one line if one is missing); point the manylinux
paths that the wheels' exported ``share/**/*.cmake`` files name (``/opt/python/...``) at this
interpreter's include folder and numpy's (idempotent); configure, build (``-j2``) and install
in ``build/hdd_interfaces`` (quiet; on failure the log's tail and one line, exit 1); import and
round-trip one message in a fresh interpreter. Standard library only.
"""

from __future__ import annotations

import importlib.util
import os
import re
import shutil
import subprocess
import sys
import sysconfig
import time
import xml.etree.ElementTree as ET
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
PKG = 'hdd_interfaces'
SRC = REPO / 'ros2_ws' / 'src' / PKG
BUILD = REPO / 'build' / PKG
LOG = BUILD / 'build.log'
JOBS = 2
TAIL_LINES = 40
# What the wheels were built with (a manylinux image): CPython's and numpy's include folders.
MANYLINUX_PY_INCLUDE = re.compile(r'/opt/python/cp3\d+-cp3\d+t?/include/python3\.\d+t?')
MANYLINUX_NP_INCLUDE = re.compile(
    r'/opt/python/cp3\d+-cp3\d+t?/lib/python3\.\d+t?/site-packages/numpy/(?:_core|core)/include')

VERIFY = f"""
import sys
from rclpy.serialization import deserialize_message, serialize_message
import {PKG}
from {PKG}.msg import Measurement
m = Measurement()
m.header.stamp.sec, m.header.stamp.nanosec, m.header.frame_id = 3, 250, 'hello/check'
m.y_um, m.d_um = 1.25, -0.5
r = deserialize_message(serialize_message(m), Measurement)
got = (r.header.stamp.sec, r.header.stamp.nanosec, r.header.frame_id, r.y_um, r.d_um)
assert got == (3, 250, 'hello/check', 1.25, -0.5), got
print({PKG}.__file__)
"""


class StepError(Exception):
    """A build step failed; the message is the one summary line."""


def fail(msg: str, code: int) -> None:
    print(f'build_interfaces: {msg}', file=sys.stderr)
    sys.exit(code)


def missing_prerequisite() -> str | None:
    """The first missing prerequisite, as one line (None when all are there)."""
    prefix = Path(sys.prefix)
    if sys.prefix == sys.base_prefix:
        return (f'{sys.executable} is not a venv interpreter: run this with the venv\'s python '
                '(make venv)')
    if not (prefix / 'share' / 'rosidl_default_generators').is_dir():
        return (f'the ros-jazzy wheels are not installed in {prefix}: pip install -r '
                'requirements.txt first (make venv)')
    if shutil.which('cmake') is None:
        return 'cmake not found on PATH (Debian: apt-get install cmake)'
    for what, var, names in (('C', 'CC', ('cc', 'gcc', 'clang')),
                             ('C++', 'CXX', ('c++', 'g++', 'clang++'))):
        cands = [os.environ[var].split()[0]] if os.environ.get(var) else list(names)
        if not any(shutil.which(c) for c in cands):
            return (f'no {what} compiler found on PATH (tried {", ".join(cands)}; Debian: '
                    'apt-get install build-essential)')
    include = Path(sysconfig.get_paths()['include'])
    if not (include / 'Python.h').is_file():
        ver = f'{sys.version_info[0]}.{sys.version_info[1]}'
        return (f'Python.h not found in {include} (install the Python development headers, '
                f'e.g. Debian: apt-get install python{ver}-dev)')
    if importlib.util.find_spec('numpy') is None:
        return f'numpy is not importable by {sys.executable}: pip install -r requirements.txt'
    return None


def fix_cmake_paths(prefix: Path, py_include: str, np_include: str) -> int:
    """Point the manylinux include paths of ``prefix/share/**/*.cmake`` here; files changed."""
    changed = 0
    for path in sorted((prefix / 'share').rglob('*.cmake')):
        if not path.is_file():
            continue
        text = path.read_text(encoding='utf-8', errors='surrogateescape')
        if '/opt/python/' not in text:
            continue
        new = MANYLINUX_NP_INCLUDE.sub(lambda _: np_include, text)
        new = MANYLINUX_PY_INCLUDE.sub(lambda _: py_include, new)
        if new != text:
            path.write_text(new, encoding='utf-8', errors='surrogateescape')
            changed += 1
    return changed


def cached_prefix(cache: Path) -> str | None:
    if not cache.is_file():
        return None
    for line in cache.read_text(errors='replace').splitlines():
        if line.startswith('CMAKE_INSTALL_PREFIX:'):
            return line.split('=', 1)[1]
    return None


def run_step(name: str, argv: list[str], env: dict[str, str]) -> None:
    with LOG.open('a') as log:
        log.write(f'\n$ {" ".join(argv)}\n')
        log.flush()
        r = subprocess.run(argv, cwd=REPO, env=env, stdout=log, stderr=subprocess.STDOUT,
                           stdin=subprocess.DEVNULL)
    if r.returncode != 0:
        raise StepError(f'{name} failed (exit {r.returncode}); full log: {LOG}')


def build(prefix: Path) -> None:
    # A build folder configured for another prefix caches that prefix's package paths.
    if cached_prefix(BUILD / 'CMakeCache.txt') not in (None, str(prefix)):
        shutil.rmtree(BUILD)
    BUILD.mkdir(parents=True, exist_ok=True)
    LOG.write_text('')
    env = dict(os.environ, AMENT_PREFIX_PATH=str(prefix), CMAKE_PREFIX_PATH=str(prefix),
               PATH=f'{Path(sys.executable).parent}{os.pathsep}{os.environ.get("PATH", "")}')
    run_step('cmake configure', [
        'cmake', '-S', str(SRC), '-B', str(BUILD), f'-DCMAKE_INSTALL_PREFIX={prefix}',
        '-DBUILD_TESTING=OFF', '-DCMAKE_BUILD_TYPE=Release',
        f'-DPython3_EXECUTABLE={sys.executable}', f'-DPYTHON_EXECUTABLE={sys.executable}'], env)
    run_step('cmake build', ['cmake', '--build', str(BUILD), '--', f'-j{JOBS}'], env)
    run_step('cmake install', ['cmake', '--install', str(BUILD)], env)


def verify(prefix: Path) -> str:
    """Import and round-trip a Measurement in a fresh interpreter; the module's file."""
    r = subprocess.run([sys.executable, '-I', '-c', VERIFY], cwd=REPO, capture_output=True,
                       text=True, stdin=subprocess.DEVNULL, timeout=120)
    if r.returncode != 0:
        with LOG.open('a') as log:
            log.write(f'\n$ verify\n{r.stdout}{r.stderr}')
        raise StepError(f'the installed {PKG} does not import or round-trip; full log: {LOG}')
    where = r.stdout.strip().splitlines()[-1]
    if not Path(where).is_relative_to(prefix):
        raise StepError(f'{PKG} imports from {where}, not from {prefix}')
    return where


def main() -> int:
    t0 = time.monotonic()
    missing = missing_prerequisite()
    if missing:
        fail(missing, 2)
    import numpy  # after the check: it is not there on every machine

    prefix = Path(sys.prefix)
    n_msg = len(list((SRC / 'msg').glob('*.msg')))
    print(f'build_interfaces: building {PKG} ({n_msg} messages) with CMake into {prefix}; '
          f'about a minute, log in {LOG}', flush=True)
    fix_cmake_paths(prefix, sysconfig.get_paths()['include'], numpy.get_include())
    try:
        build(prefix)
        verify(prefix)
    except StepError as e:
        if LOG.is_file():
            tail = LOG.read_text(errors='replace').splitlines()[-TAIL_LINES:]
            print('\n'.join(tail), file=sys.stderr)
        fail(str(e), 1)
    version = ET.parse(SRC / 'package.xml').findtext('version')
    print(f'build_interfaces: installed {PKG} {version} ({n_msg} messages) into {prefix} '
          f'in {time.monotonic() - t0:.1f} s')
    return 0


if __name__ == '__main__':
    sys.exit(main())
