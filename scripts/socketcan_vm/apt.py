"""Debian's packages through apt's own clients: look up, install (qemu), or download and unpack (kernel)."""

from __future__ import annotations

import os
import re
import shutil
import subprocess
from pathlib import Path

from .common import Unavailable, is_root, run, say


class Apt:
    """apt-cache / apt-get, running ``apt-get update`` at most once and only when a package is unknown."""

    def __init__(self) -> None:
        self.updated = False
        self.env = dict(os.environ, DEBIAN_FRONTEND="noninteractive")

    def candidate(self, pkg: str) -> str | None:
        p = run(["apt-cache", "policy", pkg], env=self.env, stderr=subprocess.DEVNULL)
        m = re.search(r"^\s*Candidate:\s*(\S+)", p.stdout or "", re.M)
        return m.group(1) if m and m.group(1) != "(none)" else None

    def update(self) -> None:
        if self.updated:
            return
        if not is_root():
            raise Unavailable(
                "the apt package lists lack a needed package and we are not root to run apt-get update"
            )
        say("running apt-get update (the package lists lack a needed package)")
        run(["apt-get", "update", "-o", "DPkg::Lock::Timeout=300"], env=self.env, timeout=900, check=True)
        self.updated = True

    def known(self, pkg: str) -> str:
        """The candidate version of ``pkg``, updating the lists once if apt does not know it."""
        if shutil.which("apt-cache") is None:
            raise Unavailable("apt-cache not found: this runner needs Debian's packages")
        cand = self.candidate(pkg)
        if cand is None:
            self.update()
            cand = self.candidate(pkg)
        if cand is None:
            raise Unavailable(f"Debian package {pkg} is not available from apt")
        return cand

    def show(self, pkg: str) -> str:
        """``apt-cache show`` of the candidate version."""
        return run(["apt-cache", "show", "--no-all-versions", pkg], env=self.env).stdout

    def install(self, pkg: str) -> None:
        if not is_root():
            raise Unavailable(
                f"{pkg} is missing and we are not root: sudo apt-get install --no-install-recommends {pkg}"
            )
        self.known(pkg)
        say(f"installing {pkg} (apt-get install --no-install-recommends)")
        run(
            ["apt-get", "install", "-y", "--no-install-recommends", "-o", "DPkg::Lock::Timeout=300", pkg],
            env=self.env,
            timeout=1200,
            check=True,
        )

    def download_extract(self, pkg: str, workdir: Path) -> Path:
        """apt-get download PKG into workdir and dpkg -x it; returns the extraction root."""
        self.known(pkg)
        say(f"downloading {pkg} (apt-get download; unpacked with dpkg -x, not installed)")
        run(["apt-get", "download", pkg], cwd=workdir, env=self.env, timeout=1200, check=True)
        debs = sorted(workdir.glob("*.deb"))
        if not debs:
            raise Unavailable(f"apt-get download {pkg} produced no .deb")
        root = workdir / "root"
        run(["dpkg", "-x", str(debs[-1]), str(root)], timeout=600, check=True)
        debs[-1].unlink()
        return root


def depends(control: str) -> list[str]:
    """Package names in a ``Depends:`` line of apt-cache show output, alternatives included, in order."""
    m = re.search(r"^Depends:\s*(.*)$", control, re.M)
    return [
        alt.strip().split()[0]
        for dep in (m.group(1) if m else "").split(",")
        for alt in dep.split("|")
        if alt.strip()
    ]
