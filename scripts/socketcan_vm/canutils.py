"""can-utils (candump, canplayer, canbusload...) from Debian's package, unpacked (not installed) into the
cache: the guest shares the host's root, so the binaries (libc only) run there from the cache's folder,
which goes on the guest's PATH. The tests that compare the bench with can-utils' own output use them."""

from __future__ import annotations

import os
import shutil
import tempfile
from pathlib import Path

from .apt import Apt
from .common import Unavailable, say

TOOLS = ("candump", "canplayer", "canbusload", "cansend", "cangen", "log2asc", "asc2log")


def ensure_can_utils(cache: Path, apt: Apt) -> Path:
    """The folder holding can-utils' binaries (``TOOLS``), cached by the package's version."""
    version = apt.known("can-utils")
    bindir = cache / "can-utils" / version.replace(":", "_") / "bin"
    if all((bindir / t).is_file() for t in TOOLS):
        return bindir
    work = Path(tempfile.mkdtemp(prefix="can-utils-", dir=cache / "tmp"))
    try:
        root = apt.download_extract("can-utils", work)
        src = root / "usr" / "bin"
        missing = [t for t in TOOLS if not (src / t).is_file()]
        if missing:
            raise Unavailable(f"can-utils {version} has no {', '.join(missing)} in usr/bin")
        tmp = bindir.with_name(".bin.tmp")
        shutil.rmtree(tmp, ignore_errors=True)
        tmp.mkdir(parents=True)
        for t in TOOLS:
            shutil.copy2(src / t, tmp / t)
        shutil.rmtree(bindir, ignore_errors=True)
        os.replace(tmp, bindir)
    finally:
        shutil.rmtree(work, ignore_errors=True)
    say(f"cached can-utils {version} ({', '.join(TOOLS)}) in {bindir}")
    return bindir
