"""``ros2 run pneu_offline sweep``: the whole design under thousands of parameter draws, on Dask.

    sweep --spec SPEC.yaml --out DIR [--workers N] [--scheduler ADDRESS] [--chunk-size K]

Writes ``DIR/samples/`` (Parquet, one row per sample, a part per finished chunk),
``DIR/summary.json``, ``DIR/sweep.html`` and ``DIR/spec.json``. A rerun into DIR runs only the
samples it lacks. Bad spec or options: one line naming the key, exit status 2, nothing started.
See docs/sweep.md for the spec.
"""

from __future__ import annotations

import argparse
import sys

from pneu_offline.sweep import engine, evaluate, spec, summary
from pneu_runtime.results_lock import FolderInUseError
from pneu_runtime.status import ExitStatus

EXAMPLES = """examples:
  ros2 run pneu_offline sweep --spec sweep.yaml --out results/sweep
  ros2 run pneu_offline sweep --spec sweep.yaml --out results/sweep --workers 2
  ros2 run pneu_offline sweep --spec sweep.yaml --out results/sweep \\
      --scheduler tcp://scheduler.example:8786
"""


def _positive(name: str, low: int):
    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            value = None
        if value is None or value < low:
            raise argparse.ArgumentTypeError(f'{name} = {text!r} must be a whole number >= {low}')
        return value
    return parse


def main(args=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0], epilog=EXAMPLES,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument('--spec', required=True, help='the sweep spec (YAML, docs/sweep.md)')
    parser.add_argument('--out', required=True, help='output folder (a rerun resumes it)')
    parser.add_argument('--workers', type=_positive('--workers', 0), default=None,
                        help='worker processes of the embedded LocalCluster (default: one per '
                             'core); 0 = run in this process without Dask')
    parser.add_argument('--scheduler', help='address of an existing Dask scheduler, e.g. '
                                            'tcp://host:8786 (then --workers is not used)')
    parser.add_argument('--chunk-size', type=_positive('--chunk-size', 1),
                        default=engine.DEFAULT_CHUNK,
                        help=f'samples per task (default {engine.DEFAULT_CHUNK})')
    options = parser.parse_args(args)
    try:
        ctx = evaluate.context(spec.load(options.spec))
    except (ValueError, OSError) as error:
        print(f'sweep: {error}', file=sys.stderr)
        return ExitStatus.USAGE
    try:
        table = engine.run(ctx, options.out, options.workers, options.scheduler,
                           options.chunk_size)
    except (engine.FolderError, FolderInUseError) as error:
        print(f'sweep: {error}', file=sys.stderr)
        return ExitStatus.USAGE
    result = summary.write(options.out, table, ctx.spec, ctx.factor_names)
    for number, entry in result['conclusions'].items():
        shown = ('not tested' if entry['probability'] is None else
                 f'{entry["probability"]:.3f} (95 % {entry["interval_95"][0]:.3f}-'
                 f'{entry["interval_95"][1]:.3f}, {entry["tested"]} samples)')
        print(f'conclusion ({number}) holds with probability {shown}')
    print(f'sweep written to {options.out}/summary.json and {options.out}/sweep.html')
    return ExitStatus.OK


if __name__ == '__main__':
    sys.exit(main())
