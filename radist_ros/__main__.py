"""``python -m radist_ros``: the ``radist`` command line."""

import sys

from .cli import main

sys.exit(main())
