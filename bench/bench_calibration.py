"""Calibration benchmark (issue 18): the 3-parameter fit of five 2 s trials of a physical-like rig
whose viscous friction, sonic conductance and Coulomb friction are 18-37 % off the defaults,
from the default start, global stage included.

The recordings are written as a physical driver's would be (tests/test_calibrate.py's
``physical_trial``: driver-clock stamps, 0.1 ms Gaussian jitter, 1 % of the samples lost, a
1 ms command delay, 15 um and 800 Pa of noise). The run is ``calibrate`` itself, in this
process, after one untimed warm-up that loads the compiled kernels (as every run after
``make setup`` finds them). Prints a Markdown table (truth, start, fit, error) and the times
(``measure`` returns the same lines, for bench/run_all.py).

    python bench/bench_calibration.py [--seed N]
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / 'tests'))

import numpy as np  # noqa: E402
from test_calibrate import physical_trial  # noqa: E402

from pneu_analysis.design import paper_factors  # noqa: E402
from pneu_offline import calibration  # noqa: E402
from pneu_plant.model import PlantParams  # noqa: E402

TRUTH = {'viscous_friction': 342.0, 'sonic_conductance': 1.2e-8, 'coulomb_friction': 5.2}
TRIALS = [(1, 5.0, 0.4, 0.025), (2, 10.0, 0.6, 0.05), (3, 3.0, 0.2, 0.006),
          (4, 10.0, 0.2, 0.025), (5, 3.0, 0.6, 0.05)]  # (trial, m [kg], Ps [MPa], d [m])
POSITION_NOISE, PRESSURE_NOISE = 15e-6, 800.0  # [m], [Pa]
DELAY_TICKS = 1  # [ms]


def record(folder: Path, seed: int) -> None:
    """Write the five trials into ``folder``."""
    rng = np.random.default_rng(seed)
    truth = dataclasses.replace(PlantParams.default(), **TRUTH)
    for trial, m, ps, d in TRIALS:
        physical_trial(folder / f'trial_{trial:02d}.mcap', truth, trial, m, ps, d, rng,
                       jitter=('gauss', 0.1e-3), lost=0.01, delay_ticks=DELAY_TICKS,
                       noise=(POSITION_NOISE, PRESSURE_NOISE))


def calibrate(folder: Path, out: Path) -> tuple[dict, float, float]:
    """One ``calibrate`` run: (calibration.json, wall time [s], CPU time [s] of all threads)."""
    started, cpu = time.perf_counter(), time.process_time()
    status = calibration.main(['--mcap', str(folder), '--free', ','.join(TRUTH), '--out',
                               str(out), '--position-noise', str(POSITION_NOISE),
                               '--pressure-noise', str(PRESSURE_NOISE), '--command-delay',
                               str(DELAY_TICKS * 1e-3)])
    seconds, cpu = time.perf_counter() - started, time.process_time() - cpu
    if status != 0:
        raise SystemExit(f'bench_calibration: calibrate exited with status {status}')
    return json.loads((out / 'calibration.json').read_text()), seconds, cpu


def measure(seed: int = 18) -> list[str]:
    """Record the case, calibrate it once (after the warm-up) and describe the run.

    Parameters
    ----------
    seed : int
        Of the recordings' noise, jitter and lost samples.

    Returns
    -------
    list of str
        Markdown lines: the table (truth, start, fit, error, standard error [SI]), the residual
        RMS against the noise, the wall and CPU times [s] and the load average.
    """
    with tempfile.TemporaryDirectory() as scratch:
        folder = Path(scratch) / 'mcap'
        record(folder, seed)
        started = time.perf_counter()
        noise = {'x': POSITION_NOISE, 'P1': PRESSURE_NOISE, 'P2': PRESSURE_NOISE}
        first = calibration.load_trial(sorted(folder.glob('*.mcap'))[0], PlantParams.default(),
                                       paper_factors(), noise)
        calibration.simulate_many([first], [first.params])
        warm = time.perf_counter() - started
        result, seconds, cpu = calibrate(folder, Path(scratch) / 'out')
    stage = result['global_stage']
    lines = ['| parameter | truth | start | fitted | error | standard error |',
             '| --- | --- | --- | --- | --- | --- |']
    for name, truth in TRUTH.items():
        entry = result['parameters'][name]
        lines.append(f'| {name} [{entry["unit"]}] | {truth:.6g} | {entry["start"]:.6g} | '
                     f'{entry["value"]:.6g} | {100 * (entry["value"] / truth - 1):+.2f} % | '
                     f'{entry["standard_error"]:.2g} |')
    rms = result['residual_rms']
    lines += ['', f'Residual RMS: x {rms["x"] * 1e6:.1f} um, P1 {rms["P1"]:.0f} Pa, P2 '
              f'{rms["P2"]:.0f} Pa (noise {POSITION_NOISE * 1e6:g} um, {PRESSURE_NOISE:g} Pa); '
              f'{stage["agreement"]}.', '',
              f'Wall time {seconds:.1f} s in all, {cpu:.1f} s of CPU (global stage '
              f'{stage["seconds"]:.1f} s: {stage["coarse_points"]} hypercube points, '
              f'{len(stage["starts"])} local starts, '
              f'{sum(s["nfev"] for s in stage["starts"])} evaluations; final fit '
              f'{result["seconds"]:.1f} s, {result["nfev"]} evaluations; the rest reads the '
              f'files and writes the report); loading the compiled kernels took {warm:.1f} s '
              f'before it. Load average {os.getloadavg()[0]:.2f} on {os.cpu_count()} cores, '
              f'this process at nice {os.nice(0)}.']
    return lines


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    parser.add_argument('--seed', type=int, default=18)
    options = parser.parse_args()
    print('\n'.join(measure(options.seed)))
    return 0


if __name__ == '__main__':
    sys.exit(main())
