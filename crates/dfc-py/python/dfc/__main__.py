"""``python -m dfc ARGS...``: runs the ``dfc`` command-line program with ARGS.

The program is not part of the wheel (it is the Rust binary of ``crates/dfc-cli``). It is looked
for, in order, in ``$DFC_CLI``, on ``PATH``, and beside this Python interpreter (a virtual
environment's ``bin/``, where ``cargo install --root .venv`` puts it). Found, it replaces this
process (its output and exit code are the program's); not found, a message says where it was
looked for and how to get it, and the exit code is 2.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path
from typing import Optional

_EXE = "dfc.exe" if os.name == "nt" else "dfc"


def find_cli() -> tuple[Optional[str], list[str]]:
    """The ``dfc`` program to run, and the places looked in (in order, as labels)."""
    tried = []
    env = os.environ.get("DFC_CLI")
    if env:
        tried.append(f"DFC_CLI ({env})")
        if os.path.isfile(env) and os.access(env, os.X_OK):
            return env, tried
    tried.append("PATH")
    on_path = shutil.which(_EXE)
    if on_path:
        return on_path, tried
    beside = Path(sys.executable).parent / _EXE
    tried.append(f"beside the Python interpreter ({beside})")
    if beside.is_file() and os.access(beside, os.X_OK):
        return str(beside), tried
    return None, tried


def main(argv: list[str]) -> int:
    exe, tried = find_cli()
    if exe is None:
        print(
            "python -m dfc: the dfc command-line program was not found (tried: "
            + "; ".join(tried)
            + "). It is not part of the wheel: build it from the repository with "
            "`cargo install --path crates/dfc-cli` (Rust 1.92 or later), or set DFC_CLI to it. "
            "The Python API (`import dfc`) needs no program.",
            file=sys.stderr,
        )
        return 2
    if os.name == "nt":
        return subprocess.call([exe, *argv])
    sys.stdout.flush()
    sys.stderr.flush()
    os.execv(exe, [exe, *argv])  # replaces this process


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
