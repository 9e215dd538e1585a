#!/usr/bin/env python3
"""The test suite: python3 scripts/test.py [pytest arguments]

Creates .venv with the package and its test extras on first use, then runs pytest.
"""

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _bootstrap import run_in_venv  # noqa: E402

if __name__ == "__main__":
    sys.exit(run_in_venv(["-m", "pytest", *sys.argv[1:]]))
