"""``python -m radist_ros``: the ``radist`` command line."""

import sys

from .cli import main

if __name__ == '__main__':  # not when a spawned worker process imports it (the node's refiner)
    sys.exit(main())
