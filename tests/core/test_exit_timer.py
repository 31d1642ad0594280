"""The POSIX exit timer: ends a process whose GIL is held, with the chosen code, or not at all."""

import subprocess
import sys
import textwrap

import pytest

from hdd_common.exit_timer import ExitTimer

# re holds the GIL for the whole match: no Python thread, timer or signal handler runs.
_GIL_HELD = "import re; re.match(r'(a+)+$', 'a' * 60 + 'b')"


@pytest.mark.graph
@pytest.mark.skipif(not sys.platform.startswith('linux'), reason='POSIX timers: Linux only')
@pytest.mark.parametrize('code', [0, 3, 130])
def test_it_ends_a_process_holding_the_gil_with_its_code(code):
    r = subprocess.run(
        [sys.executable, '-c', textwrap.dedent(f'''
            from hdd_common.exit_timer import ExitTimer
            assert ExitTimer({code}, 0.3).arm()
            {_GIL_HELD}
            print('the match ended')
        ''')], capture_output=True, text=True, timeout=120)
    assert r.returncode == code, r.stderr
    assert 'the match ended' not in r.stdout


@pytest.mark.graph
@pytest.mark.skipif(not sys.platform.startswith('linux'), reason='POSIX timers: Linux only')
def test_a_cancelled_timer_never_fires():
    r = subprocess.run([sys.executable, '-c', textwrap.dedent('''
        import time
        from hdd_common.exit_timer import ExitTimer
        t = ExitTimer(5, 0.2)
        assert t.arm()
        t.cancel()
        t.cancel()  # twice is harmless
        time.sleep(0.6)
        print('still here')
    ''')], capture_output=True, text=True, timeout=120)
    assert r.returncode == 0 and r.stdout.strip() == 'still here', r.stderr


@pytest.mark.parametrize('code, after_s', [(-1, 1.0), (256, 1.0), (0, 0.0), (0, float('inf')),
                                           (0, float('nan'))])
def test_bad_arguments_are_refused(code, after_s):
    with pytest.raises(ValueError, match='exit code|after_s'):
        ExitTimer(code, after_s)
