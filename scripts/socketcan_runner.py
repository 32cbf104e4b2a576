#!/usr/bin/env python3
"""Run pytest's SocketCAN-marked tests on a real vcan0 (natively, or in a qemu VM): see socketcan_vm/."""

import sys

from socketcan_vm.cli import main  # this script's folder is on sys.path

if __name__ == "__main__":
    sys.exit(main())
