"""``python -m uavjrc.cli``: the same as ``uavjrc`` (and ``python -m uavjrc``)."""

import sys

from . import main

sys.exit(main())
