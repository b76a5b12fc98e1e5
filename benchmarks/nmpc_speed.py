"""NMPC solve time (same as `asv-twin bench nmpc`): heading-reversal test, 0 and 5 obstacles, SQP vs IPOPT.

.venv/bin/python benchmarks/nmpc_speed.py [--repeats 3] [--json out.json]
"""

from __future__ import annotations

import sys

from twin_core.cli.main import main

if __name__ == "__main__":
    raise SystemExit(main(["bench", "nmpc", *sys.argv[1:]]))
