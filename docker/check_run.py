"""Check an experiment's results folder: every trial ok and its MCAP file complete and readable.

    python3 check_run.py RESULTS N     (docker/image_test.sh runs it in the image)

Exit status 0 when trials.csv has N rows, all with status ``ok``, and mcap/ holds one readable,
complete recording per trial; 1 with one line per problem.
"""

import csv
import sys
from pathlib import Path

import pneu_recording as recording


def problems(results: Path, expected: int) -> list:
    """Every way the folder falls short of ``expected`` ok trials with readable recordings."""
    table = results / 'trials.csv'
    if not table.is_file():
        return [f'{table}: missing']
    with table.open(newline='') as handle:
        rows = list(csv.DictReader(handle))
    found = [f'{table}: {len(rows)} trials, expected {expected}'] if len(rows) != expected else []
    found += [f'trial {row["trial"]}: status {row["status"]!r}' for row in rows
              if row['status'] != 'ok']
    paths = sorted((results / 'mcap').glob('*.mcap'))
    readable, unreadable = recording.read_trials(paths)
    found += [f'{path}: {reason}' for path, reason in unreadable]
    if len(readable) != expected:
        found.append(f'{results / "mcap"}: {len(readable)} readable recordings, expected '
                     f'{expected}')
    if not found:
        samples = sum(len(arrays['t']) for _, _, arrays in readable)
        print(f'check_run: {expected} of {expected} trials ok, {len(readable)} MCAP files '
              f'readable ({samples} states)')
    return found


def main(argv):
    if len(argv) != 2 or not argv[1].isdigit():
        print(__doc__.strip().splitlines()[2].strip(), file=sys.stderr)
        return 2
    found = problems(Path(argv[0]), int(argv[1]))
    for problem in found:
        print(f'check_run: {problem}', file=sys.stderr)
    return 1 if found else 0


if __name__ == '__main__':
    sys.exit(main(sys.argv[1:]))
