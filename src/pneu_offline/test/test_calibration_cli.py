"""``calibrate``'s command line: a results folder a running experiment holds is refused."""

import subprocess
import sys

from pneu_offline.calibration import cli
from pneu_runtime.status import ExitStatus

HOLD = """
import sys
from pneu_runtime.results_lock import ResultsLock
with ResultsLock(sys.argv[1], 'experiment'):
    print('held', flush=True)
    sys.stdin.read()  # until the test closes stdin
"""


def test_an_out_folder_a_running_experiment_holds_is_refused(tmp_path, capsys):
    out = tmp_path / 'results'
    holder = subprocess.Popen([sys.executable, '-c', HOLD, str(out)], stdin=subprocess.PIPE,
                              stdout=subprocess.PIPE, text=True)
    try:
        assert holder.stdout.readline() == 'held\n'
        before = sorted(p.name for p in out.iterdir())
        # Refused before anything is read: the recordings need not exist.
        status = cli.main(['--mcap', str(tmp_path / 'mcap'), '--free', 'viscous_friction',
                           '--out', str(out)])
    finally:
        holder.stdin.close()
        holder.wait(timeout=30)
    error = capsys.readouterr().err
    assert status == ExitStatus.USAGE
    assert error.startswith('calibrate: calibrate --out: results folder') and \
        error.count('\n') == 1, error
    assert f'in use by experiment (pid {holder.pid} ' in error
    assert sorted(p.name for p in out.iterdir()) == before  # nothing written
