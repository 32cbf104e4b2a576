"""``python -m tdc_hil.logs.live``: the live view's server process (see :mod:`.process`)."""

import sys

from tdc_hil.logs.live.process import main

sys.exit(main())
