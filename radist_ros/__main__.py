"""``python -m radist_ros``: the ``radist`` command line."""

from .cli import run

if __name__ == '__main__':  # not when a spawned worker process imports it (the node's refiner)
    run()
