#!/usr/bin/env python3
"""Makes (once) the virtual environment the Rust tests run Python in.

    python3 simulator/ensure_env.py DIR   ->  prints DIR/bin/python

Installs this package editable with its test extras (so source edits need no
reinstall) and reinstalls only when pyproject.toml or this file changes. A
file lock lets parallel test processes share one environment. Standard
library only: it runs before anything is installed.
"""

import fcntl
import hashlib
import shutil
import subprocess
import sys
import venv
from pathlib import Path

HERE = Path(__file__).resolve().parent


def fingerprint() -> str:
    h = hashlib.sha256()
    for f in (HERE / "pyproject.toml", Path(__file__).resolve()):
        h.update(f.read_bytes())
    return h.hexdigest()


def main() -> int:
    if len(sys.argv) != 2:
        print(__doc__, file=sys.stderr)
        return 2
    env = Path(sys.argv[1]).resolve()
    env.parent.mkdir(parents=True, exist_ok=True)
    python = env / "bin" / "python"
    stamp = env / ".grip-env"
    with open(env.parent / f".{env.name}.lock", "w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        want = fingerprint()
        if not (python.exists() and stamp.exists() and stamp.read_text() == want):
            shutil.rmtree(env, ignore_errors=True)
            print(f"ensure_env: creating {env} (pip install -e simulator[test])", file=sys.stderr)
            venv.create(env, with_pip=True)
            subprocess.run(
                [str(python), "-m", "pip", "install", "--quiet", "--disable-pip-version-check", "-e", f"{HERE}[test]"],
                check=True,
                stdout=sys.stderr,
            )
            stamp.write_text(want)
    print(python)
    return 0


if __name__ == "__main__":
    sys.exit(main())
