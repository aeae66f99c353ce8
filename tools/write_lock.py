"""Write requirements.lock from a ``pip install --dry-run --report`` JSON report."""

import json
import sys

report_path, lock_path = sys.argv[1:3]
with open(report_path) as stream:
    report = json.load(stream)
pins = sorted(f"{item['metadata']['name']}=={item['metadata']['version']}"
              for item in report['install'])
with open(lock_path, 'w') as stream:
    stream.write('# Exact pins for .venv (make setup). Regenerate with `make lock` after editing '
                 'requirements.in.\n')
    stream.write(''.join(pin + '\n' for pin in sorted(pins, key=str.lower)))
