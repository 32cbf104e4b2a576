import sys

from tdc_hil.cli import main

sys.exit(main())
