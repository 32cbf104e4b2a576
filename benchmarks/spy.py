"""py-spy under a command, its samples as folded stacks: what ``benchmarks.profile_rt`` and
``benchmarks.profile_tick`` both read (``pip install -e '.[profile]'``)."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import tempfile
from collections import Counter
from collections.abc import Callable, Iterator
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


class SpyError(Exception):
    """py-spy is missing (status 2) or the profiled command failed (status 1); the message says which."""

    def __init__(self, message: str, status: int) -> None:
        super().__init__(message)
        self.status = status


def record(command: list[str], rate: int, idle: bool = False,
           wrap: Callable[[list[str]], list[str]] = lambda c: c) -> Iterator[tuple[str, int]]:
    """``py-spy record -f raw`` of ``python -m tdc_hil COMMAND`` at ``rate`` Hz (``idle``: idle samples
    too), run through ``wrap`` (a namespace, say): each folded stack and its number of samples."""
    spy = shutil.which("py-spy", path=os.path.dirname(sys.executable) + os.pathsep + os.environ.get("PATH", ""))
    if spy is None:
        raise SpyError("py-spy is not installed: pip install -e '.[profile]'", 2)
    with tempfile.TemporaryDirectory() as tmp:
        raw = os.path.join(tmp, "profile.txt")
        cmd = [spy, "record", *(["--idle"] if idle else []), "-r", str(rate), "-f", "raw", "-o", raw, "--",
               sys.executable, "-m", "tdc_hil", *command]
        proc = subprocess.run(wrap(cmd), cwd=ROOT, capture_output=True, text=True)
        if proc.returncode != 0 or not os.path.exists(raw):
            raise SpyError(proc.stderr[-2000:], 1)
        lines = Path(raw).read_text().splitlines()
    for line in lines:
        stack, _, samples = line.rpartition(" ")
        if samples.isdigit():
            yield stack, int(samples)


def print_shares(title: str, counts: Counter[str], total: int, most: int | None = None) -> None:
    """``title``, then each entry's share of ``total`` samples, the largest first (``most`` of them)."""
    print(title)
    for name, count in counts.most_common(most):
        print(f"  {100 * count / total:5.1f} %  {name}")
