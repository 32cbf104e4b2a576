"""Run pytest's SocketCAN-marked tests on a real ``vcan0``, even where the host kernel has no CAN.

Usage (from the repository; ``make test-socketcan`` does this)::

    python3 scripts/socketcan_runner.py [--venv .venv] [--timeout SECONDS] [--force-vm] -- PYTEST_ARGS...

* If the host kernel supports ``AF_CAN``, pytest runs natively on ``vcan0`` (created when missing and
  we are root): :mod:`.native`.
* Otherwise pytest runs inside a throw-away qemu VM (TCG software emulation) booted with Debian's
  kernel (:mod:`.vm`). The VM shares the host's ``/`` over 9p, loads the CAN modules, creates ``vcan0``,
  chroots into the host root, cds into the current directory and runs ``<venv>/bin/python -m pytest
  ARGS`` (:mod:`.initramfs`, :mod:`.guest`). The guest's output streams back over a second serial port;
  its exit status comes back through a file on the shared root.

Everything the VM needs (qemu, kernel, busybox) comes from Debian's packages (:mod:`.apt`,
:mod:`.kernel`) and is cached outside the repository in ``~/.cache/tdc-hil/socketcan-vm/`` (override:
``TDC_HIL_VM_CACHE``). Delete that folder to pick up a newer kernel.

Environment seen by the tests: ``TDC_HIL_SOCKETCAN`` (``native`` or ``vm``), ``TDC_HIL_CAN_CHANNEL``
(``vcan0``) and, inside the VM, ``TDC_HIL_IN_VM=1``: the VM proves function, never timing, so tests must
not assert real-time figures there.

Exit status: pytest's own status (0-5) when the tests ran; the runner's own failures use numbers
pytest never does: 20 bad usage (e.g. no venv); 21 SocketCAN could not be obtained (no qemu, no
kernel package, vcan creation failed); 22 the VM did not boot or never reached pytest; 23 timeout.

Debugging knobs: ``--kernel PATH`` boots another kernel image; ``TDC_HIL_VM_KLOG`` replaces the
kernel's log arguments (default ``loglevel=7``). The last guest console is kept in
``<cache>/last-console.log``.

Why not virtme-ng: see NOTES.md beside this file. Stdlib only, Python 3.10+.
"""
