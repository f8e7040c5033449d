"""Run every benchmark (bench/bench_*.py), each in its own process.

Each benchmark prints its table (figure, baseline measured in the same run,
ratio) and writes bench/results/<name>.json. `make bench ARGS=rprop` runs one.
"""

import subprocess
import sys
from pathlib import Path

here = Path(__file__).parent
wanted = set(sys.argv[1:])
failed = []
for script in sorted(here.glob("bench_*.py")):
    name = script.stem.removeprefix("bench_")
    if wanted and name not in wanted:
        continue
    print(f"\n=== bench {name} ===", flush=True)
    if subprocess.run([sys.executable, str(script)]).returncode != 0:
        failed.append(name)
if failed:
    sys.exit(f"benchmarks failed: {', '.join(failed)}")
